"""Every algorithm's logged losses over a few training steps on fixed synthetic data, state and pixels.

A refactor that must change no numbers is checked by running this before and after and comparing the two
files: the values are written as exact float reprs, so equal files mean bit-identical losses (on one CPU and
torch build; another CPU's kernels may round differently).

    python scripts/loss_fingerprint.py --out before.json
    python scripts/loss_fingerprint.py --out after.json --compare before.json
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from baselines.algos import ALGOS
from baselines.train import resolve_config, train
from mango_core.multiagent_dataset import MultiAgentDataset

STEPS = 3


def state_dataset(agents=2, obs_dim=5, act_dim=3, steps=600, episode=100):
    rng = np.random.default_rng(0)
    local = [rng.standard_normal((steps, obs_dim)).astype(np.float32) for _ in range(agents)]
    acts = [rng.uniform(-1, 1, (steps, act_dim)).astype(np.float32) for _ in range(agents)]
    term = np.zeros(steps, np.float32)
    term[episode - 1::episode] = 1
    return MultiAgentDataset("synthetic", "2x1", [f"agent_{i}" for i in range(agents)],
                             np.concatenate(local, -1), local, acts, term)


def pixel_dataset(agents=2, act_dim=4, steps=120, episode=40):
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 256, (steps, 64, 64, 3), dtype=np.uint8) for _ in range(agents)]
    acts = [rng.uniform(-1, 1, (steps, act_dim)).astype(np.float32) for _ in range(agents)]
    term = np.zeros(steps, np.float32)
    term[episode - 1::episode] = 1
    return MultiAgentDataset("synthetic-pixels", "2x1arm", [f"agent_{i}" for i in range(agents)], None, images,
                             acts, term)


def small_settings(pixels: bool) -> dict:
    settings = {"steps": STEPS, "batch_size": 8, "log_every": 1, "save_every": 10_000, "seed": 3, "threads": 1,
                "final_eval_episodes": 0, "hidden": 32, "layers": 2}
    if pixels:
        settings["encoder_dim"] = 16
    return settings


def losses(algo: str, pixels: bool) -> list[dict]:
    ds = pixel_dataset() if pixels else state_dataset()
    task = "lift-barrier" if pixels else "antmaze-medium-navigate-v0"
    defaults = resolve_config(ds.name, ds.agent_conf, algo, task)
    known = set(defaults) | set(defaults["agent"])  # DP has no hidden/layers
    overrides = {k: v for k, v in small_settings(pixels).items() if k in known}
    config = resolve_config(ds.name, ds.agent_conf, algo, task, overrides)
    with tempfile.TemporaryDirectory() as tmp:
        train(config, Path(tmp) / "run", progress=False, ds=ds)
        with open(Path(tmp) / "run" / "metrics.csv") as f:
            rows = list(csv.DictReader(f))
    return [{k: v for k, v in row.items() if k not in ("steps_per_s", "train_wall_s")} for row in rows]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--compare", help="an earlier output: exit 1 naming every algorithm whose losses differ")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    result = {f"{algo}/{'pixels' if pixels else 'state'}": losses(algo, pixels)
              for algo in ALGOS for pixels in (False, True)}
    result["torch"] = torch.__version__
    Path(args.out).write_text(json.dumps(result, indent=1))
    if args.compare:
        before = json.loads(Path(args.compare).read_text())
        differ = [k for k in result if k != "torch" and result[k] != before.get(k)]
        for k in differ:
            print(f"{k}: losses differ\n  before {before.get(k)}\n  after  {result[k]}")
        print(f"{len(result) - 1 - len(differ)} of {len(result) - 1} identical")
        return 1 if differ else 0
    print(f"wrote {args.out}: {len(result) - 1} algorithm/input pairs, {STEPS} steps each")
    return 0


if __name__ == "__main__":
    sys.exit(main())
