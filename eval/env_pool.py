"""The evaluator's envs: K envs of one task, in this process or spread over worker processes.

The policy stays in the parent and acts for the live envs of a group in one batched call; the envs step in
their workers, the way gymnasium's ``AsyncVectorEnv`` works, except that one worker may hold several envs
(locomotion runs 25 cheap envs on 2 cores) and that two groups take turns, so the parent's forward pass
runs while the workers step the other group. Workers are spawned, not forked: the parent holds torch
and GL state that must not be copied into children. Scripted policies read the simulator (the manipulation
expert, the maze oracle), so they run beside their env, in its worker. An episode's outcome depends only on
its seed and the policy, never on K or on the worker that ran it.

A pool has ``info`` (task facts the evaluator reads), ``reset(slot, seed, options, scripted, frame)``,
``step(slots, actions)`` (``actions`` None for the slots a scripted policy drives) and ``close()``; a reset
or step returns per slot ``(obs, infos, done, frame)``, ``frame`` being ``frame(env, obs, infos)`` for a
recorded episode and None otherwise. ``submit(slots, actions)`` starts a step and ``collect(handle)``
returns its results; ``groups`` splits the slots into the sets the evaluator steps in turn, so that the
workers step one set while the policy acts for the next (two sets, each one env per worker, when every
worker holds at least two envs; one set otherwise).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
import traceback
from dataclasses import dataclass

import mango_manip
from mango_core.blas import single_threaded_blas
from mango_core.process_setup import quiet_third_party_logs, use_offscreen_gl

# A process that sleeps in a blocking read between lockstep steps came back to its next step at half speed
# on the shared 2-core VM (an env step took 23 ms in a worker where it takes 12 ms in a loop), and the
# parent's forward pass likewise; polling, yielding the core to anyone runnable, keeps them warm. Past
# this many seconds a wait blocks.
SPIN_S = 0.2


def _wait(conn):
    end = time.perf_counter() + SPIN_S
    while not conn.poll():
        if time.perf_counter() > end:
            conn.poll(None)
            break
        os.sched_yield()
    return conn.recv()


def family_of(task: str) -> str:
    return "manip" if task in mango_manip.TASKS else "loco"


def make_envs(task: str, agent_conf: str | None, count: int, max_steps: int | None = None, obs: str | None = None):
    """``obs``: what a manipulation env's agents observe (``pixels``, the default, or ``state``); locomotion envs
    observe state vectors only."""
    kwargs = {"max_episode_steps": max_steps} if max_steps else {}
    if family_of(task) == "manip":
        return [mango_manip.make_env(task, obs=obs, **kwargs) for _ in range(count)]
    if obs not in (None, "state"):
        raise ValueError(f"{task} observes state vectors only, not {obs}")
    # here: mango_loco brings gymnasium and pettingzoo (about 1 s, measured on a loaded 2-core machine), which
    # `import eval.evaluator` and a manipulation worker do without
    from mango_loco import make_env

    return [make_env(task, agent_conf, **kwargs) for _ in range(count)]


@dataclass
class EnvInfo:
    task_name: str
    agent_conf: str
    goal_names: tuple
    num_tasks: int


def env_info(env) -> EnvInfo:
    return EnvInfo(env.task_name, getattr(env, "agent_conf", "2x1arm"), tuple(getattr(env, "goal_names", ())),
                   int(getattr(env, "num_tasks", len(getattr(env, "goal_names", ())))))


class _Slot:
    """One env with what drives it this episode: its scripted controller and its frame function, if any."""

    def __init__(self, env):
        self.env, self.controller, self.frame, self.obs, self.goals = env, None, None, None, None

    def _result(self, obs, infos):
        self.obs = obs
        first = next(iter(infos.values()))
        if "goal" in first:
            self.goals = {a: infos[a]["goal"] for a in infos}
        frame = self.frame(self.env, obs, infos) if self.frame is not None else None
        return obs, infos, not self.env.agents, frame

    def reset(self, seed, options, scripted, frame):
        self.frame = frame
        obs, infos = self.env.reset(seed=seed, options=options)
        self.controller = scripted.controller(self.env, seed) if scripted is not None else None
        return self._result(obs, infos)

    def step(self, action):
        if action is None:
            action = self.controller.act(self.obs, self.goals)
        obs, _, _, _, infos = self.env.step(action)
        return self._result(obs, infos)


class LocalEnvs:
    """All K envs in this process."""

    def __init__(self, task, agent_conf, count, max_steps=None, obs=None):
        self._slots = [_Slot(env) for env in make_envs(task, agent_conf, count, max_steps, obs)]
        self.size = count
        self.info = env_info(self._slots[0].env)

    def reset(self, slot, seed, options, scripted=None, frame=None):
        return self._slots[slot].reset(seed, options, scripted, frame)

    def step(self, slots, actions):
        return [self._slots[s].step(a) for s, a in zip(slots, actions)]

    @property
    def groups(self) -> list[list[int]]:
        return [list(range(self.size))]  # one process: nothing to overlap

    def submit(self, slots, actions):
        return slots, actions

    def collect(self, handle):
        return self.step(*handle)

    def close(self):
        for slot in self._slots:
            slot.env.close()


def _describe(exc):
    return type(exc).__name__, str(exc), traceback.format_exc()


def _reraise(w, kind, message, tb):
    # bad input (an unknown option, a bad seed) stays the one-line error the user would get in-process
    if kind in ("ValueError", "FileNotFoundError"):
        raise {"ValueError": ValueError, "FileNotFoundError": FileNotFoundError}[kind](message)
    raise RuntimeError(f"evaluation worker {w} failed: {kind}: {message}\n{tb}")


def _serve(conn, task, agent_conf, count, max_steps, obs):
    # Ctrl-C reaches the whole process group: the parent stops the evaluation and closes its workers, which
    # would otherwise die mid-reply and leave it a broken pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    quiet_third_party_logs()  # a spawned worker starts without its parent's logging set-up
    with single_threaded_blas():  # a simulator process on a core of its own; see mango_core.blas
        _serve_envs(conn, task, agent_conf, count, max_steps, obs)


def _serve_envs(conn, task, agent_conf, count, max_steps, obs):
    try:
        slots = LocalEnvs(task, agent_conf, count, max_steps, obs)
        conn.send(("ok", slots.info))
    except BaseException as exc:  # the parent re-raises it
        conn.send(("error", _describe(exc)))
        return
    try:
        while True:
            command, payload = _wait(conn)
            if command == "close":
                slots.close()
                conn.send(("ok", None))
                return
            try:
                if command == "reset":
                    out = slots.reset(*payload)
                else:
                    out = slots.step(*payload)
                conn.send(("ok", out))
            except BaseException as exc:
                conn.send(("error", _describe(exc)))
    except (OSError, EOFError):  # the parent closed its end first (Ctrl-C, an error): no one to answer
        slots.close()


class WorkerEnvs:
    """K envs spread over ``workers`` spawned processes (env ``slot`` lives in worker ``slot % workers``)."""

    def __init__(self, task, agent_conf, count, workers, max_steps=None, obs=None):
        ctx = mp.get_context("spawn")
        use_offscreen_gl()  # spawned children copy the environment at start
        self.workers, self.size = min(workers, count), count
        self._conns, self._procs = [], []
        # replies come back in the order each worker got its requests; one collected out of turn waits here
        self._tickets, self._replies, self._issued = [], {}, 0
        for w in range(self.workers):
            parent, child = ctx.Pipe()
            local = len(range(w, count, self.workers))
            proc = ctx.Process(target=_serve, args=(child, task, agent_conf, local, max_steps, obs), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
            self._tickets.append([])
        try:
            infos = [self._receive(w) for w in range(self.workers)]
        except BaseException:
            self.close()  # a worker that failed to build its envs takes the others down with it
            raise
        self.info = infos[0]

    def _receive(self, w):
        try:
            status, payload = _wait(self._conns[w])
        except EOFError:
            raise RuntimeError(f"evaluation worker {w} died (exit code {self._procs[w].exitcode})") from None
        if status == "error":
            _reraise(w, *payload)
        return payload

    def _where(self, slot):
        return slot % self.workers, slot // self.workers

    def _send(self, w, command, payload) -> int:
        self._conns[w].send((command, payload))
        self._issued += 1
        self._tickets[w].append(self._issued)
        return self._issued

    def _reply(self, w, ticket):
        while ticket not in self._replies:
            oldest = self._tickets[w].pop(0)  # before the read: a request whose reply raised is answered
            self._replies[oldest] = self._receive(w)
        return self._replies.pop(ticket)

    @property
    def groups(self) -> list[list[int]]:
        if self.size < 2 * self.workers:
            return [list(range(self.size))]
        by_half = [[], []]
        for slot in range(self.size):
            by_half[self._where(slot)[1] % 2].append(slot)
        return by_half

    def reset(self, slot, seed, options, scripted=None, frame=None):
        w, local = self._where(slot)
        return self._reply(w, self._send(w, "reset", (local, seed, options, scripted, frame)))

    def submit(self, slots, actions):
        by_worker = {}
        for slot, action in zip(slots, actions):
            w, local = self._where(slot)
            by_worker.setdefault(w, ([], []))
            by_worker[w][0].append(local)
            by_worker[w][1].append(action)
        return slots, {w: self._send(w, "step", payload) for w, payload in by_worker.items()}  # all step at once

    def collect(self, handle):
        slots, tickets = handle
        results = {w: iter(self._reply(w, t)) for w, t in tickets.items()}
        return [next(results[self._where(s)[0]]) for s in slots]

    def step(self, slots, actions):
        return self.collect(self.submit(slots, actions))

    def close(self):
        for w, conn in enumerate(self._conns):
            try:
                conn.send(("close", None))
                self._receive(w)
            except Exception:  # a worker that already failed or died: closing it must not raise
                pass
            conn.close()
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()


def default_workers() -> int:
    """Worker processes when the caller names none: one per core."""
    return os.cpu_count() or 1


# Worker processes pay for their start (spawn, simulator import, env build: ~1.8 s for a maze, ~3 s for a
# bimanual task on the Intel Xeon) and for a pipe round trip each step; the default keeps an evaluation in
# the caller's process below this many env steps (episodes x steps per episode). Measured there, idle:
# 25 antmaze episodes x 1000 steps 9.7 s in-process against 8.4 s on two workers; pointmaze, whose step
# is ~0.1 ms, 2.4 s against 3.7 s, so its envs never go to workers (beside two trainings: 3.8 against
# 14 s); a manipulation step with both agent cameras takes ~10 ms. A scripted manipulation controller's
# episodes skip the cameras (a step ~3 ms): measured on the AMD EPYC, idle, the expert's 10 episodes x 250
# steps took 7.1 s in-process against 11.6 s on two workers, 40 episodes 27.1 against 27.0 s, and the
# random policy's 100 x 50 steps 29.0 against 26.3 s.
STEPS_BEFORE_WORKERS = {"manip": 500, "manip-scripted": 5_000, "loco": 20_000, "pointmaze": None}
LOCO_HORIZON = 1000  # ogbench's step limit of every maze here
MANIP_MIN_HORIZON = 250  # the shortest manipulation horizon


def workers_pay(task: str, episodes: int, max_steps: int | None = None, scripted: bool = False) -> bool:
    """Whether an evaluation of ``episodes`` episodes of at most ``max_steps`` steps (default: the task's
    horizon) is long enough for the default worker processes to pay for themselves. ``scripted``: the policy
    is a scripted controller (``runs_beside_env``), whose manipulation episodes draw no camera views."""
    family = family_of(task)
    key = "pointmaze" if task.startswith("pointmaze-") else family
    if family == "manip" and scripted:
        key = "manip-scripted"
    if STEPS_BEFORE_WORKERS[key] is None:
        return False
    if max_steps is None and key == "manip":
        # full-length episodes (every horizon is >= 250 steps, and one episode has one env anyway); the task
        # file, which would tell the horizon, imports robosuite, which the parent otherwise never loads
        return True
    horizon = max_steps or (MANIP_MIN_HORIZON if family == "manip" else LOCO_HORIZON)
    return episodes * horizon >= STEPS_BEFORE_WORKERS[key]


def make_pool(task, agent_conf, count, workers=None, max_steps=None, obs=None):
    """K envs in ``workers`` processes (default: one per core, at most K); 0 or 1: in this process. The
    evaluator passes 0 where ``workers_pay`` says the run is too short. ``obs``: as ``make_envs``."""
    workers = min(count, default_workers()) if workers is None else workers
    if workers <= 1:  # one worker would only add a pipe between the policy and its env
        return LocalEnvs(task, agent_conf, count, max_steps, obs)
    return WorkerEnvs(task, agent_conf, count, workers, max_steps, obs)
