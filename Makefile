# Two-command quickstart: `make demo` (set up + main job) and `make test` (set up + whole test suite).
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
export MUJOCO_GL ?= egl

.PHONY: setup demo demo-pointmaze test clean

$(BIN)/mango: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --disable-pip-version-check -e '.[test]'
	touch $(BIN)/mango

setup: $(BIN)/mango

# The main job: the committed pixel IHIQL agents on lift-barrier's five sequential goals (table, JSON/CSV, mp4).
demo: $(BIN)/mango
	$(BIN)/python eval/run_goals.py --checkpoint assets/manip/lift-barrier-ihiql.pt --episodes 10 --max-steps 250 \
		--video-dir runs/demo --out runs/demo/lift-barrier-ihiql.json

# The maze oracle on pointmaze's five goals (no learning involved).
demo-pointmaze: $(BIN)/mango
	$(BIN)/mango rollout pointmaze-medium-navigate-v0 --agent-conf 2x1 --policy oracle --video runs/demo/pointmaze-oracle.mp4

test: $(BIN)/mango
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) runs
