"""Dataset files: loader round trip, per-agent views, OGBench .npz files, and a clear error for every bad file."""

import shutil

import h5py
import numpy as np
import pytest

from mango_loco import dataset_files, load_dataset
from mango_loco.datagen import generate
from mango_loco.partitions import ANT_CONFS, resolve
from mango_loco.tasks import make_ogbench
from mangobench.cli import main as mango
from mango_core.paths import split_path
from mango_core.hdf5 import write_h5

POINT = "pointmaze-medium-navigate-v0"


@pytest.fixture(scope="module")
def point_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("data") / f"{POINT}.hdf5"
    generate(POINT, episodes=5, steps=80, val_episodes=2, chunk_episodes=2, out=out, progress=False)
    return out


@pytest.fixture
def copy(point_file, tmp_path):
    def make(name=f"{POINT}.hdf5"):
        dst = tmp_path / name
        shutil.copy(point_file, dst)
        return dst
    return make


def one_line_error(exc_info, *needles):
    msg = str(exc_info.value)
    assert "\n" not in msg, msg
    for needle in needles:
        assert str(needle) in msg, msg
    return msg


def test_round_trip_views_are_the_partition_of_the_global_arrays(point_file):
    ds = load_dataset(point_file, "2x1")
    with h5py.File(point_file) as f:
        obs, act, term = f["observations"][...], f["actions"][...], f["terminals"][...]
        assert f.attrs["num_episodes"] == 5 and f.attrs["num_steps"] == 5 * 80
    assert ds.name == POINT and ds.agents == ["agent_0", "agent_1"] and len(ds) == 400
    np.testing.assert_array_equal(ds.observations, obs)
    np.testing.assert_array_equal(ds.terminals, term)
    np.testing.assert_array_equal(ds.valids, 1 - term)
    np.testing.assert_array_equal(ds.episode_ends, np.arange(1, 6) * 80 - 1)
    # 2x1: agent 0 drives x, agent 1 drives y, both observe (x, y).
    for i in range(2):
        np.testing.assert_array_equal(ds.local_observations[i], obs)
        np.testing.assert_array_equal(ds.local_actions[i][:, 0], act[:, i])
    assert ds.meta["recipe"] == "navigate" and ds.meta["split"] == "train" and ds.meta["seed"] == 0
    val = load_dataset(point_file, "2x1", split="val")  # the train file's path stands for its -val sibling
    assert len(val) == 2 * 80 and val.meta["split"] == "val"
    assert load_dataset(split_path(point_file, "val"), "2x1").meta["path"] == val.meta["path"]


def test_names_resolve_in_mangobench_data_then_ogbench_dir(point_file, tmp_path, monkeypatch):
    monkeypatch.setenv("MANGOBENCH_DATA", str(tmp_path / "mb"))
    monkeypatch.setattr(dataset_files, "OGBENCH_DIR", tmp_path / "ogb")
    with pytest.raises(FileNotFoundError) as e:
        load_dataset(POINT, "2x1")
    one_line_error(e, "mango datagen " + POINT, tmp_path / "mb", tmp_path / "ogb")
    # An official-style OGBench .npz (bool terminals, no episode_ends) found under ~/.ogbench/data.
    with h5py.File(point_file) as f:
        arrays = {k: f[k][...] for k in ("observations", "actions", "qpos", "qvel")}
        arrays["terminals"] = f["terminals"][...].astype(bool)
    (tmp_path / "ogb").mkdir()
    np.savez_compressed(tmp_path / "ogb" / f"{POINT}.npz", **arrays)
    ds = load_dataset(POINT, "2x1")
    assert ds.meta["path"].endswith(".npz")
    np.testing.assert_array_equal(ds.observations, arrays["observations"])
    np.testing.assert_array_equal(ds.episode_ends, np.arange(1, 6) * 80 - 1)
    # Our own file takes precedence once it exists.
    (tmp_path / "mb").mkdir()
    shutil.copy(point_file, tmp_path / "mb" / f"{POINT}.hdf5")
    assert load_dataset(POINT, "2x1").meta["path"].endswith(".hdf5")
    with pytest.raises(ValueError) as e:
        load_dataset(POINT, "2x4")
    one_line_error(e, "'2x4' is not valid")


def _ant_rollout(steps=30):
    """Real antmaze states under random actions, in the file format (not a generated dataset)."""
    env = make_ogbench("antmaze-medium-v0").unwrapped
    ob, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    obs, acts, qpos, qvel = [], [], [], []
    for _ in range(steps):
        a = rng.uniform(-1, 1, 8)
        obs.append(ob), acts.append(a), qpos.append(env.data.qpos.copy()), qvel.append(env.data.qvel.copy())
        ob, *_ = env.step(a)
    term = np.zeros(steps, np.uint8)
    term[[steps // 2 - 1, steps - 1]] = 1
    arrays = {"observations": np.float32(obs), "actions": np.float32(acts), "terminals": term,
              "qpos": np.float32(qpos), "qvel": np.float32(qvel), "episode_ends": np.flatnonzero(term)}
    return arrays, env.model


@pytest.mark.parametrize("conf", ["2x4", "2x4d", "4x2"])
def test_ant_views_follow_the_joint_tables(tmp_path, conf):
    arrays, model = _ant_rollout()
    path = write_h5(tmp_path / "ant.hdf5", arrays, {"format": dataset_files.FORMAT, "name": "antmaze-medium-navigate-v0"})
    ds = load_dataset(path, conf)
    obs, act = arrays["observations"], arrays["actions"]
    for agent, spec in enumerate(ANT_CONFS[conf]):
        local = ds.local_observations[agent]
        assert local.shape == (30, 13 + 2 * len(spec.observed_joints))  # 21 (2x4, 2x4d) or 17 (4x2), Table 1
        np.testing.assert_array_equal(local[:, :7], obs[:, :7])  # root qpos
        np.testing.assert_array_equal(local[:, 7:13], obs[:, 15:21])  # root qvel
        for k, joint in enumerate(spec.observed_joints):
            np.testing.assert_array_equal(local[:, 13 + k], obs[:, model.joint(joint).qposadr[0]])
            np.testing.assert_array_equal(local[:, 13 + len(spec.observed_joints) + k],
                                          obs[:, model.nq + model.joint(joint).dofadr[0]])
        actuated = [model.joint(int(model.actuator_trnid[a, 0])).name for a in range(model.nu)]
        for k, joint in enumerate(spec.action_joints):
            np.testing.assert_array_equal(ds.local_actions[agent][:, k], act[:, actuated.index(joint)])
    part = resolve("antmaze", conf, model)
    np.testing.assert_array_equal(part.global_action(ds.local_actions), act)  # the views lose nothing


def _edit(path, key, fn):
    with h5py.File(path, "r+") as f:
        data = fn(f[key][...])
        del f[key]
        f.create_dataset(key, data=data)


CORRUPTIONS = {
    "missing key": (lambda p: _edit_delete(p, "qvel"), ["missing key(s) qvel"]),
    "wrong shape": (lambda p: _edit(p, "observations", lambda a: a[:, :1]), ["'observations' has shape (400, 1)", "(400, 2)"]),
    "wrong length": (lambda p: _edit(p, "actions", lambda a: a[:-3]), ["'actions' has shape (397, 2)"]),
    "NaN": (lambda p: _edit(p, "observations", lambda a: _set(a, (17, 1), np.nan)), ["NaN/inf", "row 17"]),
    "inf": (lambda p: _edit(p, "qpos", lambda a: _set(a, (3, 0), np.inf)), ["'qpos' contains 1 NaN/inf", "row 3"]),
    "episode ends": (lambda p: _edit(p, "episode_ends", lambda a: a + np.array([0, 1, 0, 0, 0])), ["'episode_ends' does not match", "episode 1 ends at 160"]),
    "not terminal at end": (lambda p: _edit(p, "terminals", lambda a: _set(a, -1, 0)), ["last step is not terminal"]),
    "num_steps attr": (lambda p: _set_attr(p, "num_steps", 999), ["num_steps=999", "hold 400"]),
    "actions out of range": (lambda p: _edit(p, "actions", lambda a: _set(a, (5, 0), 3.0)), ["'actions' leave [-1, 1]"]),
}


def _edit_delete(path, key):
    with h5py.File(path, "r+") as f:
        del f[key]


def _set(a, idx, value):
    a = a.copy()
    a[idx] = value
    return a


def _set_attr(path, key, value):
    with h5py.File(path, "r+") as f:
        f.attrs[key] = value


@pytest.mark.parametrize("case", list(CORRUPTIONS))
def test_every_corruption_gives_one_line_error_naming_the_file(copy, case):
    path = copy()
    corrupt, needles = CORRUPTIONS[case]
    corrupt(path)
    with pytest.raises(ValueError) as e:
        load_dataset(path, "2x1")
    one_line_error(e, path, *needles)


def test_truncated_junk_and_missing_files(copy, tmp_path):
    path = copy()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError) as e:
        load_dataset(path, "2x1")
    one_line_error(e, path, "truncated")
    junk = tmp_path / "junk.hdf5"
    junk.write_bytes(b"not an hdf5 file at all" * 10)
    with pytest.raises(ValueError) as e:
        load_dataset(junk, "2x1")
    one_line_error(e, junk, "not a readable HDF5 file")
    npz = tmp_path / f"{POINT}.npz"
    np.savez(npz, observations=np.zeros((10, 2), np.float32))
    npz.write_bytes(npz.read_bytes()[:100])
    with pytest.raises(ValueError) as e:
        load_dataset(npz, "2x1")
    one_line_error(e, npz, "not a readable .npz")
    with pytest.raises(FileNotFoundError) as e:
        load_dataset(tmp_path / "nowhere.hdf5", "2x1")
    one_line_error(e, "nowhere.hdf5", "no such dataset file")


def test_npz_missing_key_and_unknown_task_name(tmp_path):
    npz = tmp_path / f"{POINT}.npz"
    np.savez(npz, observations=np.zeros((4, 2), np.float32), terminals=np.array([0, 0, 0, 1], bool))
    with pytest.raises(ValueError) as e:
        load_dataset(npz, "2x1")
    one_line_error(e, npz, "missing key(s) actions")
    odd = tmp_path / "mystery.npz"
    np.savez(odd, observations=np.zeros((4, 2), np.float32))
    with pytest.raises(ValueError) as e:
        load_dataset(odd, "2x1")
    one_line_error(e, odd, "cannot tell which task")


def test_cells_of_agrees_with_ogbench_xy_to_ij():
    env = make_ogbench("antmaze-large-v0").unwrapped
    xy = np.random.default_rng(0).uniform(-6, 46, size=(500, 2))
    np.testing.assert_array_equal(dataset_files.cells_of(env.xy_to_ij, xy), [env.xy_to_ij(p) for p in xy])


def test_stats_and_dataset_info_command(point_file, capsys):
    s = dataset_files.stats(point_file)
    assert (s["episodes"], s["steps"], s["transitions"]) == (5, 400, 395)
    assert 0 < s["cells_visited"] <= s["free_cells"] == 26
    assert 0.0 <= s["episode_success"] <= 1.0 and s["goals_reached_per_episode"] >= s["episode_success"]
    assert mango(["dataset", "info", str(point_file)]) == 0
    out = capsys.readouterr().out
    assert "5 episodes, 400 steps, 395 transitions" in out and "controller=mango_loco.oracle.point_controller" in out


def test_generate_on_first_use_makes_the_quickstart_dataset(tmp_path, monkeypatch):
    from mango_loco import datagen

    monkeypatch.setenv("MANGOBENCH_DATA", str(tmp_path))
    monkeypatch.setattr(datagen, "SMALL_EPISODES", 3)  # the real default is 100; the path is the same
    with pytest.warns(UserWarning, match="3-episode quickstart dataset"):
        ds = datagen.load_or_generate(POINT, "2x1")
    assert len(ds) == 3 * 1001 and ds.meta["small_default"] is True
    assert (tmp_path / f"{POINT}.hdf5").is_file()
