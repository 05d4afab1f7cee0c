"""Off-screen rendering on the CPU: an OpenGL context (EGL, OSMesa as fallback) and one pass giving RGB and depth.

Why not `mujoco.Renderer`: it renders twice for RGB + depth; reading both buffers after one `mjr_render`
halves the cost of RGB-D recording.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede `import mujoco`; CPU machines have Mesa's EGL

import mujoco
import numpy as np

from gfvla_data.errors import GfvlaError

_BACKEND: str | None = None


def _context_class(backend: str):
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise GfvlaError(f"MUJOCO_GL={backend!r} is not a rendering backend; use egl, osmesa or glfw")
    return GLContext


def make_gl_context(width: int, height: int):
    """An OpenGL context made current. EGL first; OSMesa only if EGL fails; one-line error if neither works."""
    global _BACKEND
    wanted = os.environ.get("MUJOCO_GL", "egl").lower()
    order = [wanted] + (["osmesa"] if wanted == "egl" else [])
    errors = []
    for backend in order:
        try:
            if backend == "osmesa" and os.environ.get("PYOPENGL_PLATFORM", "osmesa") != "osmesa":
                os.environ["PYOPENGL_PLATFORM"] = "osmesa"
            ctx = _context_class(backend)(width, height)
            ctx.make_current()
            _BACKEND = backend
            return ctx
        except GfvlaError:
            raise
        except Exception as exc:  # backends fail with ImportError, RuntimeError, OpenGL errors...
            errors.append(f"{backend}: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
    raise GfvlaError(
        "no off-screen OpenGL for MuJoCo (" + "; ".join(errors) + "); install Mesa EGL "
        "(apt-get install libegl1) or OSMesa (apt-get install libosmesa6) and set MUJOCO_GL=egl|osmesa"
    )


def backend() -> str | None:
    return _BACKEND


class SceneRenderer:
    """Renders named cameras of one model at one resolution; `render(data, cam, depth=True)` -> (rgb, depth_m)."""

    def __init__(
        self, model: mujoco.MjModel, width: int, height: int, max_geom: int = 2000, shadows: bool = False
    ):
        self.model, self.width, self.height = model, int(width), int(height)
        # The offscreen buffer must hold the requested size.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, self.width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, self.height)
        self._gl = make_gl_context(self.width, self.height)
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        # Shadows triple the cost of a frame on llvmpipe (measured: ~9 ms -> ~35 ms at 640x480 on one core),
        # so they are opt-in; the shadow map itself is kept small (<quality shadowsize> in scene.py).
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(bool(shadows))
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self._depth = np.empty((self.height, self.width), dtype=np.float32)
        ext = model.stat.extent
        self._near, self._far = model.vis.map.znear * ext, model.vis.map.zfar * ext

    def render(
        self, data: mujoco.MjData, camera: str, depth: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        cam_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            raise GfvlaError(
                f"camera {camera!r} is not in the world; cameras are "
                f"{[self.model.camera(i).name for i in range(self.model.ncam)]}"
            )
        self._gl.make_current()
        self._cam.fixedcamid = cam_id
        mujoco.mjv_updateScene(
            self.model, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._con)
        rgb = np.flipud(self._rgb).copy()  # OpenGL's origin is bottom-left
        if not depth:
            return rgb, None
        z = np.flipud(self._depth)
        # Linearise the OpenGL depth buffer to metres along the optical axis (same formula as mujoco.Renderer).
        d = self._near / (1.0 - z * (1.0 - self._near / self._far))
        return rgb, d.astype(np.float32)

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()  # free our own GL objects, not whichever context is current
            self._con.free()
            self._gl.free()
            self._gl = None

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
