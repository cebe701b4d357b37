"""The head camera (D435i pose): headless EGL rendering with the flags that keep a frame cheap.

Shadows, reflections and the skybox are off (``mjRND_SHADOW``, ``mjRND_REFLECTION``,
``mjRND_SKYBOX``): ~30 ms instead of ~200 ms per 640x480 frame on the project's machines.
Set ``MUJOCO_GL=egl`` before importing mujoco when there is no display.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from g1_description.robot_mjcf import HEAD_CAMERA_NAME
from lcm_types import camera_image_t

__all__ = ["HeadCamera"]

os.environ.setdefault("MUJOCO_GL", "egl")


class HeadCamera:
    """Renders the ``head_d435i`` camera of a scene model.

    Args:
        model: compiled scene model (has the ``head_d435i`` camera).
        width, height: [px] image size (at most the model's offscreen buffer, 1280x960).
    """

    def __init__(self, model: mujoco.MjModel, width: int = 640, height: int = 480) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        self._renderer = mujoco.Renderer(model, height=self.height, width=self.width)
        self._cam_id = model.camera(HEAD_CAMERA_NAME).id
        self._opt = mujoco.MjvOption()
        self.seq = 0
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """RGB image of the current state, shape (height, width, 3), uint8, top row first."""
        self._renderer.update_scene(data, camera=self._cam_id, scene_option=self._opt)
        scene = self._renderer.scene
        scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        return self._renderer.render().copy()

    def render_segmentation(self, data: mujoco.MjData) -> np.ndarray:
        """Per-pixel (object id, object type), shape (height, width, 2), int32: which geom each pixel shows."""
        self._renderer.enable_segmentation_rendering()
        try:
            self._renderer.update_scene(data, camera=self._cam_id, scene_option=self._opt)
            return self._renderer.render().copy()
        finally:
            self._renderer.disable_segmentation_rendering()

    def message(self, data: mujoco.MjData, scene: str, seed: int) -> camera_image_t:
        """Render and pack a ``camera_image_t`` (RGB8, utime = sim time)."""
        rgb = self.render(data)
        msg = camera_image_t()
        msg.utime = round(data.time * 1e6)
        msg.seq = self.seq
        self.seq += 1
        msg.camera_name = HEAD_CAMERA_NAME
        msg.frame_id = "head_camera"
        msg.width, msg.height = self.width, self.height
        msg.row_stride = 3 * self.width
        msg.pixel_format = camera_image_t.PIXEL_RGB8
        msg.fovy = float(self.model.cam_fovy[self._cam_id])
        msg.scene, msg.scene_seed = scene, int(seed)
        msg.data = rgb.tobytes()
        msg.size = len(msg.data)
        return msg

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()
