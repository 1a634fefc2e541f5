"""Build ``gpu_bundle/``, what ``benchmarks/gpu_check.sh`` needs on a GPU machine beside this checkout.

That machine has PyTorch with CUDA, h5py, tqdm, tensorboard, imageio and matplotlib, but no simulators, no
diffusers and no network, and at most 64 MiB travel with the working tree. The bundle holds:

* ``wheels/``: the diffusers wheel of the version installed here (DP's noise schedulers), for CPython 3.12,
  downloaded with ``pip download --no-deps`` (its own needs are already on that machine);
* ``lift-barrier.hdf5``: the first ``--episodes`` episodes of the lift-barrier training set, in the same
  format (the full 150 episodes' images alone are ~50 MB, more than the limit leaves).

    python benchmarks/gpu_bundle.py                     # ~36 MB, 100 episodes
    python benchmarks/gpu_bundle.py --episodes 60 --out gpu_bundle

Then, with the device tool: ``run(command="benchmarks/gpu_check.sh", carry=["gpu_bundle"])``.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

from mango_core.io import check_folder_path
from mango_manip.dataset_files import find_file, load, read_episodes, write_episodes
from mangobench.commands import OneLineErrorParser, positive_int, run_script

CARRY_LIMIT = 64 * 2**20  # what travels: the working tree plus the carried paths


def subset_dataset(source: Path, out: Path, episodes: int) -> Path:
    """The first ``episodes`` episodes of ``source`` as a dataset file of their own."""
    eps, attrs = read_episodes(source)
    if episodes > len(eps):
        raise ValueError(f"{source} holds {len(eps)} episodes; ask for at most that many with --episodes")
    eps = eps[:episodes]
    attrs = {**attrs, "num_episodes": episodes, "num_steps": sum(len(e["terminals"]) for e in eps),
             "subset_of": f"{source.name}: its first {episodes} of {len(read_episodes(source)[0])} episodes"}
    return write_episodes(out, eps, attrs)


def download_wheel(name: str, into: Path) -> Path:
    into.mkdir(parents=True, exist_ok=True)
    spec = f"{name}=={version(name)}"
    cmd = [sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:", "--python-version", "3.12",
           "--implementation", "cp", "--platform", "manylinux2014_x86_64", "-d", str(into), spec]
    if subprocess.run(cmd, capture_output=True, text=True).returncode != 0:
        raise RuntimeError(f"pip could not download {spec} for Python 3.12; download it by hand into {into}")
    return next(into.glob(f"{name}-*.whl"))


def tracked_bytes() -> int:
    files = subprocess.run(["git", "ls-files", "-z"], capture_output=True, check=True).stdout.split(b"\0")
    return sum(Path(f.decode()).stat().st_size for f in files if f and Path(f.decode()).is_file())


def main(argv=None):
    p = OneLineErrorParser(prog="gpu_bundle.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=positive_int, default=100, help="lift-barrier training episodes to bring (default 100)")
    p.add_argument("--out", type=Path, default=Path("gpu_bundle"))
    p.add_argument("--no-wheels", action="store_true", help="leave diffusers out (DP is then skipped there)")
    args = p.parse_args(argv)
    check_folder_path(args.out, "--out")
    source = find_file("lift-barrier")  # a missing or damaged dataset is said before anything is made
    load(source, "lift-barrier")
    made = not args.out.exists()
    try:
        return _bundle(args, source)
    except BaseException:
        if made:  # a failed bundle leaves no half-made folder for gpu_check.sh to carry
            shutil.rmtree(args.out, ignore_errors=True)
        raise


def _bundle(args, source: Path) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    data = subset_dataset(source, args.out / "lift-barrier.hdf5", args.episodes)
    print(f"{data}: {data.stat().st_size / 2**20:.1f} MiB ({args.episodes} episodes)")
    if not args.no_wheels:
        wheel = download_wheel("diffusers", args.out / "wheels")
        print(f"{wheel}: {wheel.stat().st_size / 2**20:.1f} MiB")
    bundle = sum(f.stat().st_size for f in args.out.rglob("*") if f.is_file())
    total = bundle + tracked_bytes()
    print(f"bundle {bundle / 2**20:.1f} MiB + tracked files = {total / 2**20:.1f} MiB of the {CARRY_LIMIT / 2**20:.0f} MiB "
          f"that travel{'' if total <= CARRY_LIMIT else ': too much, pass a smaller --episodes'}")
    return 0 if total <= CARRY_LIMIT else 2


if __name__ == "__main__":
    sys.exit(run_script(main, "gpu_bundle.py"))
