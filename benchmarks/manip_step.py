"""Bimanual env speed in one run: raw mj_step, robosuite step without rendering, the ParallelEnv step with
both agent cameras, and the agent-view render rate per camera (with and without shadows/multisampling).

    python benchmarks/manip_step.py [--name lift-barrier] [--steps 200] [--repeats 3]

Rates are interleaved per repeat so machine noise hits them alike; the best repeat is reported (the 2-core
box is shared, and the best is the closest to what the code costs).
"""

import argparse
import json
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

import mango_manip
from mango_manip.arena import AGENT_CAMERAS
from mango_manip.render import Camera, backend


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--name", default="lift-barrier", choices=mango_manip.TASKS)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)

    env = mango_manip.make_env(a.name, goals=False)
    env.reset(seed=0)
    model, data = env.model, env.data
    rng = np.random.default_rng(0)
    actions = [{ag: np.r_[rng.uniform(-0.3, 0.3, 7), rng.choice([-1.0, 1.0])].astype(np.float32)
                for ag in env.possible_agents} for _ in range(a.steps)]
    effects_cam = Camera(model, 64, 64, effects=True)
    plain_cam = Camera(model, 64, 64, effects=False)
    rates = {k: [] for k in ("mj_step", "env_step_no_render", "env_step_two_cameras", "camera_fps", "camera_fps_effects")}
    substeps = int(round(1.0 / (env.task.control_freq * model.opt.timestep)))
    for _ in range(a.repeats):
        env.reset(seed=0, options={"goals": False})
        state = env.state()
        t = time.perf_counter()
        for _ in range(a.steps * substeps):
            mujoco.mj_step(model, data)
        rates["mj_step"].append(a.steps * substeps / (time.perf_counter() - t))
        env.set_state(state)

        env.reset(seed=0, options={"goals": False})
        t = time.perf_counter()
        for act in actions:
            env.task.step(env.task_action(act))
        rates["env_step_no_render"].append(a.steps / (time.perf_counter() - t))

        env.reset(seed=0, options={"goals": False})
        t = time.perf_counter()
        for act in actions:
            env.step(act)
            if not env.agents:
                env.reset(seed=0, options={"goals": False})
        rates["env_step_two_cameras"].append(a.steps / (time.perf_counter() - t))

        for key, cam in (("camera_fps", plain_cam), ("camera_fps_effects", effects_cam)):
            n = max(20, a.steps // 2)
            t = time.perf_counter()
            for k in range(n):
                cam.render(data, AGENT_CAMERAS[k % 2])
            rates[key].append(n / (time.perf_counter() - t))
    best = {k: round(max(v), 1) for k, v in rates.items()}
    out = {"task": a.name, "backend": backend(), "steps": a.steps, "repeats": a.repeats,
           "substeps_per_control_step": substeps, "best": best,
           "all": {k: [round(x, 1) for x in v] for k, v in rates.items()},
           "load_avg_1min": round(os.getloadavg()[0], 2)}
    print(json.dumps(out, indent=1))
    print(f"{a.name} [{backend()}]: mj_step {best['mj_step']:.0f}/s ({best['mj_step'] / substeps:.0f} control steps/s "
          f"of physics), env step {best['env_step_no_render']:.0f}/s without rendering, "
          f"{best['env_step_two_cameras']:.1f}/s with both agent cameras; one 64x64 agent view "
          f"{best['camera_fps']:.0f} frames/s ({best['camera_fps_effects']:.0f} with shadows+4x MSAA)")
    env.close()
    effects_cam.close()
    plain_cam.close()


if __name__ == "__main__":
    main()
