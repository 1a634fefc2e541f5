"""Lift-barrier episodes that raise the bar, beside the goals they were credited with, now and by the old rule.

    python scripts/lift_barrier_credit.py [--checkpoint assets/manip/lift-barrier-ihiql.pt] [--episodes 20]
        [--seed 0] [--max-steps 250] [--save-states FILE.npz]

Per evaluation episode (the evaluator's seeds) this prints the goals the env credited, and, replayed from the
simulator states the episode went through: the steps at which both ends were at least 10 cm up and level
(within 4 cm) while each arm's fingers touched the bar, and the lower end's largest rise; and the goals the
same states would have been credited with by the rule used before issue 39 (*dock*: each gripper site within
2.5 cm (xy) and 2 cm (height) of its grasp region's centre, fingers open; *grab*: robosuite's finger-pad
contact test; one goal credited per step). The old rule's column is a replay of the recorded states: shown
the next goal's image sooner or later, the agent might have acted otherwise.

``--save-states`` keeps each episode's ``qpos || qvel`` per step (reset included) with its seed, for
``tests/data/lift_barrier_labels``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np  # noqa: E402

RAISED, LEVEL = 0.10, 0.04  # m: the task's LIFT_HEIGHT and LEVEL_TOL
DEFAULT_CHECKPOINT = Path(__file__).resolve().parents[1] / "assets" / "manip" / "lift-barrier-ihiql.pt"
OLD_XY_TOL, OLD_DOCK_Z_TOL = 0.025, 0.02  # the old dock's tolerances (m)


def old_goal_flags(task, hold_steps: int) -> tuple[list, int]:
    """The five goal flags by the predicates used before issue 39, on the task's current state, and *hold*'s
    count of consecutive lifted-and-level steps including this one (``hold_steps``: the count before it)."""
    from mango_manip.tasks import lift_barrier as lb

    def near(i, low, high):
        d = task.grip_pos(i) - task.end_pos(i)
        return np.hypot(d[0], d[1]) < OLD_XY_TOL and low < d[2] < high and task.gripper_opening(i) > lb.OPEN_MIN

    def grab(i):
        return task.grasping(i, task.grasp_geoms()) and task.gripper_opening(i) < lb.OPEN_MIN

    rest = lb.TABLE_TOP_Z + lb.BAR_HALF[2]
    lifted = all(task.end_pos(i)[2] > rest + lb.LIFT_HEIGHT for i in (0, 1)) and grab(0) and grab(1)
    hold_steps = hold_steps + 1 if (lifted and task.level()) else 0
    return [near(0, *lb.DESCEND_HEIGHT) and near(1, *lb.DESCEND_HEIGHT),
            near(0, -OLD_DOCK_Z_TOL, OLD_DOCK_Z_TOL) and near(1, -OLD_DOCK_Z_TOL, OLD_DOCK_Z_TOL),
            grab(0) and grab(1), lifted, hold_steps >= lb.HOLD_STEPS], hold_steps


def credited_steps(env, states) -> list:
    """The step at which each goal is first credited on a replay of an episode's ``states`` (row 0 the reset;
    None: never), by the env's own rule."""
    from mango_manip.credit import credit

    task = env.task
    task.reset_goal_counters()
    first, k = [None] * len(task.spec.goal_names), 0
    for step, state in enumerate(states[1:], start=1):
        env.set_state(state)
        reached_to = credit(task.goals_held(), k)
        for j in range(k, reached_to):
            first[j] = step
        k = reached_to
    return first


def replay(env, states) -> dict:
    """Replay one episode's states: the goals the new rule and the old rule credit, and what happened to the bar."""
    from mango_manip.tasks.lift_barrier import BAR_HALF, TABLE_TOP_Z

    task, rest = env.task, TABLE_TOP_Z + BAR_HALF[2]
    new = sum(step is not None for step in credited_steps(env, states))
    old = hold_steps = held = 0
    lowest_rise = -np.inf
    for state in states[1:]:  # row 0 is the reset, before any step
        env.set_state(state)
        flags, hold_steps = old_goal_flags(task, hold_steps)
        old += int(old < len(flags) and flags[old])  # the old env credited one goal per step
        z = [task.end_pos(i)[2] for i in (0, 1)]
        on_bar = all(all(task.fingers_touch(i, task.grasp_geoms())) for i in (0, 1))
        held += int(min(z) > rest + RAISED and abs(z[0] - z[1]) < LEVEL and on_bar)
        lowest_rise = max(lowest_rise, min(z) - rest)
    return {"new": new, "old": old, "held": held, "rise": float(lowest_rise)}


def record(policy, episodes: int, seed: int = 0, max_steps: int = 250, exclude_seeds=(), envs: int = 2):
    """Run the evaluator's episodes: (seeds, the goals the env credited per episode, each episode's states)."""
    from eval.env_pool import LocalEnvs
    from eval.evaluator import SCRIPTED_RESET, eval_seeds, run_episodes, torch_threads

    seeds = eval_seeds(episodes, seed, exclude_seeds)
    # a scripted policy reads the simulator, not the goal images or the cameras (as in evaluate_manip)
    options = SCRIPTED_RESET if getattr(policy, "runs_beside_env", False) else {"goal": 0}
    pool = LocalEnvs("lift-barrier", None, min(envs, episodes), max_steps)
    try:
        with torch_threads(1):
            outcomes, clips = run_episodes(pool, policy, [(s, options) for s in seeds], range(episodes),
                                           lambda env, obs, infos: env.state())
    finally:
        pool.close()
    credited = [int(sum(infos["agent_0"]["reached"])) for _, infos in outcomes]
    return seeds, credited, [np.array(c) for c in clips]


def main(argv=None):
    from mangobench.commands import OneLineErrorParser, nonnegative_int, positive_int

    p = OneLineErrorParser(prog="lift_barrier_credit.py", description=__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT), help="a lift-barrier run folder or checkpoint "
                   "(default: the repository's assets/manip/lift-barrier-ihiql.pt, wherever this runs from)")
    p.add_argument("--episodes", type=positive_int, default=20)
    p.add_argument("--seed", type=nonnegative_int, default=0)
    p.add_argument("--max-steps", type=positive_int, default=250)
    p.add_argument("--save-states", default=None, help="write each episode's states to this .npz")
    args = p.parse_args(argv)
    import mango_manip
    from baselines.checkpoints import load_agent
    from eval.policies import policy_for
    from mango_core.io import atomic_path, check_writable_file
    from mango_manip.tasks import task_spec

    horizon = task_spec("lift-barrier").horizon
    if args.max_steps > horizon:
        raise ValueError(f"--max-steps {args.max_steps}: a lift-barrier episode lasts at most {horizon} steps")
    if args.save_states:
        check_writable_file(args.save_states, "--save-states")  # before the episodes, not after them
    agent, config, _ = load_agent(args.checkpoint)
    if config.get("task") != "lift-barrier":  # the goals and the bar's state below are lift-barrier's
        raise ValueError(f"--checkpoint {args.checkpoint} holds a {config.get('task')} agent; this script evaluates "
                         "lift-barrier agents: pass a lift-barrier run")
    policy = policy_for(agent, config["agents"], config["action_dims"])
    seeds, credited, clips = record(policy, args.episodes, args.seed, args.max_steps, config.get("dataset_seeds", ()))
    if args.save_states:
        with atomic_path(args.save_states) as tmp:
            np.savez_compressed(tmp, seeds=np.array(seeds), credited=np.array(credited),
                                lengths=np.array([len(c) for c in clips]), states=np.concatenate(clips))
    env = mango_manip.make_env("lift-barrier", goals=False)
    rows = [replay(env, states) for states in clips]
    env.close()
    print(f"{'episode':>7s} {'credited':>8s} {'replayed':>8s} {'old rule':>8s} {'raised+held steps':>17s} {'rise (m)':>8s}")
    for ep, (goals, row) in enumerate(zip(credited, rows)):
        print(f"{ep:7d} {goals:8d} {row['new']:8d} {row['old']:8d} {row['held']:17d} {row['rise']:8.3f}")
    uncredited = sum(goals < 4 and row["held"] > 0 for goals, row in zip(credited, rows))
    print(f"{uncredited} of {len(rows)} episodes raised the bar level with both arms' fingers on it but were credited "
          f"with fewer than 4 goals (lift)")
    goals = task_spec("lift-barrier").goal_names
    for name, counts in (("credited", credited), ("old rule, replayed", [r["old"] for r in rows])):
        reached = np.array([[c > k for k in range(len(goals))] for c in counts])
        print(f"{name:>20s}: " + ", ".join(f"{g} {100 * v:.0f}%" for g, v in zip(goals, reached.mean(0))))


if __name__ == "__main__":
    from mangobench.commands import run_script

    sys.exit(run_script(main, "lift_barrier_credit.py"))
