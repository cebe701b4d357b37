"""The G1 joint motor law and the gripper servo, as pure functions (applied every physics step).

Shared by the MuJoCo bridge (:mod:`sim_bridge.sim`) and the emulated G1 (:mod:`hw_bridge.emulated_g1`),
so neither bridge imports the other for it.

The simulator evaluates these on every physics step (2 ms) from the *latest* joint command, as the
G1's motor drivers do at their own rate; it never holds a torque computed once per command.
"""

from __future__ import annotations

import numpy as np

# ``np.clip(a, lo, hi)``'s values, bit for bit: its own ufunc, without np.clip's Python argument
# handling (~3 us a call here); the per-command checks use it too.
try:
    from numpy._core.umath import clip  # type: ignore[attr-defined]  # a ufunc the stubs do not list
except ImportError:  # pragma: no cover - another numpy layout
    clip = np.clip

__all__ = ["clip", "gripper_target", "gripper_torque", "motor_torque", "slew"]


def motor_torque(  # noqa: PLR0917 - the arguments are the terms of the motor law, in order
    q: np.ndarray,
    dq: np.ndarray,
    q_des: np.ndarray,
    dq_des: np.ndarray,
    kp: np.ndarray,
    kd: np.ndarray,
    tau_ff: np.ndarray,
    tau_limit: np.ndarray,
) -> np.ndarray:
    """G1 motor law ``tau = clip(tau_ff + kp (q_des - q) + kd (dq_des - dq), -tau_limit, tau_limit)``.

    Args:
        q, dq: [rad], [rad/s] measured joint positions and velocities, shape (n,).
        q_des, dq_des: [rad], [rad/s] targets, shape (n,).
        kp, kd: [N m/rad], [N m s/rad] gains, shape (n,).
        tau_ff: [N m] feed-forward torque, shape (n,).
        tau_limit: [N m] symmetric motor torque limit (> 0), shape (n,).

    Returns:
        [N m] motor torques, shape (n,).
    """
    tau = tau_ff + kp * (q_des - q) + kd * (dq_des - dq)
    return clip(tau, -tau_limit, tau_limit)


def slew(setpoint: np.ndarray, target: np.ndarray, max_step: float) -> np.ndarray:
    """Move ``setpoint`` toward ``target`` by at most ``max_step`` per element (same units)."""
    return setpoint + clip(target - setpoint, -max_step, max_step)


def gripper_target(q_des: np.ndarray, q_max: float) -> np.ndarray:
    """The gripper servo's target: the commanded jaw positions clipped to ``[0, q_max]`` [rad]."""
    return clip(q_des, 0.0, q_max)


def gripper_torque(  # noqa: PLR0917 - same shape as motor_torque
    q: np.ndarray,
    dq: np.ndarray,
    q_des: np.ndarray,
    effort_max: np.ndarray,
    kp: float,
    kd: float,
    effort_limit: float,
) -> np.ndarray:
    """Position servo with an effort limit: ``clip(kp (q_des - q) - kd dq, +-min(effort_max, effort_limit))``.

    Args:
        q, dq: [rad], [rad/s] gripper joint positions and velocities, shape (2,).
        q_des: [rad] gripper targets, shape (2,).
        effort_max: [N m] per-command effort limit, shape (2,); negative values count as 0.
        kp, kd: [N m/rad], [N m s/rad] servo gains.
        effort_limit: [N m] actuator limit that no command can exceed.
    """
    limit = clip(effort_max, 0.0, effort_limit)
    return clip(kp * (q_des - q) - kd * dq, -limit, limit)
