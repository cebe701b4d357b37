"""Optional passive MuJoCo viewer (needs a display)."""

from __future__ import annotations

import os

import mujoco

from sim_bridge.errors import SimBridgeError

__all__ = ["open_viewer"]


def open_viewer(model: mujoco.MjModel, data: mujoco.MjData):  # type: ignore[no-untyped-def]
    """Open ``mujoco.viewer.launch_passive`` on ``model``/``data``.

    Raises:
        SimBridgeError: no display (``$DISPLAY``/``$WAYLAND_DISPLAY`` unset) or the viewer failed to start.
    """
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise SimBridgeError("--viewer needs a display: DISPLAY/WAYLAND_DISPLAY is not set (run without --viewer, "
                             "or under a desktop session / `xvfb-run -a` with MUJOCO_GL=glfw)")
    try:
        import mujoco.viewer

        return mujoco.viewer.launch_passive(model, data)
    except Exception as exc:  # GLFW/GL errors come as several types
        raise SimBridgeError(f"--viewer: the MuJoCo viewer could not start: {exc}") from exc
