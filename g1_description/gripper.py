"""The 1-DoF pincer gripper that the project adds to each G1 wrist, and its aperture geometry.

Design: two flat jaws in the hand's x-y plane (wrist-yaw-link frame: x along the hand, z the
palm normal when the wrist angles are 0). One jaw is fixed to the wrist-yaw link, tilted by
:data:`FIXED_JAW_TILT` away from the hand axis; the other hangs on a hinge (:data:`GRIPPER_JOINT`)
at :data:`JAW_PIVOT_IN_WRIST` and swings toward it. The joint convention is the one the gripper
database stores:

* ``q = 0``: fully open, the jaws are :data:`GRIPPER_Q_MAX` rad apart;
* ``q = GRIPPER_Q_MAX``: the jaws' inner faces touch.

So the opening angle between the jaws is ``GRIPPER_Q_MAX - q``. The *aperture* at a given joint
angle is the diameter of the largest ball that fits between the jaws with its centre at the TCP
distance from the pivot (:data:`JAW_TCP_RADIUS`). A ball of diameter ``w`` held there touches
both jaws at ``q = gripper_angle_for_width(w)``; commanding a little more closes on it with a
force of about ``kp * dq / JAW_TCP_RADIUS``.

Everything is mirrored in y for the left hand.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from lcm_types.joints import Arm

__all__ = [
    "FIXED_JAW_TILT",
    "GRIPPER_EFFORT_MAX",
    "GRIPPER_KD",
    "GRIPPER_KP",
    "GRIPPER_MAX_SPEED",
    "GRIPPER_Q_MAX",
    "JAW_HALF_HEIGHT",
    "JAW_LENGTH",
    "JAW_PIVOT_IN_WRIST",
    "JAW_TCP_RADIUS",
    "JAW_THICKNESS",
    "gripper_angle_for_width",
    "gripper_aperture",
    "gripper_max_width",
    "side_sign",
]

# [rad] Joint range of each gripper hinge: 0 = fully open, GRIPPER_Q_MAX = jaws touching.
GRIPPER_Q_MAX: Final = 1.2
# [m] Hinge axis position in the wrist-yaw-link frame (right hand; y mirrored for the left).
JAW_PIVOT_IN_WRIST: Final = np.array([0.02, 0.0, 0.0])
# [rad] The fixed jaw points this far off the hand x axis, away from the moving jaw, so that the
# bisector of a typical grasp (4-7 cm objects) lies close to the hand axis and the TCP.
FIXED_JAW_TILT: Final = 0.35
JAW_LENGTH: Final = 0.10  # [m] pivot to jaw tip (2 cm past the TCP: short tips clear the table)
JAW_THICKNESS: Final = 0.008  # [m]
JAW_HALF_HEIGHT: Final = 0.015  # [m] half extent along the wrist z axis
# [m] Distance pivot -> TCP (lcm/g1_description TCP_OFFSET_IN_WRIST x = 0.10).
JAW_TCP_RADIUS: Final = 0.08

# Gripper servo emulated by the simulator every physics step: the set point q_sp slews toward the
# commanded q_des at GRIPPER_MAX_SPEED (full stroke in 0.8 s, like a small electric gripper), then
#   tau = clip(GRIPPER_KP (q_sp - q) - GRIPPER_KD dq, +-min(effort_max_cmd, GRIPPER_EFFORT_MAX)).
GRIPPER_MAX_SPEED: Final = 1.5  # [rad/s]
GRIPPER_KP: Final = 20.0  # [N m/rad]
GRIPPER_KD: Final = 0.3  # [N m s/rad]
# [N m] Actuator torque limit: about 25 N squeeze at the TCP radius, like a small electric gripper.
GRIPPER_EFFORT_MAX: Final = 2.0


def side_sign(arm: Arm) -> float:
    """+1 for the right hand, -1 for the left: the y mirror of the gripper geometry."""
    return 1.0 if arm == Arm.RIGHT else -1.0


def gripper_aperture(q_rad: float) -> float:
    """[m] Diameter of the largest ball held at the TCP radius between the jaws at joint angle ``q_rad``.

    Args:
        q_rad: [rad] gripper joint angle, clipped to [0, GRIPPER_Q_MAX].
    """
    q = min(max(float(q_rad), 0.0), GRIPPER_Q_MAX)
    return 2.0 * JAW_TCP_RADIUS * math.sin((GRIPPER_Q_MAX - q) / 2.0)


def gripper_max_width() -> float:
    """[m] The widest object the gripper can take at the TCP radius (aperture at q = 0)."""
    return gripper_aperture(0.0)


def gripper_angle_for_width(width_m: float) -> float:
    """[rad] Gripper joint angle at which the jaws just touch an object of ``width_m`` at the TCP radius.

    The inverse of :func:`gripper_aperture`. A width wider than :func:`gripper_max_width` gives 0
    (fully open), a width <= 0 gives GRIPPER_Q_MAX. To grasp, command this angle plus a margin
    (the squeeze); to release, command this angle minus a margin.
    """
    w = float(width_m)
    if w <= 0.0:
        return GRIPPER_Q_MAX
    ratio = w / (2.0 * JAW_TCP_RADIUS)
    if ratio >= math.sin(GRIPPER_Q_MAX / 2.0):
        return 0.0
    return GRIPPER_Q_MAX - 2.0 * math.asin(ratio)
