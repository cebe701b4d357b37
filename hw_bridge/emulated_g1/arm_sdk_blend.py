"""How the emulated G1 combines ``rt/arm_sdk`` with its own arm controller (pure).

The G1 firmware blends the arm_sdk command with the robot's own (locomotion/onboard) command per
arm motor by the weight ``w = motor_cmd[29].q`` clipped to [0, 1]. Unitree does not document the
exact formula; the emulation uses the linear blend of every motor-law input::

    q_des = (1 - w) q_robot + w q_sdk        (likewise dq_des, kp, kd, tau_ff)

and the motor law ``tau = tau_ff + kp (q_des - q) + kd (dq_des - dq)`` is applied every physics step
from the latest blend. So w = 0 leaves the arms entirely to the robot, w = 1 entirely to the SDK
writer, and any jump of w is a jump of the arm target: exactly what the bridge's ramp prevents.
A non-finite weight counts as 0 (the robot keeps its arms).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from hw_bridge.g1_motors import ARM_MOTORS, WAIST_MOTORS, WEIGHT_MOTOR

__all__ = ["MotorTargets", "blend", "targets_from_lowcmd", "untouched_motor_fields", "waist_fields"]


@dataclass(frozen=True)
class MotorTargets:
    """Motor-law inputs of the 14 arm motors (ArmJoint order): [rad] q, [rad/s] dq, [N m/rad] kp,
    [N m s/rad] kd, [N m] tau, each shape (14,)."""

    q: np.ndarray
    dq: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau: np.ndarray


def blend(robot: MotorTargets, sdk: MotorTargets, weight: float) -> MotorTargets:
    """The linear arm_sdk blend (module docstring); ``weight`` is clipped to [0, 1], NaN -> 0."""
    w = 0.0 if not math.isfinite(weight) else min(max(float(weight), 0.0), 1.0)
    return MotorTargets(*((1.0 - w) * getattr(robot, n) + w * getattr(sdk, n) for n in ("q", "dq", "kp", "kd", "tau")))


def targets_from_lowcmd(msg: Any) -> tuple[MotorTargets, float]:
    """The arm motors' targets and the weight carried by a ``unitree_hg`` LowCmd_ on rt/arm_sdk."""
    ms = [msg.motor_cmd[m] for m in ARM_MOTORS]
    targets = MotorTargets(q=np.array([m.q for m in ms], dtype=float), dq=np.array([m.dq for m in ms], dtype=float),
                           kp=np.array([m.kp for m in ms], dtype=float), kd=np.array([m.kd for m in ms], dtype=float),
                           tau=np.array([m.tau for m in ms], dtype=float))
    return targets, float(msg.motor_cmd[WEIGHT_MOTOR].q)


def waist_fields(msg: Any) -> list[list[float]]:
    """The waist motors' (12-14) ``[mode, q, dq, tau, kp, kd]`` in a LowCmd_ (a hold must keep them constant)."""
    return [[float(v) for v in (m.mode, m.q, m.dq, m.tau, m.kp, m.kd)] for m in (msg.motor_cmd[i] for i in WAIST_MOTORS)]


def untouched_motor_fields(msg: Any) -> list[int]:
    """Indices of the motors that must stay all-zero (legs 0-11, 29-34 apart from the weight) but are not."""
    touched = []
    for i, m in enumerate(msg.motor_cmd):
        if i in ARM_MOTORS or i in WAIST_MOTORS:
            continue
        fields = [m.mode, m.dq, m.tau, m.kp, m.kd] + ([] if i == WEIGHT_MOTOR else [m.q])
        if any(v != 0 for v in fields):
            touched.append(i)
    return touched
