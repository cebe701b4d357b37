"""The G1's constants every package shares: control rate, arm joint counts and default servo gains.

One definition each, imported by the sim bridge, the hardware bridge (and its emulated G1) and the
controller; nothing else spells these numbers. The joint *order* and count are part of the LCM
contract (:mod:`lcm_types.joints`, every 14-element array of the messages) and are re-exported here.
"""

from __future__ import annotations

from typing import Final

from lcm_types.joints import JOINTS_PER_ARM, NUM_ARM_JOINTS, NUM_GRIPPERS

__all__ = [
    "CONTROL_PERIOD_S",
    "CONTROL_RATE_HZ",
    "DEFAULT_HOLD_KD",
    "DEFAULT_HOLD_KP",
    "JOINTS_PER_ARM",
    "NUM_ARM_JOINTS",
    "NUM_GRIPPERS",
    "ONBOARD_HOLD_KD",
    "ONBOARD_HOLD_KP",
    "SERVO_KD_SHOULDER_ELBOW",
    "SERVO_KD_WRIST",
    "SERVO_KP_SHOULDER_ELBOW",
    "SERVO_KP_WRIST",
    "WAIST_HOLD_KD",
    "WAIST_HOLD_KP",
    "per_arm",
]

CONTROL_RATE_HZ: Final = 50.0  # [Hz] one robot state and one joint command per period
CONTROL_PERIOD_S: Final = 0.02  # [s] 1 / CONTROL_RATE_HZ (written out: exactly the literal every node used)


def per_arm(*one_arm: float) -> tuple[float, ...]:
    """The same per-joint values for both arms: ``one_arm`` (shoulder to wrist, 7 values) twice.

    Raises:
        ValueError: not :data:`JOINTS_PER_ARM` values.
    """
    if len(one_arm) != JOINTS_PER_ARM:
        raise ValueError(f"per_arm: need {JOINTS_PER_ARM} values (shoulder to wrist), got {len(one_arm)}")
    return tuple(float(v) for v in one_arm) * 2


# [N m/rad], [N m s/rad] The default joint servo gains: shoulder and elbow 80 / 3, wrists 40 / 1.5
# per side, as a G1 teleoperation stack uses. The controller's joint commands default to them
# (rt_controller.config kp_shoulder_elbow, ...), and a bridge's start-pose / activation hold (before
# the first controller command) uses them per joint: the sim bridge and the hardware bridge both.
SERVO_KP_SHOULDER_ELBOW: Final = 80.0
SERVO_KD_SHOULDER_ELBOW: Final = 3.0
SERVO_KP_WRIST: Final = 40.0
SERVO_KD_WRIST: Final = 1.5
DEFAULT_HOLD_KP: Final = per_arm(*(SERVO_KP_SHOULDER_ELBOW,) * 4, *(SERVO_KP_WRIST,) * 3)
DEFAULT_HOLD_KD: Final = per_arm(*(SERVO_KD_SHOULDER_ELBOW,) * 4, *(SERVO_KD_WRIST,) * 3)

# [N m/rad], [N m s/rad] The robot's own (firmware) hold the emulated G1 applies while arm_sdk's
# weight is below 1: shoulder and elbow 60 / 2, wrists 30 / 1.
ONBOARD_HOLD_KP: Final = per_arm(60.0, 60.0, 60.0, 60.0, 30.0, 30.0, 30.0)
ONBOARD_HOLD_KD: Final = per_arm(2.0, 2.0, 2.0, 2.0, 1.0, 1.0, 1.0)

# [N m/rad], [N m s/rad] Gains of the hardware bridge's waist hold (yaw, roll, pitch at the angles
# measured at activation) in every arm_sdk command: Unitree's arm_sdk example uses 60 / 1.5.
WAIST_HOLD_KP: Final = 60.0
WAIST_HOLD_KD: Final = 1.5
