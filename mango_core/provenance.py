"""Which code trained a run: a short hash of the source that trains and evaluates it, so that `mango report`
never averages runs of different code, whether `mango train` or `mango sweep` trained them."""

from __future__ import annotations

import hashlib
import subprocess
from functools import lru_cache
from pathlib import Path

# what a code version covers: the packages that train and evaluate, less the modules that only parse commands,
# schedule sweep cells or write reports (editing those does not make two runs incomparable)
CODE_PACKAGES = ("baselines", "eval", "mango_core", "mangobench", "mango_loco", "mango_manip")
NOT_CODE = ("mangobench/report", "mangobench/cli.py", "mangobench/commands/", "mangobench/sweep/driver.py",
            "mangobench/sweep/progress.py")
UNKNOWN = "?"  # the legs of a run trained before runs recorded their code


@lru_cache(maxsize=1)
def code_version() -> str:
    """The hash (the same files give the same version on every machine), with the git commit where there is
    one. Cached: a process reads its source once, at its start, not after a later edit of the files."""
    digest = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]  # the packages sit side by side (a checkout or site-packages)
    for name in CODE_PACKAGES:
        for f in sorted((root / name).rglob("*.py")):
            rel = f.relative_to(root).as_posix()
            if not rel.startswith(NOT_CODE):
                digest.update(rel.encode() + b"\0" + f.read_bytes() + b"\0")
    version = digest.hexdigest()[:12]
    try:
        git = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             timeout=10)
        if git.returncode == 0 and git.stdout.strip():
            version += f" (git {git.stdout.strip()})"
    except (OSError, subprocess.TimeoutExpired):
        pass
    return version


def code_label(versions) -> str:
    """The hashes of a run's legs (each start or resume), in order, joined: a run resumed across a change of
    code is its own group."""
    if isinstance(versions, str):  # one version, as a hand-written results.json may give it
        versions = [versions]
    hashes = [str(v).split(" ")[0] for v in versions or []]
    return "+".join(dict.fromkeys(hashes)) or "-"
