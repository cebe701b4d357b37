"""The joint command a bridge sends to the motors (14 arm joints + 2 grippers), as one small
immutable value type shared by the hardware bridge, the sim bridge and the in-process episode
runner; its values are checked by :mod:`g1_description.command_checks` (sanitise) and
:meth:`JointCommand.unfit_reason` (what the motor law may not be given)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from g1_description.robot import NUM_ARM_JOINTS, NUM_GRIPPERS
from lcm_types import joint_command_t

__all__ = ["JointCommand", "JointCommandError"]

_ARM_FIELDS = ("q_des", "dq_des", "kp", "kd", "tau_ff")
_GRIPPER_FIELDS = ("gripper_q_des", "gripper_effort_max")
_NON_NEGATIVE = ("kp", "kd", "gripper_effort_max")


class JointCommandError(ValueError):
    """A joint command array has the wrong shape."""


@dataclass(frozen=True)
class JointCommand:
    """Targets for the 14 arm motors and the two grippers (arrays in ``ArmJoint`` order, read-only copies).

    Values are **not** checked here (a raw controller command may contain NaN): the sanitiser does
    that and says why it refused, and :meth:`unfit_reason` says what the motor law may not be
    given. Only the shapes are enforced.

    Attributes:
        q_des: [rad] shape (14,).
        dq_des: [rad/s] shape (14,).
        kp: [N m/rad] shape (14,).
        kd: [N m s/rad] shape (14,).
        tau_ff: [N m] shape (14,).
        gripper_q_des: [rad] shape (2,), 0 left, 1 right.
        gripper_effort_max: [N m] shape (2,).
        seq: the controller tick that produced it; -1 for a bridge's own start-pose / seeded hold.

    Raises:
        JointCommandError: an array of the wrong shape.
    """

    q_des: np.ndarray
    dq_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    tau_ff: np.ndarray
    gripper_q_des: np.ndarray
    gripper_effort_max: np.ndarray
    seq: int = -1

    def __post_init__(self) -> None:
        for name in _ARM_FIELDS + _GRIPPER_FIELDS:
            arr = np.array(getattr(self, name), dtype=float)
            want = NUM_GRIPPERS if name in _GRIPPER_FIELDS else NUM_ARM_JOINTS
            if arr.shape != (want,):
                raise JointCommandError(f"JointCommand.{name}: shape {arr.shape}, expected ({want},)")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_lcm(cls, msg: joint_command_t) -> JointCommand:
        """The command carried by a decoded ``joint_command_t`` (values unchecked)."""
        a = np.asarray
        return cls(q_des=a(msg.q_des, float), dq_des=a(msg.dq_des, float), kp=a(msg.kp, float), kd=a(msg.kd, float),
                   tau_ff=a(msg.tau_ff, float), gripper_q_des=a(msg.gripper_q_des, float),
                   gripper_effort_max=a(msg.gripper_effort_max, float), seq=int(msg.seq))

    @classmethod
    def hold(cls, q: np.ndarray, kp: np.ndarray, kd: np.ndarray, gripper_q: np.ndarray, gripper_effort: np.ndarray,
             *, tau_ff: np.ndarray | None = None) -> JointCommand:
        """Hold position ``q`` [rad] with zero velocity and ``tau_ff`` [N m] feed-forward (default zero),
        ``seq`` -1: a bridge's activation seed or the simulator's start-pose hold."""
        zeros = np.zeros(NUM_ARM_JOINTS)
        return cls(q_des=q, dq_des=zeros, kp=kp, kd=kd, tau_ff=zeros if tau_ff is None else tau_ff,
                   gripper_q_des=gripper_q, gripper_effort_max=gripper_effort, seq=-1)

    def held(self) -> JointCommand:
        """This command as a hold: same targets, gains and feed-forward, zero velocity target."""
        return JointCommand(q_des=self.q_des, dq_des=np.zeros(NUM_ARM_JOINTS), kp=self.kp, kd=self.kd,
                            tau_ff=self.tau_ff, gripper_q_des=self.gripper_q_des,
                            gripper_effort_max=self.gripper_effort_max, seq=self.seq)

    def all_finite(self) -> bool:
        """Every value of every field is finite.

        One sum per field decides the common case (a NaN or an infinity makes the sum non-finite,
        so a finite sum proves the field finite); a field whose sum is not finite (a NaN or an
        infinity, or finite values whose sum overflows) is checked element by element.
        """
        for name in _ARM_FIELDS + _GRIPPER_FIELDS:
            arr = getattr(self, name)
            if not math.isfinite(float(np.add.reduce(arr))) and not bool(np.isfinite(arr).all()):
                return False
        return True

    def unfit_reason(self) -> str:
        """Why the motor law may not be given this command (a non-finite value, a negative gain or
        effort), naming the field; ``""`` when it may."""
        finite = self.all_finite()
        for name in _ARM_FIELDS + _GRIPPER_FIELDS:
            arr = getattr(self, name)
            if not finite and not np.all(np.isfinite(arr)):
                return f"JointCommand.{name}: non-finite value in {arr.tolist()}"
            if name in _NON_NEGATIVE and np.any(arr < 0.0):
                return f"JointCommand.{name}: negative gain/effort {arr.tolist()}"
        return ""
