"""Headless multi-view rendering: one ``mujoco.Renderer`` per named view, made once and reused every step.

A view is a :class:`~lerobot_ddpm_head.envs.families.CameraView`: a camera of the MuJoCo model, a free camera
(lookat, distance, azimuth, elevation), or ``top_down`` -- straight down onto the arena, its distance fitted
so that every non-plane geom of the model (a maze's walls) fills the frame. Shadows and multisampling are
switched off on the model before the renderers are made (a 96x96 Fetch frame then costs a few ms on one
CPU core). MuJoCo is imported here, inside the functions, never at package import.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from lerobot_ddpm_head.envs.families import CameraView


def camera_names(model) -> list[str]:
    import mujoco

    return [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]


def _top_down(model) -> dict:
    """A free camera straight above the centre of the non-plane geoms, fitted to their (x, y) extent.

    Geom positions come from the model's own kinematics (a fresh MjData), so the fit is the same before and
    after the env's first reset."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    solid = model.geom_type != mujoco.mjtGeom.mjGEOM_PLANE
    half_size = model.geom_aabb[solid, 3:6]  # axis-aligned walls: the local box is the world box
    lo = (data.geom_xpos[solid] - half_size).min(axis=0)
    hi = (data.geom_xpos[solid] + half_size).max(axis=0)
    half = 0.5 * float(max(hi[0] - lo[0], hi[1] - lo[1]))
    fovy = math.radians(model.vis.global_.fovy)
    # The walls' tops (z = hi[2]) fill the frame: a square of half-size ``half`` at distance - hi[2].
    return {
        "lookat": [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.0],
        "distance": half / math.tan(fovy / 2) + float(hi[2]),
        "azimuth": 90.0,
        "elevation": -90.0,
    }


def make_camera(model, view: CameraView, name: str = "view"):
    """An ``MjvCamera`` for ``view`` (raises a one-line ValueError for an unknown MuJoCo camera)."""
    import mujoco

    cam = mujoco.MjvCamera()
    if view.mujoco_camera is not None:
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, view.mujoco_camera)
        if cam_id < 0:
            raise ValueError(
                f"view {name!r}: {view.mujoco_camera!r} is not a camera of this model: use one of {camera_names(model)}."
            )
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = cam_id
        return cam
    mujoco.mjv_defaultFreeCamera(model, cam)
    free = _top_down(model) if view.top_down else dict(view.free or {})
    for key, value in free.items():
        if key == "lookat":
            cam.lookat[:] = value
        else:
            setattr(cam, key, value)
    return cam


class MultiViewRenderer:
    """Render ``{name: uint8 (H, W, 3)}`` for every view of one MuJoCo model/data pair.

    Args:
        model, data: the env's ``MjModel``/``MjData`` (read at every render; the env steps them).
        views: view name -> CameraView, in output order.
        before_render: called once before each set of frames (Fetch moves its goal site there).
    """

    def __init__(
        self,
        model,
        data,
        views: Mapping[str, CameraView],
        height: int,
        width: int,
        before_render: Callable[[], None] | None = None,
    ):
        import mujoco

        self._model, self._data = model, data
        self.height, self.width = height, width
        self._before = before_render
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
        # The offscreen buffer must hold the frame (Fetch's model asks for less than some sizes).
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._cams = {name: make_camera(model, v, name) for name, v in views.items()}
        self._renderers = {name: mujoco.Renderer(model, height, width) for name in views}

    @property
    def names(self) -> list[str]:
        return list(self._cams)

    def render(self) -> dict[str, np.ndarray]:
        if self._before is not None:
            self._before()
        frames = {}
        for name, cam in self._cams.items():
            r = self._renderers[name]
            r.update_scene(self._data, camera=cam)
            frames[name] = r.render()  # a fresh (H, W, 3) uint8 array
        return frames

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers = {}
