"""Every LCM channel name of the stack, and the one message type each carries.

Nothing else in the code base spells a channel name: import it from here. ``CHANNEL_TYPES`` is
what :mod:`lcm_types.codec` uses to reject a message of the wrong type on a channel.
"""

from __future__ import annotations

from typing import Final

from lcm_types import (
    camera_image_t,
    controller_status_t,
    gain_set_t,
    joint_command_t,
    robot_state_t,
    sim_ground_truth_t,
    task_command_t,
    task_label_t,
)

__all__ = [
    "CAMERA_IMAGE",
    "CHANNEL_TYPES",
    "CONTROLLER_STATUS",
    "GAIN_SET",
    "JOINT_COMMAND",
    "ROBOT_STATE",
    "SIM_GROUND_TRUTH",
    "TASK_COMMAND",
    "TASK_LABEL",
]

ROBOT_STATE: Final = "G1_STATE"  # robot_state_t: sim_bridge | hw_bridge -> rt_controller
JOINT_COMMAND: Final = "G1_COMMAND"  # joint_command_t: rt_controller -> sim_bridge | hw_bridge
CAMERA_IMAGE: Final = "HEAD_CAMERA_RGB"  # camera_image_t: sim_bridge | camera -> perception
TASK_LABEL: Final = "TASK_LABEL"  # task_label_t: perception -> retrieval
GAIN_SET: Final = "GAIN_SET"  # gain_set_t: retrieval -> rt_controller
TASK_COMMAND: Final = "TASK_COMMAND"  # task_command_t: operator / demo -> rt_controller
CONTROLLER_STATUS: Final = "CONTROLLER_STATUS"  # controller_status_t: rt_controller -> monitoring
SIM_GROUND_TRUTH: Final = "SIM_GROUND_TRUTH"  # sim_ground_truth_t: sim_bridge -> evaluation only

CHANNEL_TYPES: Final[dict[str, type]] = {
    ROBOT_STATE: robot_state_t,
    JOINT_COMMAND: joint_command_t,
    CAMERA_IMAGE: camera_image_t,
    TASK_LABEL: task_label_t,
    GAIN_SET: gain_set_t,
    TASK_COMMAND: task_command_t,
    CONTROLLER_STATUS: controller_status_t,
    SIM_GROUND_TRUTH: sim_ground_truth_t,
}
