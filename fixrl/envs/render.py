"""Offscreen rendering of several MuJoCo cameras with one framebuffer read.

``mujoco.Renderer`` reads the framebuffer back once per camera; here the cameras are
drawn side by side in one offscreen buffer and read back with a single
``mjr_readPixels``, which saves ~15 % per stereo frame in software (llvmpipe) GL.
"""

from __future__ import annotations

import os
import weakref
from collections.abc import Sequence

import mujoco
import numpy as np

from fixrl.envs.scene import HEAD_GROUP, OBJECT_GROUP


def gl_context(width: int, height: int):
    """An offscreen GL context of the backend named by ``MUJOCO_GL`` now.

    ``mujoco.GLContext`` is fixed when ``mujoco`` is first imported: a script that
    imports ``mujoco`` before ``fixrl`` (the isort order) gets GLFW, which fails on a
    headless machine although ``import fixrl`` has set ``MUJOCO_GL=egl`` since.
    """
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        GLContext = mujoco.GLContext  # noqa: N806
    return GLContext(width, height)


def _free_gl(gl, context: mujoco.MjrContext) -> None:
    """Free ``context``'s GL objects in their own GL context ``gl``, then ``gl``.

    ``MjrContext.free`` deletes its objects by name in whichever context is current:
    in another renderer's it deletes that renderer's framebuffer, whose images then
    freeze. ``as_current`` (EGL, OSMesa) gives back the context that was current, so
    this is safe at any moment, from the garbage collector in the middle of another
    renderer's frame too."""
    as_current = getattr(gl, "as_current", None)
    if as_current is None:  # GLFW: a window's context, current where it is used
        gl.make_current()
        context.free()
    else:
        with as_current():
            context.free()
    gl.free()


class MultiCameraRenderer:
    """Renders the named cameras of ``model`` at ``size`` x ``size`` pixels.

    Created lazily by the simulator (one GL context per process, so the env survives
    being pickled into TorchRL's ParallelEnv workers).
    """

    def __init__(self, model: mujoco.MjModel, cameras: Sequence[str], size: int):
        n = len(cameras)
        if size * n > model.vis.global_.offwidth or size > model.vis.global_.offheight:
            raise ValueError(
                f"{n} images of {size}x{size} px exceed the offscreen buffer "
                f"{model.vis.global_.offwidth}x{model.vis.global_.offheight}; raise "
                "<global offwidth/offheight> in assets/stereo_head.xml"
            )
        self._model, self._size = model, size
        self._gl = gl_context(size * n, size)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=200)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[HEAD_GROUP] = 0
        self.option.geomgroup[OBJECT_GROUP] = 0
        self._perturb = mujoco.MjvPerturb()
        self._cameras = []
        for name in cameras:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
            if cam.fixedcamid < 0:
                raise ValueError(f"camera {name!r} is not in the model")
            self._cameras.append(cam)
        self._viewports = [mujoco.MjrRect(i * size, 0, size, size) for i in range(n)]
        self._full = mujoco.MjrRect(0, 0, size * n, size)
        self._buffer = np.empty((size, size * n, 3), dtype=np.uint8)
        # freed in its own context when closed or, if never closed, when collected
        self._free = weakref.finalize(self, _free_gl, self._gl, self._context)

    def render(self, data: mujoco.MjData) -> list[np.ndarray]:
        """One uint8 (size, size, 3) RGB image per camera (row 0 at the top)."""
        if not self._free.alive:
            raise RuntimeError("this renderer is closed: build another")
        self._gl.make_current()
        for cam, viewport in zip(self._cameras, self._viewports, strict=True):
            mujoco.mjv_updateScene(
                self._model,
                data,
                self.option,
                self._perturb,
                cam,
                mujoco.mjtCatBit.mjCAT_ALL,
                self._scene,
            )
            mujoco.mjr_render(viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._buffer, None, self._full, self._context)
        flipped = self._buffer[::-1]  # OpenGL's row 0 is the bottom
        s = self._size
        return [
            np.ascontiguousarray(flipped[:, i * s : (i + 1) * s])
            for i in range(len(self._cameras))
        ]

    def close(self) -> None:
        """Free this renderer's GL resources in its own context (``_free_gl``): the
        greedy curve's env, rebuilt at a scene change beside the training env, or an
        env nobody closed, must not take the other's framebuffer with it."""
        self._free()
