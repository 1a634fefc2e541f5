"""The format-neutral storage pieces other packages reuse: atomic writes, the resumable job pool, the merge."""

import h5py
import numpy as np
import pytest

from mango_core.hdf5 import decode_attr, merge_parts, read_h5, write_h5
from mango_core.jobs import Job, run_jobs

CALLS = []


def make_block(report, first: int, last: int, fail: bool = False):
    """A job: rows first..last-1, one 'episode' of 2 rows per pair, with an image-like array."""
    CALLS.append(first)
    if fail:
        raise RuntimeError(f"job {first} failed")
    n = last - first
    term = np.zeros(n, np.uint8)
    term[1::2] = 1
    term[-1] = 1
    report(n)
    return {"x": np.arange(first, last, dtype=np.int64), "terminals": term, "episode_ends": np.flatnonzero(term),
            "obs/image": np.full((n, 4, 4, 3), first, np.uint8)}, {}


def test_failed_run_keeps_finished_parts_and_resumes(tmp_path):
    parts = tmp_path / "parts"
    jobs = [Job(f"j{i}", {"first": 4 * i, "last": 4 * i + 4, "fail": i == 2}, size=4) for i in range(4)]
    with pytest.raises(RuntimeError, match="job 8 failed"):
        run_jobs(make_block, jobs, parts, progress=False)
    assert sorted(p.name for p in parts.glob("*.hdf5")) == ["j0.hdf5", "j1.hdf5"]
    CALLS.clear()
    for j in jobs:
        j.kwargs["fail"] = False
    result = run_jobs(make_block, jobs, parts, progress=False)
    assert CALLS == [8, 12] and result["reused"] == 2 and result["size_run"] == 8  # only the unfinished jobs ran
    out = merge_parts(result["parts"], tmp_path / "all.hdf5", {"meta": {"a": 1}, "name": "t"},
                      offset_keys={"episode_ends": "terminals"})
    arrays, attrs = read_h5(out)
    np.testing.assert_array_equal(arrays["x"], np.arange(16))
    np.testing.assert_array_equal(arrays["episode_ends"], np.flatnonzero(arrays["terminals"]))
    assert arrays["obs/image"].shape == (16, 4, 4, 3) and arrays["obs/image"][13, 0, 0, 0] == 12
    assert attrs == {"meta": {"a": 1}, "name": "t"}
    with h5py.File(out) as f:
        assert f["obs/image"].compression == "gzip"


def test_write_is_atomic(tmp_path):
    path = tmp_path / "a.hdf5"
    write_h5(path, {"x": np.arange(3)}, {"k": [1, 2]})
    with pytest.raises(TypeError):
        write_h5(path, {"x": np.arange(5), "bad": np.array([object()])})  # h5py cannot store objects
    arrays, attrs = read_h5(path)  # the old file is intact and no temporary is left
    np.testing.assert_array_equal(arrays["x"], np.arange(3))
    assert attrs["k"] == [1, 2] and decode_attr(b"plain") == "plain"
    assert [p.name for p in tmp_path.iterdir()] == ["a.hdf5"]


def test_merge_rejects_parts_of_different_layout(tmp_path):
    a = write_h5(tmp_path / "a.hdf5", {"x": np.zeros((2, 3))})
    b = write_h5(tmp_path / "b.hdf5", {"x": np.zeros((2, 4))})
    with pytest.raises(ValueError, match="differ from the first part"):
        merge_parts([a, b], tmp_path / "m.hdf5")
    assert not (tmp_path / "m.hdf5").exists()
