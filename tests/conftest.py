import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any mujoco import
# tests count expert runs and camera draws, which goal images from an earlier run's cache would change;
# the cache's own tests turn it on in a temporary folder
os.environ["MANGOBENCH_CACHE"] = "off"
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    # pytest-xdist runs one test process per core; each keeps to one BLAS/torch thread so they do not contend
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402


def train_run(config: dict, run_dir, resume: bool = False, ds=None, **train_kw) -> dict:
    """``baselines.train.train`` on the dataset the config names (for a resume: the one its checkpoint names),
    loaded the way ``mango train`` loads it, unless ``ds`` is given."""
    from baselines import train as training
    from mangobench.loading import dataset_of_config

    if ds is None:
        named = training.read_checkpoint(run_dir)["config"] if resume else config
        ds = dataset_of_config(named)
    return training.train(config, run_dir, ds, resume=resume, **train_kw)


def pose_object(task, obj, pos, yaw=0.0, quat=None):
    """Put a manipulation task's free object at ``pos``, turned ``yaw`` about z (or to the wxyz ``quat``), and
    recompute the poses the predicates read."""
    import numpy as np

    if quat is None:
        task.set_free_pose(obj, np.asarray(pos, float), yaw=yaw)
    else:
        task.sim.data.set_joint_qpos(obj.joints[0], np.r_[pos, quat])
    task.sim.forward()


@pytest.fixture(autouse=True)
def _torch_threads_restored():
    """A training's ``threads`` setting is process-wide: it must not carry over into the next test."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def _made_once(tmp_path_factory, name: str, make):
    """``make(path)`` run once for the whole test run: the pytest-xdist workers share the file (the first one
    writes it, under a lock) and return its path."""
    from filelock import FileLock

    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # each worker's base folder sits in the run's common one
    out = shared / name.split(".")[0] / name
    with FileLock(str(shared / f"{name}.lock")):
        if not out.is_file():
            out.parent.mkdir(exist_ok=True)
            make(out)
    return out


@pytest.fixture(scope="session")
def small_lift_barrier(tmp_path_factory):
    """A real 10-episode lift-barrier dataset (noisy scripted expert), written by `mango_manip.datagen`."""
    from mango_manip import datagen

    return _made_once(tmp_path_factory, "lift-barrier.hdf5", lambda out: datagen.generate(
        "lift-barrier", episodes=10, val_episodes=0, workers=2, out=out, chunk_attempts=5, progress=False))


@pytest.fixture(scope="session")
def pm_oracle_40(tmp_path_factory):
    """40 noisy-oracle episodes (noise 0.5, seed 1) of the real 2x1 pointmaze, the learning tests' data."""
    import numpy as np

    from mango_loco.devdata import generate

    task = "pointmaze-medium-navigate-v0"

    def make(out):
        o, a, t = generate(task, "2x1", episodes=40, noise=0.5, seed=1, progress=False)
        with open(out.with_suffix(".tmp"), "wb") as f:  # np.savez adds .npz to a bare name
            np.savez(f, observations=o, actions=a, terminals=t, name=task, agent_conf="2x1")
        out.with_suffix(".tmp").replace(out)

    return _made_once(tmp_path_factory, "pm-oracle-40.npz", make)


@pytest.fixture(scope="session")
def pm_file(tmp_path_factory):
    """A small oracle dataset of the real 2x1 pointmaze (4 episodes, noise 0.5), written by the dev-data helper."""
    import numpy as np

    from mango_loco.devdata import generate

    task = "pointmaze-medium-navigate-v0"
    o, a, t = generate(task, "2x1", episodes=4, noise=0.5, seed=0, progress=False)
    path = tmp_path_factory.mktemp("data") / "pm.npz"
    np.savez(path, observations=o, actions=a, terminals=t, name=task, agent_conf="2x1")
    return path


@pytest.fixture
def resumed_equals_uninterrupted(tmp_path):
    """``check(config, stop, **train_kw)``: train ``config`` straight through (in ``tmp_path/"full"``) and again
    stopped at ``stop`` then resumed (``tmp_path/"part"``), assert the two final checkpoints' agent states are
    bit-identical, return the straight run's checkpoint."""
    import torch

    def check(config, stop=5, **train_kw):
        train_run(config, tmp_path / "full", progress=False, **train_kw)
        train_run({**config, "steps": stop}, tmp_path / "part", progress=False, **train_kw)
        train_run({"steps": config["steps"]}, tmp_path / "part", resume=True, progress=False, **train_kw)
        a = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)
        b = torch.load(tmp_path / "part" / "checkpoint.pt", weights_only=True)
        for k in a["agent"]:
            assert torch.equal(a["agent"][k], b["agent"][k]), k
        return a

    return check

