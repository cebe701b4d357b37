"""The motor command the simulator applies, parsed and validated once from ``joint_command_t``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcm_types import joint_command_t
from lcm_types.joints import NUM_ARM_JOINTS, NUM_GRIPPERS
from sim_bridge.errors import SimBridgeError

__all__ = ["DEFAULT_HOLD_KD", "DEFAULT_HOLD_KP", "MotorCommand"]

# Gains of the start-pose hold before the first command: shoulder and elbow 80 / 3, wrists 40 / 1.5
# (per side: shoulder pitch, roll, yaw, elbow, wrist roll, pitch, yaw), as a G1 teleoperation stack uses.
DEFAULT_HOLD_KP = np.array([80.0, 80.0, 80.0, 80.0, 40.0, 40.0, 40.0] * 2)  # [N m/rad]
DEFAULT_HOLD_KD = np.array([3.0, 3.0, 3.0, 3.0, 1.5, 1.5, 1.5] * 2)  # [N m s/rad]


@dataclass(frozen=True)
class MotorCommand:
    """Everything the motors need for one command; arrays in ``ArmJoint`` order.

    Attributes:
        q_des, dq_des, kp, kd, tau_ff: shape (14,), [rad], [rad/s], [N m/rad], [N m s/rad], [N m].
        gripper_q_des: [rad] shape (2,), index 0 left, 1 right.
        gripper_effort_max: [N m] shape (2,).
        seq: controller tick of the command; -1 for the simulator's own start-pose hold.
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
        for name in ("q_des", "dq_des", "kp", "kd", "tau_ff", "gripper_q_des", "gripper_effort_max"):
            arr = np.asarray(getattr(self, name), dtype=float)
            want = NUM_GRIPPERS if name.startswith("gripper") else NUM_ARM_JOINTS
            if arr.shape != (want,):
                raise SimBridgeError(f"MotorCommand.{name}: shape {arr.shape}, expected ({want},)")
            if not np.all(np.isfinite(arr)):
                raise SimBridgeError(f"MotorCommand.{name}: non-finite value in {arr.tolist()}")
            if name in ("kp", "kd", "gripper_effort_max") and np.any(arr < 0.0):
                raise SimBridgeError(f"MotorCommand.{name}: negative gain/effort {arr.tolist()}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def from_lcm(cls, msg: joint_command_t) -> MotorCommand:
        """Parse a decoded ``joint_command_t``.

        Raises:
            SimBridgeError: wrong sizes, NaN/inf, or negative gains (the command is then ignored).
        """
        return cls(
            q_des=np.array(msg.q_des, dtype=float),
            dq_des=np.array(msg.dq_des, dtype=float),
            kp=np.array(msg.kp, dtype=float),
            kd=np.array(msg.kd, dtype=float),
            tau_ff=np.array(msg.tau_ff, dtype=float),
            gripper_q_des=np.array(msg.gripper_q_des, dtype=float),
            gripper_effort_max=np.array(msg.gripper_effort_max, dtype=float),
            seq=int(msg.seq),
        )

    @classmethod
    def hold(cls, q: np.ndarray, tau_gravity: np.ndarray, gripper_q: np.ndarray, gripper_effort: np.ndarray) -> MotorCommand:
        """The start-pose hold used before the first command: PD at :data:`DEFAULT_HOLD_KP`/KD toward ``q``
        with the static gravity torque at ``q`` as feed-forward, grippers held at ``gripper_q``."""
        zeros = np.zeros(NUM_ARM_JOINTS)
        return cls(q_des=np.array(q, dtype=float), dq_des=zeros, kp=DEFAULT_HOLD_KP.copy(), kd=DEFAULT_HOLD_KD.copy(),
                   tau_ff=np.array(tau_gravity, dtype=float), gripper_q_des=np.array(gripper_q, dtype=float),
                   gripper_effort_max=np.array(gripper_effort, dtype=float), seq=-1)
