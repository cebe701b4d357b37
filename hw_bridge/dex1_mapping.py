"""Contract gripper angle / effort <-> Unitree Dex1-1 motor command / state (pure).

The contract (``joint_command_t`` / ``robot_state_t``, ``g1_description.gripper``) speaks of the
project's pincer: angle ``q`` [rad], 0 = fully open ... ``GRIPPER_Q_MAX`` (1.2) = closed, and an
effort limit [N m] at the pincer hinge. A Dex1-1 gripper is one motor behind a slide: the Dex1
service takes a ``unitree_go`` ``MotorCmd_`` (``q``, ``dq``, ``tau``, ``kp``, ``kd``, ``mode``) per
gripper on ``rt/dex1/<side>/cmd`` and reports ``MotorState_`` on ``rt/dex1/<side>/state``.

What is taken from Unitree's own stack (xr_teleoperate ``teleop/robot_control/robot_hand_unitree.py``,
``Dex1_1_Gripper_Controller``), and what is ours:

* **from xr_teleoperate**: one motor per message (``cmds[0]`` / ``states[0]``); motor position
  ``q`` in [0, 5.4] rad with **0 = closed** and 5.4 = open; ``kp = 5.0``, ``kd = 0.05``,
  ``dq = tau = 0``, ``mode`` left 0; every command clipped to +-0.18 rad around the *measured*
  motor position (their "avoid overflow" step, which bounds the PD torque to ``kp * 0.18``).
* **assumption** (not in Unitree's code): the jaw opening is proportional to the motor position,
  5.4 rad <-> :data:`DEX1_STROKE_M` = 0.09 m (a comment there says the jaws "slide open 9 cm" over
  5.4 rad; it also says 5.4 cm elsewhere: measure it on the robot, ``Dex1Mapping.stroke_m``).
* **ours**: the angle is mapped **by jaw width**, so a gripper-database angle (made for an
  object width, ``gripper_angle_for_width``) opens the Dex1 to the same width; the effort limit is
  mapped by virtual work through the same geometry into a motor torque budget, which is enforced
  the xr_teleoperate way: the per-tick step stays +-``step_max`` around the measured position and
  ``kp = torque budget / step_max`` (capped at ``kp_max``), so ``|kp (q_cmd - q)| <= budget``.

Mapping (``a`` contract angle, ``w(a) = gripper_aperture(a)`` = 2 R sin((Q_MAX - a) / 2), R = 0.08 m)::

    motor q      q_m  = clip(q_open * w(a) / stroke_m, 0, q_open)           [rad motor]
    angle back   a    = gripper_angle_for_width(q_m / q_open * stroke_m)    [rad]
    transmission n(a) = |d q_m / d a| = q_open / stroke_m * R cos((Q_MAX - a) / 2)   (4.0 open .. 4.8 closed)
    torque       tau_m = -effort / n(a)   (closing = effort > 0 at the pincer = motor torque < 0)

At the defaults the contract's effort range [0, 2] N m becomes a motor torque budget of
[0, 0.42] N m (kp [0, 2.3]); the command never exceeds ``kp_max * step_max`` = 0.9 N m, the
torque xr_teleoperate's own window allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from g1_description import GRIPPER_Q_MAX
from g1_description import gripper as grip
from hw_bridge.can_frames import STATUS_ENABLED, STATUS_FAULT, GripperState
from hw_bridge.errors import ConfigError

__all__ = [
    "DEX1_KD",
    "DEX1_KP",
    "DEX1_Q_OPEN",
    "DEX1_STEP_MAX",
    "DEX1_STROKE_M",
    "Dex1Command",
    "Dex1Mapping",
    "dex1_command",
    "gripper_state_from_dex1",
]

DEX1_Q_OPEN: Final = 5.4  # [rad motor] fully open; 0 = closed (xr_teleoperate)
DEX1_STROKE_M: Final = 0.09  # [m] jaw opening at DEX1_Q_OPEN (assumption, see the module docstring)
DEX1_KP: Final = 5.0  # [N m/rad motor] xr_teleoperate's gain: the cap of ours
DEX1_KD: Final = 0.05  # [N m s/rad motor] xr_teleoperate's damping (kd / kp = 0.01 s is kept)
DEX1_STEP_MAX: Final = 0.18  # [rad motor] xr_teleoperate's DELTA_GRIPPER_CMD around the measured q


@dataclass(frozen=True, kw_only=True)
class Dex1Mapping:
    """Geometry and gains of the Dex1-1 mapping (module docstring); every field > 0.

    Attributes:
        q_open: [rad motor] motor position of the fully open gripper (closed = 0).
        stroke_m: [m] jaw opening at ``q_open``.
        kp_max: [N m/rad motor] the largest kp ever sent.
        kd_per_kp: [s] kd = kd_per_kp * kp.
        step_max: [rad motor] largest distance of a command from the measured motor position.
    """

    q_open: float = DEX1_Q_OPEN
    stroke_m: float = DEX1_STROKE_M
    kp_max: float = DEX1_KP
    kd_per_kp: float = DEX1_KD / DEX1_KP
    step_max: float = DEX1_STEP_MAX

    def __post_init__(self) -> None:
        for name in ("q_open", "stroke_m", "kp_max", "kd_per_kp", "step_max"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
                raise ConfigError(f"Dex1Mapping.{name}: must be a finite number > 0, got {value!r}")

    def motor_q(self, angle: float) -> float:
        """[rad motor] Dex1 position for contract angle ``angle`` [rad] (clipped to [0, Q_MAX] first)."""
        return min(max(self.q_open * grip.gripper_aperture(angle) / self.stroke_m, 0.0), self.q_open)

    def angle(self, motor_q: float) -> float:
        """[rad] contract angle for Dex1 position ``motor_q`` [rad motor] (clipped to [0, q_open] first)."""
        q_m = min(max(float(motor_q), 0.0), self.q_open)
        return grip.gripper_angle_for_width(q_m / self.q_open * self.stroke_m)

    def transmission(self, angle: float) -> float:
        """|d motor_q / d angle| at ``angle`` [rad motor / rad]: > 0 everywhere (4.0 open, 4.8 closed)."""
        a = min(max(float(angle), 0.0), GRIPPER_Q_MAX)
        return self.q_open / self.stroke_m * grip.JAW_TCP_RADIUS * math.cos((GRIPPER_Q_MAX - a) / 2.0)

    def torque_budget(self, effort_max: float, angle: float) -> float:
        """[N m motor] motor torque magnitude equal to contract effort ``effort_max`` [N m] at ``angle``."""
        return max(float(effort_max), 0.0) / self.transmission(angle)


@dataclass(frozen=True)
class Dex1Command:
    """One ``unitree_go`` ``MotorCmd_`` for a Dex1-1 gripper, in motor units.

    Attributes:
        q: [rad motor] position target (0 closed ... q_open open).
        dq: [rad/s motor] velocity target (always 0).
        tau: [N m motor] feed-forward torque (always 0).
        kp: [N m/rad motor] stiffness.
        kd: [N m s/rad motor] damping.
        mode: ``MotorCmd_.mode`` (0, as xr_teleoperate leaves it).
    """

    q: float
    dq: float
    tau: float
    kp: float
    kd: float
    mode: int = 0


def dex1_command(mapping: Dex1Mapping, angle_des: float, effort_max: float, motor_q_measured: float) -> Dex1Command:
    """The Dex1 command for a sanitised contract target.

    Args:
        mapping: the geometry and gains.
        angle_des: [rad] contract gripper target (0 open ... Q_MAX closed; already clipped by the sanitiser).
        effort_max: [N m] contract effort limit at the pincer hinge (already in [0, effort_max]).
        motor_q_measured: [rad motor] newest measured Dex1 position (``MotorState_.q``).

    Returns:
        Position target at most ``step_max`` from the measured position, kp such that
        ``kp * step_max`` equals the torque budget of ``effort_max`` (capped at ``kp_max``),
        kd = ``kd_per_kp * kp``; dq = tau = 0.
    """
    q_meas = min(max(float(motor_q_measured), 0.0), mapping.q_open)
    target = mapping.motor_q(angle_des)
    q = min(max(target, q_meas - mapping.step_max), q_meas + mapping.step_max)
    kp = min(mapping.torque_budget(effort_max, mapping.angle(q_meas)) / mapping.step_max, mapping.kp_max)
    return Dex1Command(q=q, dq=0.0, tau=0.0, kp=kp, kd=mapping.kd_per_kp * kp)


def gripper_state_from_dex1(mapping: Dex1Mapping, motor_q: float, motor_dq: float, tau_est: float) -> GripperState:
    """A Dex1 ``MotorState_`` as contract gripper feedback.

    Args:
        mapping: the geometry.
        motor_q, motor_dq, tau_est: [rad motor], [rad/s motor], [N m motor] from ``MotorState_``.

    Returns:
        [rad] angle, [rad/s] angular velocity and [N m] effort (closing positive) at the pincer;
        a non-finite value sets the fault bit (``MotorState_.lost`` is not read: its meaning on the
        Dex1 service is not documented).
    """
    finite = all(math.isfinite(v) for v in (motor_q, motor_dq, tau_est))
    if not finite:
        return GripperState(q=0.0, dq=0.0, effort=0.0, status=STATUS_FAULT)
    a = mapping.angle(motor_q)
    n = mapping.transmission(a)
    return GripperState(q=a, dq=-float(motor_dq) / n, effort=-float(tau_est) * n, status=STATUS_ENABLED)
