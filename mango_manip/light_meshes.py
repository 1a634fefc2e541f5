"""The agent cameras' light twin of a task's model: the same MJCF with low-poly copies of its heavy meshes.

Mesa's software renderer pays for every triangle it transforms, whatever the image size: the two-Panda
scene's visual meshes hold 336k triangles, and a 64x64 agent view drew 24 frames/s. The agent cameras
therefore render a second model compiled from the same XML, in which each heavy mesh of a visual geom
(group 1) is replaced by its simplified copy shipped in ``assets/light_meshes/`` (made by
``scripts/make_light_meshes.py``); colours, materials, bodies and cameras are the XML's own. The physics
model is not touched, so trajectories are exactly those of the full model, and the global video camera
keeps the full meshes.
"""

from __future__ import annotations

import hashlib
import json
from functools import lru_cache
from pathlib import Path
from xml.etree import ElementTree

import mujoco

LIGHT_DIR = Path(__file__).parent / "assets" / "light_meshes"
MANIFEST = LIGHT_DIR / "manifest.json"
REGENERATE = "pip install -e '.[meshes]' && python scripts/make_light_meshes.py"


def robosuite_relative(path: str) -> str:
    """A robosuite asset's path below the installed ``robosuite/`` package folder."""
    parts = Path(path).parts
    if "robosuite" not in parts:
        raise ValueError(f"{path} is not a robosuite asset")
    last = len(parts) - 1 - parts[::-1].index("robosuite")
    return "/".join(parts[last + 1:])


@lru_cache(maxsize=1)
def manifest() -> dict:
    # robosuite (4.6-5.6 s, measured on a loaded 2-core machine) only here: `mango datagen`'s parent process
    # reads digest() and never builds a simulator
    import robosuite

    if not MANIFEST.is_file():
        raise RuntimeError(f"the light meshes' manifest {MANIFEST} is missing; regenerate it: {REGENERATE}")
    data = json.loads(MANIFEST.read_text())
    if data["robosuite"] != robosuite.__version__:
        raise RuntimeError(
            f"the light meshes were made from robosuite {data['robosuite']}'s meshes, but robosuite "
            f"{robosuite.__version__} is installed; install robosuite=={data['robosuite']} or regenerate them: {REGENERATE}"
        )
    return data


def digest() -> str:
    """Identifies the shipped light meshes (datasets record it: their images depend on them)."""
    return hashlib.sha256(MANIFEST.read_bytes()).hexdigest()[:16]


def light_xml(xml: str) -> str:
    """``xml`` with every listed visual mesh file swapped for its light copy."""
    meshes = manifest()["meshes"]
    root = ElementTree.fromstring(xml)
    visual = {g.get("mesh") for g in root.iter("geom") if g.get("group") == "1" and g.get("mesh")}
    for mesh in root.find("asset").iter("mesh"):
        if mesh.get("name") not in visual or not mesh.get("file"):
            continue
        entry = meshes.get(robosuite_relative(mesh.get("file")))
        if entry is not None:
            mesh.set("file", str(LIGHT_DIR / entry["light"]))
    return ElementTree.tostring(root, encoding="unicode")


@lru_cache(maxsize=4)
def _compile(xml: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(light_xml(xml))


def light_model(xml: str, physics: mujoco.MjModel) -> mujoco.MjModel:
    """The light twin of the model compiled from ``xml`` (cached per XML); its joints match ``physics``."""
    model = _compile(xml)
    if (model.nq, model.nv, model.nbody, model.ngeom, model.ncam) != (
            physics.nq, physics.nv, physics.nbody, physics.ngeom, physics.ncam):
        raise RuntimeError("the light model's bodies or joints differ from the physics model's")
    # robosuite changes colours after compiling (it hides its sites by setting their alpha to 0): copy them
    model.geom_rgba[:], model.site_rgba[:], model.mat_rgba[:] = physics.geom_rgba, physics.site_rgba, physics.mat_rgba
    return model
