"""Frames of the hull and its stern plane, from MuJoCo's offscreen renderer (``mujoco.Renderer``).

For ``render_mode="rgb_array"`` of :mod:`auvmj.gym`. The frame is a side view of the physics' own model
(the one the episode steps), drawn with the look of ``models/auv_pitch/scene.xml``: a water gradient
behind, a headlight and a sun above. The drawing model is that model compiled again with those visual
elements added (a skybox texture and a light: nothing that moves or weighs), so the physics model is
never touched; each frame copies the physics' joint positions into the drawing model's own data and
computes its kinematics.

MuJoCo's renderer needs an OpenGL context; which one (``MUJOCO_GL`` = ``egl``, ``osmesa`` or ``glfw``)
is fixed when ``mujoco`` is first imported (``auvmj.gym`` chooses a headless one before that import:
:func:`auvmj.gym.choose_gl_backend`). Without a working one, :meth:`FrameRenderer.frame` raises
:class:`RenderUnavailable`, one line naming the backend and its cause; nothing else needs OpenGL, so
the environment still works.
"""

from __future__ import annotations

import atexit
import os
import warnings
import weakref

import numpy as np

from auvmj.errors import InputError

# Where a frame is seen from (a free camera; MuJoCo's units: m and degrees): the hull's side, from a
# little above, the whole 0.7 m hull and the plane at its stern in view. The look-at point is the
# centre of scene.xml's <statistic>, between the centre of buoyancy and the stern plane.
CAMERA_LOOKAT_M = (-0.05, 0.0, 0.0)
CAMERA_DISTANCE_M = 0.85
CAMERA_AZIMUTH_DEG = 90.0  # the camera on the -y side, looking along +y: the bow (+x) to the right
CAMERA_ELEVATION_DEG = -10.0
DEFAULT_WIDTH, DEFAULT_HEIGHT = 480, 270  # pixels, 16:9
# A vehicle free in surge and heave is followed (a tracking camera on its hull) from this many times its hull's
# bounding radius (half its length): REMUS 100's 1.6 m hull fills about two thirds of a 16:9 frame.
TRACKING_DISTANCE_PER_RADIUS = 2.4


class RenderUnavailable(InputError):
    """``render()`` was asked for a frame where MuJoCo's renderer has no OpenGL context."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0].strip()


_OPEN: weakref.WeakSet = weakref.WeakSet()  # renderers holding an OpenGL context


@atexit.register
def _close_all() -> None:
    """Free every context before the interpreter tears modules down (mujoco's own ``Renderer.__del__``
    would then fail inside its OSMesa backend, printing an ignored exception at exit)."""
    for renderer in list(_OPEN):
        renderer.close()


class FrameRenderer:
    """RGB frames (``uint8``, height x width x 3) of the model ``xml`` at given joint positions."""

    def __init__(self, xml: str, *, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> None:
        import mujoco

        spec = mujoco.MjSpec.from_string(xml)
        # the look of models/auv_pitch/scene.xml (headlight, water gradient, sun)
        spec.visual.headlight.diffuse = [0.6, 0.6, 0.6]
        spec.visual.headlight.ambient = [0.3, 0.3, 0.3]
        spec.visual.headlight.specular = [0.0, 0.0, 0.0]
        spec.visual.rgba.haze = [0.05, 0.25, 0.35, 1.0]
        spec.visual.global_.offwidth = max(int(spec.visual.global_.offwidth), width)
        spec.visual.global_.offheight = max(int(spec.visual.global_.offheight), height)
        spec.add_texture(name="auvmj_water", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                         builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=[0.1, 0.4, 0.55], rgb2=[0.0, 0.05, 0.15],
                         width=64, height=384)  # a gradient: scene.xml's 512 x 3072 texels look the same
        spec.worldbody.add_light(name="auvmj_sun", pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0],
                                 type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = CAMERA_LOOKAT_M
        self.camera.distance = CAMERA_DISTANCE_M
        self.camera.azimuth = CAMERA_AZIMUTH_DEG
        self.camera.elevation = CAMERA_ELEVATION_DEG
        hull = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "hull")
        shell = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, "hull_shell")
        if mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, "surge") >= 0 and hull >= 0:
            # a vehicle free in surge and heave (REMUS 100) flies away from the origin, metres deep: the camera
            # follows its hull from the same side, far enough for its whole length and the plane at its stern
            self.camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            self.camera.trackbodyid = hull
            radius = float(self.model.geom_rbound[shell]) if shell >= 0 else float(self.model.stat.extent)
            self.camera.distance = TRACKING_DISTANCE_PER_RADIUS * radius
        self.width, self.height = int(width), int(height)
        self._renderer = None
        self._segmentation = False

    def _open(self):
        if self._renderer is None:
            import mujoco
            from mujoco.rendering.classic import gl_context

            chosen = getattr(gl_context, "GLContext", None)  # the class MuJoCo chose at its import
            backend = getattr(chosen, "__module__", "").rsplit(".", 1)[-1]
            if backend not in ("egl", "osmesa", "glfw", "cgl", "wgl"):  # none, or a placeholder that fails
                backend = f"MUJOCO_GL={getattr(gl_context, '_MUJOCO_GL', os.environ.get('MUJOCO_GL', ''))!r}"
            try:
                with warnings.catch_warnings():  # GLFW's "no display" warnings: the error says it once
                    warnings.simplefilter("ignore")
                    if chosen is None:
                        raise RuntimeError("mujoco was imported with MUJOCO_GL=disabled: it has no OpenGL context")
                    self._renderer = mujoco.Renderer(self.model, self.height, self.width)
                _OPEN.add(self)
            except Exception as exc:  # ImportError, RuntimeError, mujoco.FatalError, OpenGL's errors
                raise RenderUnavailable(
                    f"render(): MuJoCo's offscreen renderer has no OpenGL context ({backend}: {_first_line(exc)}); "
                    "install EGL (Debian: libegl1 libegl-mesa0) or OSMesa (libosmesa6) and set MUJOCO_GL=egl or "
                    "osmesa before mujoco is first imported (or import auvmj.gym first)"
                ) from None
        return self._renderer

    def frame(self, qpos: np.ndarray, *, segmentation: bool = False) -> np.ndarray:
        """The frame with the joints at ``qpos`` (the physics' ``data.qpos``). With ``segmentation``,
        per pixel the (object id, object type) MuJoCo drew there instead (-1: background)."""
        import mujoco

        renderer = self._open()
        if segmentation != self._segmentation:
            (renderer.enable_segmentation_rendering if segmentation else renderer.disable_segmentation_rendering)()
            self._segmentation = segmentation
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)  # subtree_com: where a tracking camera looks
        renderer.update_scene(self.data, camera=self.camera)
        return renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
