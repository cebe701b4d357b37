"""The HumanoidVLM message contract.

``lcm_types/*.lcm`` is the single source of every message; ``scripts/gen_lcm.py`` (run by
``make setup``) generates the Python classes into ``lcm_types/hvlm/`` and the Java jar for lcm-spy.
Import messages from here::

    from lcm_types import robot_state_t, channels
    from runtime.bus import open_lcm
"""

from __future__ import annotations

try:
    from lcm_types.hvlm import (
        arm_gains_t,
        arm_status_t,
        camera_image_t,
        contact_t,
        controller_status_t,
        depth_image_t,
        gain_set_t,
        joint_command_t,
        object_estimate_t,
        object_pose_t,
        qa_step_t,
        robot_state_t,
        sim_ground_truth_t,
        task_command_t,
        task_label_t,
    )
except ImportError as exc:  # pragma: no cover - only without `make setup`
    raise ImportError(
        "lcm_types: the generated message classes are missing (lcm_types/hvlm/). "
        "Run `make setup` (or `.venv/bin/python scripts/gen_lcm.py`) to generate them from the .lcm files."
    ) from exc

__all__ = [
    "arm_gains_t",
    "arm_status_t",
    "camera_image_t",
    "contact_t",
    "controller_status_t",
    "depth_image_t",
    "gain_set_t",
    "joint_command_t",
    "object_estimate_t",
    "object_pose_t",
    "qa_step_t",
    "robot_state_t",
    "sim_ground_truth_t",
    "task_command_t",
    "task_label_t",
]
