"""Offscreen MuJoCo rendering: one GL backend chosen once (EGL, then OSMesa), cheap 64x64 agent views.

Shadows and multisampling cost ~3x per 64x64 frame on the CPU renderer and add nothing a policy
needs, so ``Camera(effects=False)`` turns both off; the global video camera keeps them.
"""

from __future__ import annotations

import atexit
import os
import weakref

import mujoco
import numpy as np

_BACKENDS = ("egl", "osmesa")
_chosen = None
_LIVE = weakref.WeakSet()


def _close_all():
    # Free our GL contexts before mujoco.egl's own exit hook terminates the EGL display (atexit runs hooks
    # last-registered first, and this one is registered after mujoco.egl is imported); freeing them later,
    # at interpreter teardown, prints EGL_NOT_INITIALIZED tracebacks.
    for cam in list(_LIVE):
        try:
            cam.close()
        except Exception:
            cam._ctx = None


def _context_class(name):
    # only the chosen backend's module is imported: importing the other may fail where its library is missing
    if name == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    return GLContext


def backend() -> str:
    """The GL backend in use: ``$MUJOCO_GL`` if it is egl/osmesa, else egl, falling back to osmesa."""
    global _chosen
    if _chosen is None:
        # Mesa's llvmpipe hands each frame to rasterizer threads; a 64x64 frame is one tile, and drawing it in
        # the calling thread took 4.0 ms where the threads took 7-9 ms (same pixels). Read when the first
        # display is initialized, i.e. before the first context below.
        os.environ.setdefault("LP_NUM_THREADS", "0")
        requested = os.environ.get("MUJOCO_GL", "egl").lower()
        order = [requested] + [b for b in _BACKENDS if b != requested] if requested in _BACKENDS else list(_BACKENDS)
        errors = []
        for name in order:
            try:
                ctx = _context_class(name)(8, 8)
                ctx.make_current()
                ctx.free()
            except Exception as exc:  # a missing libEGL/libOSMesa raises ImportError, AttributeError or RuntimeError
                errors.append(f"{name}: {type(exc).__name__}: {exc}")
                continue
            _chosen = name
            atexit.register(_close_all)
            break
        else:
            raise RuntimeError(
                "no offscreen OpenGL backend works (" + "; ".join(errors) + "); install libegl1 (EGL) or "
                "libosmesa6 (OSMesa) and set MUJOCO_GL=egl or MUJOCO_GL=osmesa"
            )
    return _chosen


class Camera:
    """Renders named cameras of one model at a fixed size into uint8 RGB arrays."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, effects: bool = False):
        self.model, self.width, self.height, self.effects = model, width, height, effects
        self._ctx = _context_class(backend())(width, height)
        self._ctx.make_current()
        saved = (model.vis.quality.offsamples, model.vis.global_.offwidth, model.vis.global_.offheight)
        # the MjrContext reads these when it is created; set them for this camera only
        model.vis.quality.offsamples = 4 if effects else 0
        model.vis.global_.offwidth, model.vis.global_.offheight = max(width, saved[1]), max(height, saved[2])
        try:
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        finally:
            model.vis.quality.offsamples, model.vis.global_.offwidth, model.vis.global_.offheight = saved
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = effects
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = effects
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[0] = 0  # robosuite puts collision geoms in group 0; show only visual geoms
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._buf = np.empty((height, width, 3), dtype=np.uint8)
        self._scratch = mujoco.MjData(model)
        _LIVE.add(self)

    def render(self, data: mujoco.MjData, camera) -> np.ndarray:
        """The view of a named camera of the model, or of a free ``mujoco.MjvCamera`` (lookat, distance,
        azimuth, elevation; the labelled episodes' close-ups)."""
        free = isinstance(camera, mujoco.MjvCamera)
        cam_id = -1 if free else mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if not free and cam_id < 0:
            raise ValueError(f"no camera named {camera!r} in the model")
        # A data's poses can lag its qpos (after a bare mj_step they are those of the state before the last
        # substep). Render the poses of the current qpos, on a scratch copy so the simulation itself is
        # untouched: an image then matches the stored state exactly, and re-rendering a dataset row reproduces
        # its image.
        s = self._scratch
        s.qpos[:], s.mocap_pos[:], s.mocap_quat[:] = data.qpos, data.mocap_pos, data.mocap_quat
        mujoco.mj_kinematics(self.model, s)
        mujoco.mj_comPos(self.model, s)
        mujoco.mj_camlight(self.model, s)
        self._ctx.make_current()
        self._cam.fixedcamid = cam_id
        cam = camera if free else self._cam
        mujoco.mjv_updateScene(self.model, s, self._opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._con)
        mujoco.mjr_readPixels(self._buf, None, self._viewport, self._con)
        return np.flipud(self._buf).copy()  # OpenGL's origin is the bottom-left corner

    def close(self):
        if self._ctx is not None:
            # GL object names are per context: free ours in our own context, not in whichever is current
            self._ctx.make_current()
            self._con.free()
            self._ctx.free()
            self._ctx = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
