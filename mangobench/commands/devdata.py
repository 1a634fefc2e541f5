"""`mango devdata`: quick oracle data for experiments (a .npz the trainer reads), without the HDF5 pipeline."""

from mangobench.commands import nonnegative_float, nonnegative_int, positive_int

HELP = "write a quick .npz of maze-oracle rollouts with action noise (development data; `mango datagen` makes datasets)"


def add_arguments(parser):
    parser.add_argument("--name", default="pointmaze-medium-navigate-v0", help="locomotion task")
    parser.add_argument("--agent-conf", default="2x1")
    parser.add_argument("--episodes", type=positive_int, default=200)
    parser.add_argument("--noise", type=nonnegative_float, default=0.5, help="Gaussian action noise (default 0.5)")
    parser.add_argument("--seed", type=nonnegative_int, default=0)
    parser.add_argument("--out", required=True, help="the .npz file to write")


def run(args):
    from mango_loco.devdata import generate, save_npz
    from mango_core.io import check_writable_file

    if not str(args.out).endswith(".npz"):
        raise ValueError(f"--out {args.out}: the development data's name must end in .npz")
    check_writable_file(args.out, "--out")
    o, a, t = generate(args.name, args.agent_conf, args.episodes, args.noise, args.seed)
    save_npz(args.out, args.name, args.agent_conf, o, a, t)
    print(f"wrote {args.out}: {len(t)} steps, {int(t.sum())} episodes")
    return 0
