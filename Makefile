# Two-command quickstart: `make demo` (set up + main job) and `make test` (set up + whole test suite).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: setup demo test clean

$(BIN)/mango: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(BIN)/mango

setup: $(BIN)/mango

demo: $(BIN)/mango
	$(BIN)/mango rollout pointmaze-medium-navigate-v0 --agent-conf 2x1 --policy oracle --video runs/demo/pointmaze-oracle.mp4

test: $(BIN)/mango
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) runs
