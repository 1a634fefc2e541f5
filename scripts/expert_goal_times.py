"""When the scripted expert reaches each goal of a manipulation task, and for how many steps each goal holds.

    python scripts/expert_goal_times.py place-food --seeds 10 [--noise 0.1 --jitter 3]

Per seed: the step at which each goal was first credited (goals in order, the env's crediting rule) and
the number of steps at which its predicate held at all, up to the step the last goal is reached (the
episode ends there, as ``run_expert_episode``'s do: the last goal's count is 1); then the means, the least
and most held, and the episode length. A goal that holds for a few steps only is one an imitating agent easily passes by;
a long stall in the expert shows where its script waits out a stage's step limit. No rendering.

``--waits``: per script stage and arm, the mean steps the arm stood at the stage's target, dwelling there
(``dwell``) and done but waiting for the other arm (``wait``). An agent that observes only its own arm and
the objects cannot tell when either ends, and a policy imitating it stays (docs/manipulation.md, "Scripted
experts"); a stage that closes the gripper counts its closing steps as dwell, though the fingers move.
"""

from __future__ import annotations

import sys

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np  # noqa: E402


def goal_times(name, seed, noise=0.0, jitter=0):
    """(first step of each goal in order or None, steps each goal's predicate held, episode steps, the expert's
    (dwelt, waited) steps per stage and arm)."""
    from mango_manip.expert import run_expert_episode
    from mango_manip.tasks import task_spec

    task = task_spec(name).task_class()
    held, experts = [], []
    try:
        first, _, _ = run_expert_episode(task, seed, noise, jitter, on_step=held.append, on_expert=experts.append)
    finally:
        task.close()
    return first, np.sum(held, axis=0, dtype=int), len(held), (experts[0].dwelt, experts[0].waited)


def print_waits(rows):
    dwelt = np.mean([r[3][0] for r in rows], axis=0)
    waited = np.mean([r[3][1] for r in rows], axis=0)
    print("  steps at a stage's target, mean per episode (dwell / wait for the other arm):")
    for s in range(len(dwelt)):
        arms = "   ".join(f"arm {i} {dwelt[s, i]:5.1f} / {waited[s, i]:5.1f}" for i in (0, 1))
        print(f"    stage {s}: {arms}")


def main(argv=None):
    from mangobench.commands import OneLineErrorParser, nonnegative_int, nonnegative_float, positive_int

    parser = OneLineErrorParser(prog="expert_goal_times.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("task", help="manipulation task: lift-barrier or place-food")
    parser.add_argument("--seeds", type=positive_int, default=10, help="seeds 0..N-1 (default 10)")
    parser.add_argument("--noise", type=nonnegative_float, default=0.0, help="the expert's action noise (datasets: 0.1)")
    parser.add_argument("--jitter", type=nonnegative_int, default=0, help="extra dwell steps per stage (datasets: 3)")
    parser.add_argument("--waits", action="store_true", help="also the steps each arm stood still at each script "
                        "stage's target, dwelling and waiting for the other arm")
    args = parser.parse_args(argv)
    from mango_core.process_setup import quiet_third_party_logs

    quiet_third_party_logs()
    from mango_manip.tasks import task_spec

    names = task_spec(args.task).goal_names  # an unknown task: one line naming the registered ones
    rows = []
    for seed in range(args.seeds):
        first, held, steps, still = goal_times(args.task, seed, args.noise, args.jitter)
        rows.append((first, held, steps, still))
        print(f"seed {seed}: first {first}  held {held.tolist()}  steps {steps}", flush=True)
    print(f"{args.task}, {args.seeds} seeds, noise {args.noise}, jitter {args.jitter}")
    for k, g in enumerate(names):
        reached = [r[0][k] for r in rows if r[0][k] is not None]
        held = [int(r[1][k]) for r in rows]
        mean = f"{np.mean(reached):.1f}" if reached else "-"
        print(f"  {g:8s} reached {len(reached)}/{len(rows)}, first at step {mean} on average, "
              f"held {min(held)}-{max(held)} steps")
    print(f"  episode length {np.mean([r[2] for r in rows]):.1f} steps on average")
    if args.waits:
        print_waits(rows)
    return 0


if __name__ == "__main__":
    from mangobench.commands import run_script

    sys.exit(run_script(main, "expert_goal_times.py"))
