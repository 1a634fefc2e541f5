"""Lift-barrier episodes that raise the bar, beside the goals they were credited with.

    python scripts/lift_barrier_credit.py [--checkpoint assets/manip/lift-barrier-ihiql.pt] [--episodes 20]
        [--seed 0] [--max-steps 250]

The goals are credited in order, and *dock* is a joint stage: both grippers open around their ends at the same
step. An agent whose arms close one after the other never holds it, and then no later goal counts, even if
the arms go on to raise the bar. Per evaluation episode (the evaluator's seeds) this prints the goals reached
and, from the simulator at every step: the steps at which both ends were at least 10 cm up and level
(within 4 cm) while each arm's gripper touched its own grasp region (any finger geom), the steps at which
robosuite's finger-pad grasp test held for both arms, the lowest end's largest rise, and the goals the same
steps would be credited with under a per-arm *dock* (each arm has docked at some step since *descend*, the
other goals unchanged; a counterfactual on the recorded steps: the agent, shown the next goal's image
sooner, might have acted otherwise).
"""

from __future__ import annotations

import argparse

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

RAISED, LEVEL = 0.10, 0.04  # m: the task's LIFT_HEIGHT and LEVEL_TOL


def bar_state(env, obs, infos) -> np.ndarray:
    """[lowest end z, |z0 - z1|, arm 0 touches grip0, arm 1 touches grip1, pad grasp 0, pad grasp 1, arm 0 docked,
    arm 1 docked, the five goal flags of this step]."""
    task, model, data = env.task, env.model, env.data
    regions = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"bar_grip{i}") for i in (0, 1)]
    touch = [False, False]
    for c in data.contact[: data.ncon]:
        for region, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, other) or ""
            for i in (0, 1):
                touch[i] |= region == regions[i] and name.startswith(f"gripper{i}_")
    z = [task.end_pos(i)[2] for i in (0, 1)]
    holds = infos["agent_0"]["holds"]
    return np.array([min(z), abs(z[0] - z[1]), *touch, task.grab(0), task.grab(1), task.dock(0), task.dock(1), *holds],
                    dtype=float)


def goals_with_per_arm_dock(states) -> int:
    """The goals credited in order, one per step as the env credits them, with *dock* counted once each arm
    has docked at some step since *descend* was credited."""
    k, docked = 0, np.zeros(2, bool)
    for row in states[1:]:  # row 0 is the reset
        flags = row[8:13] > 0
        if k >= 1:
            docked |= row[6:8] > 0
        flags[1] = docked.all()
        if k < len(flags) and flags[k]:
            k += 1
    return k


def credit(policy, episodes: int, seed: int = 0, max_steps: int = 250, exclude_seeds=(), envs: int = 2):
    """Per episode: (goals reached, raised-and-held steps, pad-grasp steps, largest rise of the lower end, goals
    under a per-arm dock)."""
    from eval.env_pool import LocalEnvs
    from eval.evaluator import SCRIPTED_RESET, eval_seeds, run_episodes, torch_threads
    from mango_manip.arena import TABLE_TOP_Z
    from mango_manip.tasks.lift_barrier import BAR_HALF

    rest = TABLE_TOP_Z + BAR_HALF[2]
    seeds = eval_seeds(episodes, seed, exclude_seeds)
    # a scripted policy reads the simulator, not the goal images or the cameras (as in evaluate_manip)
    options = SCRIPTED_RESET if getattr(policy, "runs_beside_env", False) else {"goal": 0}
    pool = LocalEnvs("lift-barrier", None, min(envs, episodes), max_steps)
    try:
        with torch_threads(1):
            outcomes, clips = run_episodes(pool, policy, [(s, options) for s in seeds], range(episodes), bar_state)
    finally:
        pool.close()
    rows = []
    for (_, infos), states in zip(outcomes, clips):
        s = np.array(states)
        held = (s[:, 0] > rest + RAISED) & (s[:, 1] < LEVEL) & (s[:, 2] > 0) & (s[:, 3] > 0)
        rows.append((int(sum(infos["agent_0"]["reached"])), int(held.sum()), int(((s[:, 4] > 0) & (s[:, 5] > 0)).sum()),
                     float(s[:, 0].max() - rest), goals_with_per_arm_dock(s)))
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="assets/manip/lift-barrier-ihiql.pt")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-steps", type=int, default=250)
    args = p.parse_args(argv)
    from baselines.checkpoints import load_agent
    from eval.policies import policy_for

    agent, config, _ = load_agent(args.checkpoint)
    policy = policy_for(agent, config["agents"], config["action_dims"])
    rows = credit(policy, args.episodes, args.seed, args.max_steps, config.get("dataset_seeds", ()))
    print(f"{'episode':>7s} {'goals reached':>13s} {'raised+held steps':>17s} {'pad-grasp steps':>15s} {'rise (m)':>8s} "
          f"{'per-arm dock':>12s}")
    for ep, (goals, held, pads, rise, per_arm) in enumerate(rows):
        print(f"{ep:7d} {goals:13d} {held:17d} {pads:15d} {rise:8.3f} {per_arm:12d}")
    uncredited = sum(goals < 4 and held > 0 for goals, held, *_ in rows)
    print(f"{uncredited} of {len(rows)} episodes raised the bar level with both arms on it but were credited "
          f"with fewer than 4 goals (lift)")
    from mango_manip.tasks import task_spec

    goals = task_spec("lift-barrier").goal_names
    for name, col in (("as credited", 0), ("with a per-arm dock", 4)):
        reached = np.array([[r[col] > k for k in range(len(goals))] for r in rows])
        print(f"{name:>20s}: " + ", ".join(f"{g} {100 * v:.0f}%" for g, v in zip(goals, reached.mean(0))))


if __name__ == "__main__":
    main()
