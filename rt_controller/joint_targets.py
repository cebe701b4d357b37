"""Hand targets to joint targets, and the last safe joint command.

IK (:class:`rt_controller.ik.DlsIk`, clamped to the joint limits minus ``joint_limit_margin``) →
per-tick slew limit from the last command sent (:mod:`rt_controller.safety`). The stage remembers
the last safe command (``q_cmd``, ``gripper_cmd``): a hold sends it again, and seeding keeps it when
the robot is still near it, so the first command after a hold moves at most one slew step.
"""

from __future__ import annotations

import numpy as np

from g1_description import GRIPPER_Q_MAX
from lcm_types.joints import ArmJoint
from rt_controller.config import ControllerConfig
from rt_controller.ik import DlsIk, IkResult
from rt_controller.model import ArmModel
from rt_controller.safety import joint_target_bounds, slew_limit

__all__ = ["JointTargets"]

# [rad] After a hold, a measured pose farther than this from the held target means the robot did not
# hold it (restarted, went limp): re-seed the command from the measured pose rather than slew from a
# target the robot is not at (the first command would otherwise be that far from the real pose).
_RESEED_TOLERANCE = 0.1
_WRIST = {ArmJoint.left_wrist_roll_joint, ArmJoint.left_wrist_pitch_joint, ArmJoint.left_wrist_yaw_joint,
          ArmJoint.right_wrist_roll_joint, ArmJoint.right_wrist_pitch_joint, ArmJoint.right_wrist_yaw_joint}


def clip_gripper(q: np.ndarray) -> np.ndarray:
    """Gripper targets into [0, GRIPPER_Q_MAX] (np.clip's result without its dispatch cost)."""
    return np.minimum(np.maximum(q, 0.0), GRIPPER_Q_MAX)


class JointTargets:
    """IK, joint bounds, slew limit and the last safe command of both arms (contract joint order).

    Args:
        cfg: configuration (IK, margins, slew rate, servo gains).
        model: the arm model.
    """

    def __init__(self, cfg: ControllerConfig, model: ArmModel) -> None:
        self.q_lo, self.q_hi = joint_target_bounds(model.q_lower, model.q_upper, cfg.joint_limit_margin)
        self.ik = DlsIk(model, self.q_lo, self.q_hi, damping=cfg.ik_damping, rot_weight=cfg.ik_rot_weight,
                        iterations=cfg.ik_iterations, posture_gain=cfg.ik_posture_gain)
        self.slew_step = cfg.slew_rate_max * cfg.dt_nominal  # [rad/tick]
        kp = np.array([cfg.kp_wrist if j in _WRIST else cfg.kp_shoulder_elbow for j in ArmJoint])
        kd = np.array([cfg.kd_wrist if j in _WRIST else cfg.kd_shoulder_elbow for j in ArmJoint])
        self.kp, self.kd = kp.tolist(), kd.tolist()  # [N m/rad], [N m s/rad] constant: converted once
        self.q_rest = np.zeros(len(ArmJoint))  # [rad] IK null-space rest posture (latched at seeding)
        self.q_cmd: np.ndarray | None = None  # last safe command sent [rad]
        self.gripper_cmd = np.zeros(2)  # [rad] its gripper targets

    def clamp(self, q: np.ndarray) -> np.ndarray:
        """Joint positions into the target bounds."""
        return np.minimum(np.maximum(q, self.q_lo), self.q_hi)

    def seed(self, q_meas: np.ndarray, gripper_meas: np.ndarray, *, restarted: bool) -> None:
        """Latch the rest posture on the measured pose; keep the held command unless the robot is not at
        it (first state, a robot-side restart, or farther than the re-seed tolerance)."""
        q = self.clamp(q_meas)
        self.q_rest = q
        if self.q_cmd is None or restarted or float(np.max(np.abs(q - self.q_cmd))) > _RESEED_TOLERANCE:
            self.gripper_cmd = np.clip(gripper_meas, 0.0, GRIPPER_Q_MAX)
            self.q_cmd = q

    def held(self, q_meas: np.ndarray, gripper_meas: np.ndarray) -> np.ndarray:
        """The command a hold sends: the last safe one (where the robot is, on a fault at the very first state)."""
        if self.q_cmd is None:
            self.q_cmd = self.clamp(q_meas)
            self.gripper_cmd = np.clip(gripper_meas, 0.0, GRIPPER_Q_MAX)
        return self.q_cmd

    def last(self) -> np.ndarray:
        """The last safe command (only called once one was set)."""
        if self.q_cmd is None:  # pragma: no cover - set by seed()
            raise RuntimeError("no command to slew from")
        return self.q_cmd

    def solve(self, x_cmd: np.ndarray, R_cmd: np.ndarray) -> IkResult:
        """IK from the last command toward the hand targets ((2, 3) [m], (2, 3, 3))."""
        return self.ik.solve(self.last(), x_cmd, R_cmd, q_rest=self.q_rest)

    def slew(self, q_target: np.ndarray) -> np.ndarray:
        """The per-tick slew limit from the last command."""
        return slew_limit(q_target, self.last(), self.slew_step)
