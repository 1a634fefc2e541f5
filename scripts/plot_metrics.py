"""Training diagnostics of run folders side by side: one panel per metrics.csv column, one line per run.

    python scripts/plot_metrics.py runs/lb/ihiql-s0 runs/lb/ihiql-norecipe-s0 --out ess.png
    python scripts/plot_metrics.py RUN... --keys low_actor/ess,high_actor/mse --labels recipe,without
    python scripts/plot_metrics.py LONG_RUN SHORT_RUN --max-step 500   # both over the steps they share

The default keys are the AWR diagnostics (docs/baselines.md, run folders): each actor's effective sample size
and fraction of weights at the cap, the high actor's squared error to its target z, and the value's mean and
minimum. A key a run did not log is left out of that run's panel.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

FORMATS = (".png", ".pdf", ".svg", ".jpg")  # --out's suffix: the formats matplotlib writes by name
DEFAULT_KEYS = ("low_actor/ess", "high_actor/ess", "low_actor/at_cap", "high_actor/at_cap", "high_actor/mse",
                "value/v_mean", "value/v_min")


def read_metrics(run: Path, max_step: int | None = None) -> dict[str, list[tuple[int, float]]]:
    """{column: [(step, value), ...]} of a run's metrics.csv, the rows up to ``max_step`` (default all)."""
    path = run / "metrics.csv"
    if not path.is_file():
        raise ValueError(f"{run}: no metrics.csv; pass a `mango train --out` folder")
    curves: dict[str, list[tuple[int, float]]] = {}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if "step" not in (reader.fieldnames or ()):
            raise ValueError(f"{path}: no 'step' column (columns: {', '.join(reader.fieldnames or ()) or 'none'}); "
                             "pass a `mango train --out` folder, whose metrics.csv has one")
        for line, row in enumerate(reader, start=2):
            step = _cell(row["step"], path, line, "step", int)
            if max_step is not None and step > max_step:
                continue
            for key, value in row.items():
                if key not in ("step", None) and value not in ("", None):
                    curves.setdefault(key, []).append((step, _cell(value, path, line, key, float)))
    return curves


def _cell(text, path: Path, line: int, key: str, kind):
    try:
        return kind(text)
    except (TypeError, ValueError):
        raise ValueError(f"{path}, line {line}: {key} is {text!r}, not {'an integer' if kind is int else 'a number'}; "
                         "rewrite the file or leave the run out") from None


def plot(runs, labels, keys, out: Path, max_step: int | None = None) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = [read_metrics(r, max_step) for r in runs]
    logged = [k for k in keys if any(k in d for d in data)]
    if not logged:
        raise ValueError(f"none of the runs logged any of {', '.join(keys)}; choose --keys among their metrics.csv columns")
    keys = logged
    cols = min(3, len(keys))
    rows = -(-len(keys) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, key in zip(axes.flat, keys):
        for curves, label in zip(data, labels):
            if key in curves:
                steps, values = zip(*curves[key])
                ax.plot(steps, values, label=label, lw=1.2)
        ax.set_title(key, fontsize=10)
        ax.set_xlabel("step")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(keys):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def main(argv=None) -> int:
    """The command: bad input is one line and exit code 2 (``mangobench.commands.run_script``)."""
    from mangobench.commands import run_script

    return run_script(_command, "plot_metrics.py", argv)


def _command(argv) -> int:
    from mango_core.io import check_writable_file
    from mangobench.commands import OneLineErrorParser, nonnegative_int

    p = OneLineErrorParser(prog="plot_metrics.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=Path, help="run folders (mango train --out)")
    p.add_argument("--keys", default=",".join(DEFAULT_KEYS), help="comma list of metrics.csv columns")
    p.add_argument("--labels", default=None, help="comma list, one per run (default: the folder names)")
    p.add_argument("--out", type=Path, default=Path("metrics.png"), help=f"the image ({', '.join(FORMATS)})")
    p.add_argument("--max-step", type=nonnegative_int, default=None,
                   help="plot steps up to this one (a long run beside a short one)")
    args = p.parse_args(argv)
    labels = args.labels.split(",") if args.labels else [r.name for r in args.runs]
    if len(labels) != len(args.runs):
        p.error(f"--labels gives {len(labels)} names for {len(args.runs)} runs")
    check_writable_file(args.out, "--out")  # a folder, or a file in the way: before any run is read
    if args.out.suffix.lower() not in FORMATS:  # matplotlib would add .png to `--out plots` without a word
        p.error(f"--out {args.out}: name the image with one of {', '.join(FORMATS)}")
    print(plot(args.runs, labels, [k.strip() for k in args.keys.split(",") if k.strip()], args.out, args.max_step))
    return 0


if __name__ == "__main__":
    sys.exit(main())
