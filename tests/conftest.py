import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before any mujoco import

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def small_lift_barrier(tmp_path_factory):
    """A real 10-episode lift-barrier dataset (noisy scripted expert), written by `mango_manip.datagen`."""
    from mango_manip import datagen

    out = tmp_path_factory.mktemp("lift-barrier") / "lift-barrier.hdf5"
    datagen.generate("lift-barrier", episodes=10, val_episodes=0, workers=2, out=out, chunk_attempts=5, progress=False)
    return out
