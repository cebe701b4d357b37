"""Facts about the G1's ``unitree_hg`` motor arrays that the bridge relies on."""

from __future__ import annotations

from typing import Final

from lcm_types.joints import NUM_ARM_JOINTS, UNITREE_ARM_MOTOR_OFFSET

__all__ = [
    "ARM_MOTORS",
    "ARM_SDK_TOPIC",
    "DEX1_CMD_TOPICS",
    "DEX1_STATE_TOPICS",
    "EMULATED_G1_MARK",
    "LEG_MOTORS",
    "LOWCMD_TOPIC",
    "LOWSTATE_TOPIC",
    "NUM_MOTORS",
    "WAIST_MOTORS",
    "WEIGHT_MOTOR",
]

NUM_MOTORS: Final = 35  # unitree_hg LowCmd_/LowState_ motor arrays
# Motors 15..28: left arm then right arm in lcm_types.joints.ArmJoint order. 0..11 legs, 12..14 waist.
ARM_MOTORS: Final = tuple(range(UNITREE_ARM_MOTOR_OFFSET, UNITREE_ARM_MOTOR_OFFSET + NUM_ARM_JOINTS))
LEG_MOTORS: Final = tuple(range(12))
# Waist yaw, roll, pitch. Unitree's arm_sdk examples put them in the arm_sdk joint list (the blend
# covers them); this bridge never moves them, it holds them where they were at activation.
WAIST_MOTORS: Final = (12, 13, 14)
# arm_sdk blend weight in [0, 1] lives in motor_cmd[29].q (G1JointIndex.kNotUsedJoint in Unitree's examples).
WEIGHT_MOTOR: Final = 29
ARM_SDK_TOPIC: Final = "rt/arm_sdk"
LOWSTATE_TOPIC: Final = "rt/lowstate"
# Dex1-1 grippers (left, right), as Unitree's xr_teleoperate names them: unitree_go MotorCmds_ in,
# MotorStates_ out, one motor per message.
DEX1_CMD_TOPICS: Final = ("rt/dex1/left/cmd", "rt/dex1/right/cmd")
DEX1_STATE_TOPICS: Final = ("rt/dex1/left/state", "rt/dex1/right/state")
LOWCMD_TOPIC: Final = "rt/lowcmd"  # the full low-level command; a writer here fights arm_sdk (warned about)

# The emulated G1 writes this into LowState_.reserve[0] (covered by the CRC); the bridge then reports
# robot_state_t.SOURCE_EMULATED_G1 instead of SOURCE_HARDWARE. A real G1 leaves reserve zero.
EMULATED_G1_MARK: Final = 0x47554D45  # b"EMUG" little-endian
