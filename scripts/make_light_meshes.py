"""Regenerates the agent cameras' light meshes: mango_manip/assets/light_meshes/ and its manifest.json.

    pip install -e '.[meshes]'
    python scripts/make_light_meshes.py

Every mesh that a visual geom (group 1) of either task uses and that has more than ``KEEP_FACES`` faces is
simplified with fast-simplification (quadric edge collapse, the Fast-Quadric-Mesh-Simplification
library) to ``max(KEEP_FACES, RATIO x faces)`` faces (or as near as it gets) and written as OBJ in the source file's own
coordinates, so the MJCF's mesh attributes (scale, refpos) apply unchanged. The light files are shipped,
not made at first use: the agent images, and so the datasets, then do not depend on which simplifier
version a user's machine has. The manifest records robosuite's version, each source file's sha256 and
both face counts; ``mango_manip.light_meshes`` refuses a robosuite whose meshes differ from it.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from xml.etree import ElementTree

from mango_core.process_setup import prepare_entry_point

prepare_entry_point()  # before anything imports mujoco

import numpy as np

KEEP_FACES = 120  # meshes this small are drawn as they are
RATIO = 0.03  # the faces a heavy mesh keeps
AGGRESSIVENESS = 3  # fast-simplification's default 7 reaches the target more often but leaves holes and specks
# a mesh of many open pieces (the pedestal: 118 of them) stalls far above its target at 3; such a mesh is
# simplified again at these, keeping the first result within 2x of the target
FALLBACK_AGGRESSIVENESS = (5, 7, 9)


def visual_mesh_files(xml: str) -> dict:
    """{robosuite-relative path: absolute path} of the meshes that group-1 geoms draw."""
    from mango_manip.light_meshes import robosuite_relative

    root = ElementTree.fromstring(xml)
    visual = {g.get("mesh") for g in root.iter("geom") if g.get("group") == "1" and g.get("mesh")}
    files = {}
    for mesh in root.find("asset").iter("mesh"):
        if mesh.get("name") in visual and mesh.get("file"):
            files[robosuite_relative(mesh.get("file"))] = mesh.get("file")
    return files


def simplify(path: str):
    import fast_simplification
    import trimesh

    raw = trimesh.load(path, force="mesh", process=False)
    # weld vertices by position alone: the files repeat a vertex per normal / texture coordinate, and a
    # simplifier that sees those seams as holes eats the mesh away from them
    mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=True)
    faces = len(mesh.faces)
    if faces <= KEEP_FACES:
        return mesh.vertices, mesh.faces, faces
    target = max(KEEP_FACES, int(round(RATIO * faces)))
    for agg in (AGGRESSIVENESS, *FALLBACK_AGGRESSIVENESS):
        verts, tris = fast_simplification.simplify(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces),
                                                   target_count=target, agg=agg)
        if len(tris) <= 2 * target:
            break
    return verts, tris, faces


def write_obj(path: Path, verts, tris):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in tris]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def main() -> int:
    import fast_simplification
    import robosuite

    import mango_manip
    from mango_manip.light_meshes import LIGHT_DIR, MANIFEST

    files = {}
    for name in mango_manip.TASKS:
        env = mango_manip.make_env(name, goals=False, light=False)
        files.update(visual_mesh_files(env.task.sim_xml))
        env.close()
    entries = {}
    for rel, src in sorted(files.items()):
        verts, tris, faces = simplify(src)
        light = Path(rel).with_suffix(".obj")
        write_obj(LIGHT_DIR / light, verts, tris)
        entries[rel] = {"light": str(light), "faces": int(faces), "light_faces": int(len(tris)),
                        "sha256": hashlib.sha256(Path(src).read_bytes()).hexdigest()}
        print(f"{rel}: {faces} -> {len(tris)} faces")
    manifest = {"robosuite": robosuite.__version__, "simplifier": f"fast-simplification {fast_simplification.__version__}",
                "keep_faces": KEEP_FACES, "ratio": RATIO, "aggressiveness": [AGGRESSIVENESS, *FALLBACK_AGGRESSIVENESS], "meshes": entries}
    tmp = MANIFEST.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    tmp.replace(MANIFEST)
    total = sum(e["faces"] for e in entries.values()), sum(e["light_faces"] for e in entries.values())
    print(f"{len(entries)} meshes, {total[0]} -> {total[1]} faces (each file once); wrote {MANIFEST}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
