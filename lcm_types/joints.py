"""The single source of the G1 arm joint order used in every 14-element array of the contract."""

from __future__ import annotations

from enum import IntEnum
from typing import Final

__all__ = ["ARM_JOINT_NAMES", "NUM_ARM_JOINTS", "NUM_GRIPPERS", "UNITREE_ARM_MOTOR_OFFSET", "Arm", "ArmJoint"]


class Arm(IntEnum):
    """Arm index, equal to ``arm_gains_t.ARM_*`` and to the gripper array index."""

    LEFT = 0
    RIGHT = 1


class ArmJoint(IntEnum):
    """Index into ``robot_state_t.q`` / ``joint_command_t.q_des`` (left arm, then right arm).

    Names are the G1 MJCF/URDF joint names (menagerie ``g1.xml``, Unitree ``g1_29dof.urdf``).
    """

    left_shoulder_pitch_joint = 0
    left_shoulder_roll_joint = 1
    left_shoulder_yaw_joint = 2
    left_elbow_joint = 3
    left_wrist_roll_joint = 4
    left_wrist_pitch_joint = 5
    left_wrist_yaw_joint = 6
    right_shoulder_pitch_joint = 7
    right_shoulder_roll_joint = 8
    right_shoulder_yaw_joint = 9
    right_elbow_joint = 10
    right_wrist_roll_joint = 11
    right_wrist_pitch_joint = 12
    right_wrist_yaw_joint = 13

    @classmethod
    def of_arm(cls, arm: Arm) -> list[ArmJoint]:
        """The 7 joints of one arm, shoulder to wrist."""
        return [j for j in cls if j // JOINTS_PER_ARM == int(arm)]


# The contract's counts (every 14-element array of the .lcm files); g1_description re-exports them.
JOINTS_PER_ARM: Final = 7  # shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw
NUM_ARM_JOINTS: Final = 2 * JOINTS_PER_ARM
NUM_GRIPPERS: Final = 2
ARM_JOINT_NAMES: Final[tuple[str, ...]] = tuple(j.name for j in ArmJoint)
# Unitree unitree_hg LowCmd_/LowState_ motor index of ArmJoint 0 (left shoulder pitch);
# the arms are motors 15..28 in the same order.
UNITREE_ARM_MOTOR_OFFSET: Final = 15
