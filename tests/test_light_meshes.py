"""The agent cameras' light twin (mango_manip/light_meshes.py): what it ships, what it draws, how close it looks."""

import hashlib
from pathlib import Path

import mujoco
import numpy as np
import pytest
import robosuite

import mango_manip
from mango_manip import light_meshes
from mango_manip.light_meshes import LIGHT_DIR, light_model, manifest


def _visual_faces(model):
    return sum(int(model.mesh_facenum[model.geom_dataid[g]]) for g in range(model.ngeom)
               if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and model.geom_group[g] == 1)


def test_the_manifest_matches_the_installed_robosuite_meshes_and_its_files_exist():
    data = manifest()
    root = Path(robosuite.__file__).parent
    assert data["robosuite"] == robosuite.__version__
    for rel, entry in data["meshes"].items():
        assert hashlib.sha256((root / rel).read_bytes()).hexdigest() == entry["sha256"], rel
        light = LIGHT_DIR / entry["light"]
        assert sum(1 for line in light.read_text().splitlines() if line.startswith("f ")) == entry["light_faces"]
        assert entry["light_faces"] <= entry["faces"]


@pytest.fixture(scope="module")
def envs():
    full = mango_manip.make_env("lift-barrier", goals=False, light=False)
    light = mango_manip.make_env("lift-barrier", goals=False)
    yield full, light
    full.close()
    light.close()


def test_the_twin_has_the_physics_bodies_and_a_tenth_of_the_triangles(envs):
    full, _ = envs
    full.reset(seed=0, options={"goals": False})
    twin = light_model(full.task.sim_xml, full.model)
    assert _visual_faces(twin) < 0.12 * _visual_faces(full.model)
    data = mujoco.MjData(twin)
    data.qpos[:] = full.data.qpos
    mujoco.mj_kinematics(twin, data)
    np.testing.assert_allclose(data.xpos, full.data.xpos, atol=1e-12)  # the same bodies in the same places
    assert np.array_equal(twin.site_rgba, full.model.site_rgba)  # robosuite's hidden sites stay hidden


def test_light_agent_views_are_close_to_the_full_ones_and_render_the_env_state(envs):
    full, light = envs
    rng = np.random.default_rng(0)
    for env in envs:
        env.reset(seed=4, options={"goals": False})
    diffs = []
    for _ in range(4):
        action = {a: rng.uniform(-1, 1, 8) for a in full.possible_agents}
        for _ in range(5):
            full.step(action)
            light.step(action)
        a, b = full.agent_images(), light.agent_images()
        diffs.append(np.abs(a.astype(int) - b.astype(int)).mean())
        assert a.shape == b.shape == (2, 64, 64, 3) and b.dtype == np.uint8
    assert max(diffs) < 8.0, diffs  # 0-255 scale; benchmarks/light_meshes.py measures ~3 over 240 dataset views
    # and the light views follow the state: the moved arms change them far more than the mesh error does
    light.reset(seed=4, options={"goals": False})
    moved = np.abs(light.agent_images().astype(int) - b.astype(int)).mean()
    assert moved > 2 * max(diffs), (moved, diffs)


def test_a_robosuite_of_another_version_is_refused_with_the_fix(monkeypatch):
    light_meshes.manifest.cache_clear()
    monkeypatch.setattr(robosuite, "__version__", "9.9.9")
    try:
        with pytest.raises(RuntimeError, match="robosuite 9.9.9 is installed.*make_light_meshes.py"):
            manifest()
    finally:
        light_meshes.manifest.cache_clear()
