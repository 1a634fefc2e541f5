"""The live view of a sweep: one row per cell (queued, running with its step and steps/s, evaluating, done
with its success, failed with its error), read from what each cell's folder holds: the status the worker
writes and the trainer's own ``metrics.csv``. Nothing is sent from the workers, so the view works the same on
one machine and on a cluster whose nodes share the sweep folder."""

from __future__ import annotations

import json
from pathlib import Path

SHOWN_IN_FULL = 40  # larger sweeps list only the running and failed cells, and count the rest
STATES = ("queued", "running", "evaluating", "done", "failed", "skipped", "not run")


def last_metrics(run_dir, since: float | None = None) -> tuple[int, float] | None:
    """(step, steps/s) of the last row of ``metrics.csv`` (only its header and last line are read); None if the
    file was last written before ``since``: an earlier attempt's rows, until the trainer cuts them back."""
    path = Path(run_dir) / "metrics.csv"
    try:
        if since is not None and path.stat().st_mtime < since:
            return None
        with open(path, "rb") as f:
            header = f.readline().decode().strip().split(",")
            f.seek(0, 2)
            size = f.tell()
            f.seek(max(0, size - 8192))
            lines = f.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    if len(lines) < 2 or "step" not in header or "steps_per_s" not in header:
        return None
    values = lines[-1].split(",")
    if len(values) != len(header):  # a row being written
        values = lines[-2].split(",") if len(lines) > 2 else []
    try:
        row = dict(zip(header, values))
        return int(row["step"]), float(row["steps_per_s"])
    except (KeyError, ValueError):
        return None


def target_steps(run_dir) -> int | None:
    try:
        return int(json.loads((Path(run_dir) / "config.json").read_text())["steps"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def row(name: str, state: str, run_dir, result: dict | None = None, error: str | None = None,
        since: float | None = None) -> dict:
    """One line of the table for a cell in ``state`` (running since ``since``)."""
    out = {"cell": name, "state": state, "step": "", "steps/s": "", "success": "", "note": ""}
    if state in ("running", "evaluating"):
        steps = target_steps(run_dir)
        seen = last_metrics(run_dir, since)
        if seen:
            out["step"] = f"{seen[0]}/{steps}" if steps else str(seen[0])
            out["steps/s"] = f"{seen[1]:.1f}"
        elif steps:
            out["step"] = f"0/{steps}"
    if state in ("done", "skipped") and result:
        out["step"] = str(result.get("step", ""))
        out["success"] = f"{100 * result['success']:.1f}%"
    if state == "failed" and error:
        out["note"] = error
    return out


def render(title: str, rows: list[dict], width: int = 160) -> str:
    """The table as text: a summary line, then the cells (all of them, or the running and failed ones)."""
    counts = {s: sum(r["state"] == s for r in rows) for s in STATES}
    summary = ", ".join(f"{n} {s}" for s, n in counts.items() if n)
    shown = rows if len(rows) <= SHOWN_IN_FULL else [r for r in rows if r["state"] in ("running", "evaluating", "failed")]
    cols = ("cell", "state", "step", "steps/s", "success", "note")
    widths = {c: max([len(c)] + [len(r[c]) for r in shown]) for c in cols[:-1]}
    lines = [f"{title}: {len(rows)} cells, {summary}"]
    if shown:
        lines.append("  " + "  ".join(c.ljust(widths[c]) if c in widths else c for c in cols).rstrip())
        for r in shown:
            text = "  " + "  ".join(r[c].rjust(widths[c]) if c in ("step", "steps/s", "success") else
                                    r[c].ljust(widths[c]) if c in widths else r[c] for c in cols)
            lines.append(text.rstrip()[:width])
    if len(shown) < len(rows):
        lines.append(f"  ({len(rows) - len(shown)} queued, done or skipped cells not listed; sweep.json has them all)")
    return "\n".join(lines)
