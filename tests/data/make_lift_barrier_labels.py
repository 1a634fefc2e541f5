"""Record the labelled lift-barrier episodes of tests/data/lift_barrier_labels, and draw their contact sheets.

    python tests/data/make_lift_barrier_labels.py record [--demo-states runs/credit/ihiql-100.npz]
    python tests/data/make_lift_barrier_labels.py sheets [--out runs/label_sheets]
    python tests/data/make_lift_barrier_labels.py agreement

``record`` runs every source below and writes ``episodes.npz``: per step (reset included) the simulator state
``qpos`` (float64) and ``qvel`` (float32), with each episode's source, seed and length. The agents' episodes
are the evaluator's (its seeds, 250 steps, one torch thread); ``--demo-states`` takes the demo agents'
episodes from a file written by ``scripts/lift_barrier_credit.py --save-states`` instead of running them
again. ``sheets`` draws one contact sheet per episode: the global camera at 12 steps spread over the
episode, cropped to the table, each with its step number and, below it, a close-up of each grasp region seen
along the bar (the global camera looks across it, so that the finger gap runs along its line of sight). ``labels.json`` is written by hand from the sheets
(README.md beside it says how); tests/test_lift_barrier_labels.py replays the states against it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT), str(ROOT / "scripts")]

from mango_core.process_setup import prepare_entry_point  # noqa: E402

prepare_entry_point()

import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent / "lift_barrier_labels"
MAX_STEPS = 250
SHEET_FRAMES = 12
CROP = (slice(130, 430), slice(110, 530))  # rows, columns of the 640 x 640 global camera: the table and the bar

# (source, what drives the arms, episodes); seeds: the evaluator's for agents, 1000 + k for the scripted ones
SOURCES = [
    ("ihiql-demo", "assets/manip/lift-barrier-ihiql.pt", 16),
    ("gcmbc", "assets/manip/lift-barrier-gcmbc.pt", 12),
    ("gcmbc-600-steps", "runs/lb/gcmbc-weak/checkpoint.pt", 12),
    ("expert-noise-0.1", {"noise": 0.1, "jitter": 3}, 6),
    ("expert-noise-0.5", {"noise": 0.5, "jitter": 3}, 6),
    ("expert-unsynced", {"noise": 0.1, "jitter": 30, "sync": False}, 4),
    ("random", None, 6),
]


def scripted_episode(env, seed, expert_kwargs):
    """States of one episode of the noisy expert (or uniform random actions, ``expert_kwargs`` None)."""
    from mango_manip.expert import make_expert

    env.reset(seed=seed, options={"goals": False, "images": False})
    rng = np.random.default_rng(seed)
    expert = None if expert_kwargs is None else make_expert(env, seed=seed, **expert_kwargs)
    states, done_at = [env.state()], None
    for step in range(MAX_STEPS):
        if expert is None:
            act = {a: rng.uniform(-1, 1, 8).astype(np.float32) for a in env.possible_agents}
        else:
            act = expert.act()
        env.task.control_step(env.task_action(act))  # the task directly: the episode never ends on a credit
        states.append(env.state())
        if expert is not None and done_at is None and expert.done:
            done_at = step
        if done_at is not None and step >= done_at + 20:
            break
    return np.array(states)


def record_source(source, drive, count, env, demo_states=None):
    """One source's episodes: [(seed, states)]."""
    import lift_barrier_credit
    from baselines.checkpoints import load_agent
    from eval.policies import policy_for

    if source == "ihiql-demo" and demo_states:
        z = np.load(demo_states)
        clips = np.split(z["states"], np.cumsum(z["lengths"])[:-1])
        # every episode the env credited fewer than five goals, then the first successes, up to ``count``
        failed = [i for i in range(len(clips)) if z["credited"][i] < 5]
        order = failed + [i for i in range(len(clips)) if z["credited"][i] == 5]
        return [(int(z["seeds"][i]), clips[i]) for i in sorted(order[:count])]
    if isinstance(drive, str):
        agent, config, _ = load_agent(ROOT / drive)
        policy = policy_for(agent, config["agents"], config["action_dims"])
        seeds, _, clips = lift_barrier_credit.record(policy, count, 0, MAX_STEPS, config.get("dataset_seeds", ()))
        return list(zip(seeds, clips))
    base = 1000 + 100 * [s for s, *_ in SOURCES].index(source)
    return [(base + k, scripted_episode(env, base + k, drive)) for k in range(count)]


def record(demo_states=None, parts=Path("runs/label_sources")):
    """Record every source (each kept in ``parts`` as it is done, so that a rerun goes on), then write
    ``episodes.npz``."""
    import mango_manip

    parts.mkdir(parents=True, exist_ok=True)
    env = mango_manip.make_env("lift-barrier", goals=False)
    episodes = []  # (source, seed, states)
    for source, drive, count in SOURCES:
        part = parts / f"{source}.npz"
        if not part.exists():
            got = record_source(source, drive, count, env, demo_states)
            np.savez(part, seeds=np.array([s for s, _ in got]), lengths=np.array([len(c) for _, c in got]),
                     states=np.concatenate([c for _, c in got]))
        z = np.load(part)
        clips = np.split(z["states"], np.cumsum(z["lengths"])[:-1])
        episodes += [(source, int(seed), clip) for seed, clip in zip(z["seeds"], clips)]
        print(f"{source}: {len(clips)} episodes", flush=True)
    env.close()
    states = np.concatenate([s for *_, s in episodes])
    nq = 25
    HERE.mkdir(exist_ok=True)
    np.savez_compressed(HERE / "episodes.npz", qpos=states[:, :nq], qvel=states[:, nq:].astype(np.float32),
                        lengths=np.array([len(s) for *_, s in episodes]), seeds=np.array([s for _, s, _ in episodes]),
                        sources=np.array([src for src, *_ in episodes]))
    print(f"{len(episodes)} episodes, {len(states)} states -> {HERE / 'episodes.npz'}")


def load_episodes():
    z = np.load(HERE / "episodes.npz")
    states = np.concatenate([z["qpos"], z["qvel"].astype(np.float64)], axis=1)
    clips = np.split(states, np.cumsum(z["lengths"])[:-1])
    return [(str(src), int(seed), clip) for src, seed, clip in zip(z["sources"], z["seeds"], clips)]


TOLERANCE = 3  # steps: a credit this close outside a label's bracket still agrees


def judge(credited, label, frames):
    """One goal: ``agree``, ``credited early`` (before the last frame labelled not yet), ``credited late``
    (after the frame labelled reached), ``credit denied`` (labelled reached, never credited) or ``credited,
    label never``."""
    if label is None:
        return "agree" if credited is None else "credited, label never"
    if credited is None:
        return "credit denied"
    before = max([f for f in frames if f < label], default=0)
    if credited <= before - TOLERANCE:
        return "credited early"
    if credited > label + TOLERANCE:
        return "credited late"
    return "agree"


def agreement():
    """Per labelled episode and goal: (episode, goal, kind, credited step, labelled step)."""
    import json

    import lift_barrier_credit
    import mango_manip

    labels = json.loads((HERE / "labels.json").read_text())["episodes"]
    env = mango_manip.make_env("lift-barrier", goals=False)
    env.reset(seed=0, options={"goals": False, "images": False})
    goals = env.goal_names
    rows = []
    for ep, ((_, _, states), label) in enumerate(zip(load_episodes(), labels)):
        credited = lift_barrier_credit.credited_steps(env, states)
        frames = sheet_steps(len(states))
        for goal, c in zip(goals, credited):
            rows.append((ep, goal, judge(c, label["reached"][goal], frames), c, label["reached"][goal]))
    env.close()
    return rows


def table(rows):
    """The agreement table: per goal, how many episodes fall in each kind."""
    kinds = ["agree", "credited early", "credited late", "credit denied", "credited, label never"]
    goals = list(dict.fromkeys(goal for _, goal, *_ in rows))
    lines = ["| goal | " + " | ".join(kinds) + " |", "|---" * (len(kinds) + 1) + "|"]
    for goal in goals:
        counts = [sum(1 for _, g, k, *_ in rows if g == goal and k == kind) for kind in kinds]
        lines.append(f"| {goal} | " + " | ".join(map(str, counts)) + " |")
    return "\n".join(lines)


def sheet_steps(length):
    return sorted({int(round(s)) for s in np.linspace(0, length - 1, SHEET_FRAMES)})


def close_up(task, i):
    """A free camera on arm i's grasp region, looking along the bar from beyond its end, a little from above:
    the finger gap runs left to right in it, and the bar's top face shows."""
    import mujoco

    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = task.end_pos(i)
    cam.distance, cam.elevation = 0.25, -15.0
    cam.azimuth = np.degrees(task.bar_yaw()) + (90.0 if i == 0 else -90.0)
    return cam


def frame_panel(env, close_camera, state):
    """The global camera's view of the table above the two close-ups (arm 0's, arm 1's) at one state;
    ``close_camera``: a 210 x 210 ``mango_manip.render.Camera`` of the env's model."""
    env.set_state(state)
    overview = env.render()[CROP]
    ups = [close_camera.render(env.data, close_up(env.task, i)) for i in (0, 1)]
    return np.concatenate([overview, np.concatenate(ups, axis=1)], axis=0)


def sheets(out, episodes=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mango_manip
    from mango_manip.render import Camera

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = mango_manip.make_env("lift-barrier", goals=False, render_size=(640, 640))
    env.reset(seed=0, options={"goals": False, "images": False})
    close_camera = Camera(env.model, 210, 210)
    for ep, (source, seed, states) in enumerate(load_episodes() if episodes is None else episodes):
        steps = sheet_steps(len(states))
        fig, axes = plt.subplots(3, 4, figsize=(16.8, 16.5))
        for ax in axes.flat:
            ax.axis("off")
        for ax, step in zip(axes.flat, steps):
            ax.imshow(frame_panel(env, close_camera, states[step]))
            ax.set_title(f"step {step}", fontsize=15)
        fig.suptitle(f"episode {ep}: {source}, seed {seed}, {len(states) - 1} steps (below each view: "
                     f"close-ups of agent 0's red end, agent 1's blue end)", fontsize=15)
        fig.tight_layout()
        fig.savefig(out / f"{ep:02d}_{source}_seed{seed}.png", dpi=60)
        plt.close(fig)
    close_camera.close()
    env.close()
    print(f"contact sheets -> {out}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("record")
    r.add_argument("--demo-states", default=None)
    s = sub.add_parser("sheets")
    s.add_argument("--out", default="runs/label_sheets")
    sub.add_parser("agreement", help="print the credit against the labels, per goal and per disagreement")
    args = p.parse_args(argv)
    if args.command == "record":
        record(args.demo_states)
    elif args.command == "sheets":
        sheets(args.out)
    else:
        rows = agreement()
        print(table(rows))
        for ep, goal, kind, credited, label in rows:
            if kind != "agree":
                print(f"episode {ep} {goal}: {kind} (credited at {credited}, labelled {label})")


if __name__ == "__main__":
    main()
