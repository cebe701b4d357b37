"""The command sanitiser: every controller command passes here before it can reach a motor (pure).

Recipe, in order (each step one line in :func:`sanitise`):

1. **Refuse** a command with any non-finite value (NaN/inf in any field): nothing of it is used,
   the reason names the field and the joint. A refused command does not refresh the controller's
   freshness, so repeated refusals end in the stale-command policy (hold, then release).
2. q_des **slew**: at most ``max_step_per_tick`` [rad] away from the previously sent q_des (so a
   far target is approached at ``max_joint_speed * speed_scale``, never jumped to).
3. q_des into the model's joint range shrunk by ``limit_margin`` on both sides. Applied after the
   slew so that it always wins: no q_des outside the margin is ever sent, even when the previous
   one (the measured q seeded at activation) lay outside it; that one step is then at most the
   seed's distance past the margin.
4. |dq_des| <= ``max_joint_speed * speed_scale``.
5. kp into [kp_min, kp_max], kd into [kd_min, kd_max].
6. |tau_ff| <= ``tau_ff_fraction * tau_max``.
7. gripper q into [0, q_max], gripper effort into [0, effort_max].

Every clamp is reported by name (``SanitiseResult.clamped``), so a log and the hil-sim verdict
can tell a command that was used as sent from one that was altered.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hw_bridge.arm_command import ArmCommand
from hw_bridge.config import BridgeConfig
from hw_bridge.limits import ArmLimits
from lcm_types.joints import ARM_JOINT_NAMES

__all__ = ["GripperLimits", "SanitiseResult", "sanitise"]


@dataclass(frozen=True)
class GripperLimits:
    """Admissible gripper targets: [rad] position in [0, q_max], [N m] effort in [0, effort_max]."""

    q_max: float
    effort_max: float


@dataclass(frozen=True)
class SanitiseResult:
    """What the sanitiser made of one command.

    Attributes:
        command: the command to send (``None`` when refused).
        refused_reason: why the command was refused; empty when it was accepted.
        clamped: names of the clamps that changed it, e.g. ``("slew", "joint_limit")``.
    """

    command: ArmCommand | None
    refused_reason: str = ""
    clamped: tuple[str, ...] = ()


def _first_non_finite(cmd: ArmCommand) -> str:
    for name in ("q_des", "dq_des", "kp", "kd", "tau_ff"):
        arr = getattr(cmd, name)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            return f"{name}[{i}] ({ARM_JOINT_NAMES[i]}) is {arr[i]!r}"
    for name in ("gripper_q_des", "gripper_effort_max"):
        arr = getattr(cmd, name)
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            i = int(bad[0])
            return f"{name}[{i}] ({('left', 'right')[i]}) is {arr[i]!r}"
    return ""


def sanitise(cmd: ArmCommand, q_des_prev: np.ndarray, limits: ArmLimits, grippers: GripperLimits,
             config: BridgeConfig) -> SanitiseResult:
    """Make ``cmd`` safe to send, or refuse it with a reason.

    Args:
        cmd: the raw command (from the controller, or the bridge's own hold).
        q_des_prev: [rad] shape (14,) q_des of the previously sent command (the seed at activation).
        limits: the model's joint limits.
        grippers: the gripper limits.
        config: margins, bounds and the slew limit.

    Returns:
        The sanitised command and what was clamped, or ``command=None`` and the reason.
    """
    # 1. refuse non-finite input outright: a NaN target has no safe "nearest" value.
    reason = _first_non_finite(cmd)
    if reason:
        return SanitiseResult(command=None, refused_reason=f"non-finite command value: {reason}")
    clamped: list[str] = []

    def clip(name: str, value: np.ndarray, lo: np.ndarray | float, hi: np.ndarray | float) -> np.ndarray:
        out = np.clip(value, lo, hi)
        if not np.array_equal(out, value):
            clamped.append(name)
        return out

    # 2. slew relative to what was last sent.
    step = config.max_step_per_tick
    q_des = clip("slew", cmd.q_des, q_des_prev - step, q_des_prev + step)
    # 3. joint range minus margin, last, so it always holds (the margin keeps tracking error off the stop).
    q_des = clip("joint_limit", q_des, limits.q_min + config.limit_margin, limits.q_max - config.limit_margin)
    # 4. velocity target bound (same speed as the slew limit).
    speed = config.max_joint_speed * config.speed_scale
    dq_des = clip("velocity", cmd.dq_des, -speed, speed)
    # 5. gain bounds.
    kp = clip("kp_bounds", cmd.kp, config.array("kp_min"), config.array("kp_max"))
    kd = clip("kd_bounds", cmd.kd, config.array("kd_min"), config.array("kd_max"))
    # 6. feed-forward bound.
    tau_lim = config.tau_ff_fraction * limits.tau_max
    tau_ff = clip("tau_ff", cmd.tau_ff, -tau_lim, tau_lim)
    # 7. grippers.
    gq = clip("gripper_limit", cmd.gripper_q_des, 0.0, grippers.q_max)
    ge = clip("gripper_effort", cmd.gripper_effort_max, 0.0, grippers.effort_max)
    out = ArmCommand(q_des=q_des, dq_des=dq_des, kp=kp, kd=kd, tau_ff=tau_ff, gripper_q_des=gq, gripper_effort_max=ge,
                     seq=cmd.seq)
    return SanitiseResult(command=out, clamped=tuple(clamped))
