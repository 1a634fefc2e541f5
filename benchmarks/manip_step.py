"""Bimanual env speed in one run: the agent-view render rate (full and light meshes), raw mj_step, robosuite's
own step and ours (control.py) without rendering, the ParallelEnv step with both agent cameras, and the
evaluator's rate with the committed pixel IHIQL agents for K = 1 (in process) and K = 2 (two workers).

    python benchmarks/manip_step.py [--name lift-barrier] [--steps 200] [--repeats 3] [--eval-episodes 4]

Rates are interleaved per repeat so machine noise hits them alike; the best repeat is reported (the 2-core
box is shared, and the best is the closest to what the code costs). Evaluation rates are env steps per
second of wall time, goal-image rollouts and worker start-up included.
"""

import argparse
import json
import os
import platform
import sys
import time

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import mujoco
import numpy as np

import mango_manip
from mango_manip.arena import AGENT_CAMERAS
from mango_manip.light_meshes import light_model
from mango_manip.render import Camera, backend

DEMO = "assets/manip/lift-barrier-ihiql.pt"


def cpu_name():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def eval_rate(name, envs, workers, episodes, max_steps):
    from baselines.checkpoints import load_agent
    from eval.policies import policy_for
    from eval.evaluator import evaluate

    agent, config, _ = load_agent(DEMO)
    policy = policy_for(agent, config["agents"], config["action_dims"])
    t = time.perf_counter()
    evaluate(policy, name, episodes=episodes, envs=envs, workers=workers, max_steps=max_steps, progress=False)
    wall = time.perf_counter() - t
    return episodes * max_steps / wall, wall  # an upper bound on steps: episodes that finish early count whole


def time_rounds(env, actions, steps: dict, cameras: dict, repeats: int, substeps: int) -> dict:
    """Rates (per second) of every variant, one list entry per round: raw physics, the env steps without
    rendering, the full env step with both agent cameras, and one camera view of each mesh set."""
    model, data = env.model, env.data
    rates = {k: [] for k in ("mj_step", *steps, "env_step_two_cameras", *cameras)}
    for _ in range(repeats):
        env.reset(seed=0, options={"goals": False})
        t = time.perf_counter()
        for _ in range(len(actions) * substeps):
            mujoco.mj_step(model, data)
        rates["mj_step"].append(len(actions) * substeps / (time.perf_counter() - t))
        for key, step in steps.items():
            env.reset(seed=0, options={"goals": False})
            t = time.perf_counter()
            for act in actions:
                step(act)
            rates[key].append(len(actions) / (time.perf_counter() - t))

        env.reset(seed=0, options={"goals": False})
        t = time.perf_counter()
        for act in actions:
            env.step(act)
            if not env.agents:
                env.reset(seed=0, options={"goals": False})
        rates["env_step_two_cameras"].append(len(actions) / (time.perf_counter() - t))

        for key, cam in cameras.items():
            n = max(20, len(actions) // 2)
            t = time.perf_counter()
            for k in range(n):
                cam.render(data, AGENT_CAMERAS[k % 2])
            rates[key].append(n / (time.perf_counter() - t))
    return rates


def print_summary(out: dict, eval_episodes: int, eval_max_steps: int) -> None:
    best = out["best"]
    print(f"{out['task']} [{backend()}, {out['cpu']}]:")
    print(f"  one 64x64 agent view: {best['camera_fps_full']:.0f} frames/s full meshes, {best['camera_fps_light']:.0f} light")
    print(f"  mj_step {best['mj_step']:.0f}/s ({best['mj_step'] / out['substeps_per_control_step']:.0f} control steps/s of physics); env step "
          f"without rendering: robosuite's {best['robosuite_step_no_render']:.0f}/s, ours {best['env_step_no_render']:.0f}/s; "
          f"with both agent cameras {best['env_step_two_cameras']:.1f}/s")
    if eval_episodes:
        print(f"  evaluation ({eval_episodes} episodes x {eval_max_steps} steps, pixel IHIQL): "
              f"K=1 {best['eval_steps_k1']:.1f} env steps/s, K=2 (2 workers) {best['eval_steps_k2']:.1f}")


def main(argv=None):
    from mango_manip.tasks import task_spec
    from mangobench.commands import OneLineErrorParser, nonnegative_int, positive_int

    p = OneLineErrorParser(prog="manip_step.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--name", default="lift-barrier", choices=mango_manip.TASKS)
    p.add_argument("--steps", type=positive_int, default=200)
    p.add_argument("--repeats", type=positive_int, default=3)
    p.add_argument("--eval-episodes", type=nonnegative_int, default=4, help="episodes of each evaluation rate (0: skip them)")
    p.add_argument("--eval-max-steps", type=positive_int, default=100)
    a = p.parse_args(argv)
    horizon = task_spec(a.name).horizon
    if a.eval_max_steps > horizon:
        p.error(f"--eval-max-steps {a.eval_max_steps}: a {a.name} episode lasts at most {horizon} steps")

    env = mango_manip.make_env(a.name, goals=False)
    env.reset(seed=0)
    model = env.model
    rng = np.random.default_rng(0)
    actions = [{ag: np.r_[rng.uniform(-0.3, 0.3, 7), rng.choice([-1.0, 1.0])].astype(np.float32)
                for ag in env.possible_agents} for _ in range(a.steps)]
    cameras = {"camera_fps_full": Camera(model, 64, 64), "camera_fps_light": Camera(light_model(env.task.sim_xml, model), 64, 64)}
    steps = {"robosuite_step_no_render": lambda act: env.task.step(env.task_action(act)),
             "env_step_no_render": lambda act: env.task.control_step(env.task_action(act))}
    substeps = int(round(1.0 / (env.task.control_freq * model.opt.timestep)))
    rates = time_rounds(env, actions, steps, cameras, a.repeats, substeps)
    best = {k: round(max(v), 1) for k, v in rates.items()}
    if a.eval_episodes:
        for key, envs, workers in (("eval_steps_k1", 1, 0), ("eval_steps_k2", 2, 2)):
            rate, wall = eval_rate(a.name, envs, workers, a.eval_episodes, a.eval_max_steps)
            best[key] = round(rate, 1)
    out = {"task": a.name, "cpu": cpu_name(), "cores": os.cpu_count(), "backend": backend(), "steps": a.steps,
           "repeats": a.repeats, "substeps_per_control_step": substeps, "best": best,
           "all": {k: [round(x, 1) for x in v] for k, v in rates.items()}, "load_avg_1min": round(os.getloadavg()[0], 2)}
    print(json.dumps(out, indent=1))
    print_summary(out, a.eval_episodes, a.eval_max_steps)
    env.close()
    for cam in cameras.values():
        cam.close()


if __name__ == "__main__":
    from mangobench.commands import run_script

    sys.exit(run_script(main, "manip_step.py"))
