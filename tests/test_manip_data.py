"""Manipulation datasets and CLI: HDF5 round trip, re-rendering from stored states, corruption errors,
resume without duplicates, and `mango rollout ... --video`. One tiny dataset per module (2 episodes)."""

import os
import shutil

os.environ.setdefault("MUJOCO_GL", "egl")

import h5py
import numpy as np
import pytest

from mango_manip import datagen, dataset_files
from mango_manip.tasks import task_spec


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("manip") / "lb.hdf5"
    r = datagen.generate("lift-barrier", episodes=2, val_episodes=0, workers=1, out=out, chunk_attempts=1,
                         progress=False, keep_parts=True)
    return out, r


def test_round_trip(generated):
    out, r = generated
    arrays, attrs = dataset_files.load(out)
    assert attrs["format"] == dataset_files.FORMAT and attrs["name"] == "lift-barrier" and attrs["num_episodes"] == 2
    assert attrs["attempts"] >= 2 and 0 < attrs["expert_success_rate"] <= 1
    assert attrs["expert_version"] == dataset_files.expert_version(attrs) == task_spec("lift-barrier").expert_version
    assert "expert_sha256" not in attrs
    n = len(arrays["terminals"])
    for a in dataset_files.AGENTS:
        assert arrays[f"images/{a}"].shape == (n, 64, 64, 3) and arrays[f"images/{a}"].dtype == np.uint8
        assert arrays[f"actions/{a}"].shape == (n, 8) and arrays[f"proprio/{a}"].shape == (n, 23)
    assert not np.array_equal(arrays["images/agent_0"], arrays["images/agent_1"])
    ends = arrays["episode_ends"]
    assert len(ends) == 2 and ends[-1] == n - 1 and arrays["terminals"].sum() == 2
    assert len(set(arrays["episode_seeds"])) == 2
    starts = np.r_[0, ends[:-1] + 1]
    for s, e in zip(starts, ends):
        st = arrays["stages"][s:e + 1]
        assert st[0] == 0 and np.all(np.diff(st) >= 0) and st[-1] >= 4  # goals are reached in order
    with h5py.File(out) as h5:
        assert h5["images/agent_0"].compression == "gzip"
    assert not out.with_name("lb-val.hdf5").exists()


def test_workers_do_not_change_the_data(generated, tmp_path):
    out, _ = generated
    two = datagen.generate("lift-barrier", episodes=2, val_episodes=0, workers=2, out=tmp_path / "w2.hdf5",
                           chunk_attempts=1, progress=False)
    one, _ = dataset_files.load(out)
    other, _ = dataset_files.load(two["paths"][0])
    assert set(one) == set(other)
    for k in one:
        np.testing.assert_array_equal(one[k], other[k], err_msg=k)


def test_place_food_same_seed_same_bytes_other_seed_differs(tmp_path, monkeypatch):
    """place-food's generator (noisy expert, both agent cameras, HDF5 file) end to end on one short attempt: the
    worker's env is cut at 30 steps (the expert's first stage), kept though it has not succeeded yet."""
    import mango_manip

    env = mango_manip.make_env("place-food", goals=False, max_episode_steps=30)
    monkeypatch.setitem(datagen._ENVS, "place-food", env)  # the env generate_chunk takes in this process
    kw = dict(episodes=1, val_episodes=0, workers=1, chunk_attempts=1, keep_failed=True, progress=False)
    try:
        runs = [datagen.generate("place-food", seed=s, out=tmp_path / f"{name}.hdf5", **kw)
                for name, s in (("a", 0), ("b", 0), ("c", 1))]
    finally:
        env.close()
    (a, attrs), (b, _), (c, _) = (dataset_files.load(r["paths"][0]) for r in runs)
    assert attrs["name"] == "place-food" and len(a["terminals"]) == 30 and a["episode_seeds"][0] == datagen.episode_seed(0, "train", 0)
    assert set(a) == set(b)
    for k in a:
        assert (a[k].dtype, a[k].shape) == (b[k].dtype, b[k].shape) and a[k].tobytes() == b[k].tobytes(), k
    for k in ("qpos", "actions/agent_0", "actions/agent_1", "images/agent_0", "images/agent_1"):
        assert not np.array_equal(a[k], c[k]), k
    assert not np.array_equal(a["images/agent_1"][0], a["images/agent_1"][-1])  # the arms moved in view


def test_stored_states_re_render_the_images(generated):
    import mango_manip

    out, _ = generated
    arrays, _ = dataset_files.load(out)
    env = mango_manip.make_env("lift-barrier", goals=False)
    env.reset(seed=0)
    nq = env.model.nq
    for row in (0, 40, len(arrays["terminals"]) - 1):
        env.set_state(np.r_[arrays["qpos"][row], arrays["qvel"][row]])
        imgs = env.agent_images()
        np.testing.assert_array_equal(imgs[0], arrays["images/agent_0"][row])
        np.testing.assert_array_equal(imgs[1], arrays["images/agent_1"][row])
    assert arrays["qpos"].shape[1] == nq
    env.close()


def test_resume_reuses_parts_without_duplicates(generated):
    out, first = generated
    before, _ = dataset_files.load(out)
    parts = sorted(out.parent.glob("lb.hdf5.parts-*/*.hdf5"))
    assert len(parts) == 2
    parts[1].unlink()  # as if the run had been killed before its second job finished
    r = datagen.generate("lift-barrier", episodes=2, val_episodes=0, workers=1, out=out, chunk_attempts=1,
                         progress=False, keep_parts=True)
    assert r["reused_parts"] == 1
    after, _ = dataset_files.load(out)
    assert sorted(after["episode_attempts"]) == sorted(set(after["episode_attempts"]))
    for k in ("qpos", "actions/agent_1", "images/agent_0", "episode_seeds"):
        np.testing.assert_array_equal(before[k], after[k])  # the redone episode is the same episode


def _corrupt(src, dst, fn):
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as h5:
        fn(h5)
    return dst


@pytest.mark.parametrize("case, match", [
    ("missing_key", "missing key\\(s\\) qvel \\(found"),
    ("nan_action", "NaN"),
    ("bad_ends", "episode_ends"),
    ("bad_format", "format attribute is 'something-else'"),
    ("old_format", "is a mangobench-manip-v1 file, whose images were drawn with the old full-mesh agent cameras; "
                   "regenerate it with `mango datagen lift-barrier`"),
    ("image_dtype", "has dtype float32, expected uint8"),
])
def test_corrupted_files_name_the_problem(generated, tmp_path, case, match):
    out, _ = generated

    def missing_key(h5):
        del h5["qvel"]

    def nan_action(h5):
        a = h5["actions/agent_0"][...]
        a[3, 2] = np.nan
        h5["actions/agent_0"][...] = a

    def bad_ends(h5):
        e = h5["episode_ends"][...]
        e[0] += 1
        h5["episode_ends"][...] = e

    def bad_format(h5):
        h5.attrs["format"] = "something-else"

    def old_format(h5):
        h5.attrs["format"] = "mangobench-manip-v1"

    def image_dtype(h5):
        img = h5["images/agent_1"][...]
        del h5["images/agent_1"]
        h5.create_dataset("images/agent_1", data=img.astype(np.float32))

    bad = _corrupt(out, tmp_path / "copy.hdf5", locals()[case])  # a neutral name: the needle is in the message
    with pytest.raises(ValueError, match=match) as err:
        dataset_files.load(bad)
    assert str(bad) in str(err.value)


def test_truncated_file(generated, tmp_path):
    out, _ = generated
    bad = tmp_path / "copy.hdf5"
    bad.write_bytes(out.read_bytes()[: out.stat().st_size // 2])
    with pytest.raises(ValueError, match="probably truncated") as err:
        dataset_files.load(bad)
    assert str(bad) in str(err.value)


def test_generate_bad_input(tmp_path):
    with pytest.raises(ValueError, match="unknown manipulation task"):
        datagen.generate("lift-barrel", out=tmp_path / "x.hdf5")
    with pytest.raises(ValueError, match="--noise"):
        datagen.generate("lift-barrier", noise=3.0, out=tmp_path / "x.hdf5")
    with pytest.raises(ValueError, match=r"\.hdf5"):
        datagen.generate("lift-barrier", out=tmp_path / "x.npz")


@pytest.mark.slow
def test_cli_rollout_writes_video(tmp_path, capsys):
    import imageio.v2 as imageio

    from mangobench.cli import main

    video = tmp_path / "lb.mp4"
    assert main(["rollout", "lift-barrier", "--policy", "expert", "--video", str(video)]) == 0
    text = capsys.readouterr().out
    assert "hold" in text and "whole task: success 100.0%" in text
    frames = imageio.mimread(video, memtest=False)
    assert len(frames) > 50 and frames[0].shape[1] == 512  # global view beside the 2x2 agent/goal grid


def test_dataset_info_cli_reads_manipulation_files(generated, tmp_path, monkeypatch, capsys):
    import json

    from mangobench.cli import main

    out, _ = generated
    assert main(["dataset", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["name"] == "lift-barrier" and info["episodes"] == 2 and info["steps"] == len(dataset_files.load(out)[0]["terminals"])
    monkeypatch.setenv("MANGOBENCH_DATA", str(tmp_path))
    assert main(["dataset", "info", "lift-barrier"]) == 2
    assert "mango datagen lift-barrier" in capsys.readouterr().err


@pytest.mark.parametrize("old", [{"expert_version": 1}, {"expert_sha256": "0" * 64}])
def test_training_refuses_a_file_of_another_expert_version(generated, tmp_path, capsys, old):
    from mangobench.cli import main

    out, _ = generated
    stale = tmp_path / "stale.hdf5"
    shutil.copy(out, stale)
    with h5py.File(stale, "a") as h5:
        del h5.attrs["expert_version"]
        for k, v in old.items():
            h5.attrs[k] = v
    current = task_spec("lift-barrier").expert_version
    made = "expert version 1" if "expert_version" in old else "an expert older than version 1"
    with pytest.raises(ValueError, match=f"made by lift-barrier's {made}, this release's is {current}"):
        dataset_files.load_multiagent(stale, obs="state")
    assert main(["train", "--dataset", str(stale), "--algo", "gcmbc", "--obs", "state", "--steps", "2",
                 "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "regenerate it with `mango datagen lift-barrier`" in err and not (tmp_path / "run" / "checkpoint.pt").exists()
    assert main(["dataset", "info", str(stale)]) == 0  # still readable: info says what it is and what to do
    assert "training refuses the file" in capsys.readouterr().out
    assert dataset_files.load_multiagent(out, obs="state").meta["expert_version"] == current  # the current file trains


def test_a_run_records_its_datasets_expert_version_and_refuses_a_resume_onto_another(generated, tmp_path):
    import json
    from types import SimpleNamespace

    from baselines.train import _expert_version_of
    from mangobench.cli import main

    out, _ = generated
    current = task_spec("lift-barrier").expert_version
    assert main(["train", "--dataset", str(out), "--algo", "gcmbc", "--obs", "state", "--steps", "2",
                 "--final-eval-episodes", "0", "--out", str(tmp_path / "run")]) == 0
    assert json.loads((tmp_path / "run" / "config.json").read_text())["dataset_expert_version"] == current
    ds = SimpleNamespace(meta={"expert_version": current})
    config = {"dataset": "lift-barrier", "dataset_expert_version": current - 1}
    with pytest.raises(ValueError, match=f"from expert version {current - 1}, the dataset is now version {current}"):
        _expert_version_of(ds, config, tmp_path / "run")
    assert _expert_version_of(ds, config, None) == {"dataset_expert_version": current}  # a new run: this data's
    assert _expert_version_of(SimpleNamespace(meta={}), config, tmp_path / "run") == {}  # locomotion: no expert version
