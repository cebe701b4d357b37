"""The emulated G1's arms in MuJoCo: the robot's own arm hold, the arm_sdk blend and the motor law.

Model: ``g1_description.robot_mjcf_path()`` (fixed pelvis, 14 arm joints with torque motors whose
limits are Menagerie's ``actuatorfrcrange``, two 1-DoF grippers). Every 2 ms physics step applies
the G1 motor law (``sim_bridge.motor_law``, the one the MuJoCo bridge uses) to the **latest**
blended command, as the robot's motor drivers do; nothing is held from one command to the next.

The robot's own arm controller (weight 0) is emulated as a PD hold of :data:`HOME_Q` with gravity
feed-forward: the arms stay where the robot put them until a bridge takes them over.
"""

from __future__ import annotations

from typing import Final

import mujoco
import numpy as np

from g1_description import GRIPPER_EFFORT_MAX, GRIPPER_JOINT, GRIPPER_Q_MAX, robot_mjcf_path
from g1_description.gripper import GRIPPER_KD, GRIPPER_KP
from hw_bridge.emulated_g1.arm_sdk_blend import MotorTargets, blend
from lcm_types.joints import ARM_JOINT_NAMES, Arm
from sim_bridge.motor_law import gripper_torque, motor_torque

__all__ = ["HOME_Q", "ROBOT_HOLD_KD", "ROBOT_HOLD_KP", "EmulatedG1Physics"]

# [rad] Arms hanging beside the body, elbows slightly bent (same pose as rt_controller's fake robot).
HOME_Q: Final = np.array([0.0, 0.2, 0.0, -0.3, 0.0, 0.0, 0.0, 0.0, -0.2, 0.0, -0.3, 0.0, 0.0, 0.0])
ROBOT_HOLD_KP: Final = np.array([60.0] * 4 + [30.0] * 3 + [60.0] * 4 + [30.0] * 3)  # [N m/rad]
ROBOT_HOLD_KD: Final = np.array([2.0] * 4 + [1.0] * 3 + [2.0] * 4 + [1.0] * 3)  # [N m s/rad]


class EmulatedG1Physics:
    """MuJoCo G1 arms obeying the arm_sdk blend; advance with :meth:`step`.

    Args:
        q0: [rad] shape (14,) initial arm joint positions (default :data:`HOME_Q`).
    """

    def __init__(self, q0: np.ndarray | None = None) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(robot_mjcf_path()))
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        jids = [self.model.joint(n).id for n in ARM_JOINT_NAMES]
        self._qadr = np.array([self.model.jnt_qposadr[j] for j in jids])
        self._dadr = np.array([self.model.jnt_dofadr[j] for j in jids])
        self._act = np.array([self.model.actuator(n).id for n in ARM_JOINT_NAMES])
        self.tau_limit = np.array([self.model.actuator_ctrlrange[a][1] for a in self._act])
        gj = [self.model.joint(GRIPPER_JOINT[a]).id for a in Arm]
        self._gq = np.array([self.model.jnt_qposadr[j] for j in gj])
        self._gd = np.array([self.model.jnt_dofadr[j] for j in gj])
        self._gact = np.array([self.model.actuator(GRIPPER_JOINT[a]).id for a in Arm])
        self.data.qpos[self._qadr] = HOME_Q if q0 is None else q0
        mujoco.mj_forward(self.model, self.data)
        self.home_q = np.array(self.data.qpos[self._qadr])
        self.sdk = MotorTargets(q=self.home_q.copy(), dq=np.zeros(14), kp=np.zeros(14), kd=np.zeros(14), tau=np.zeros(14))
        self.weight = 0.0
        self.gripper_q_des = np.zeros(2)
        self.gripper_effort_max = np.zeros(2)
        self.tau_applied = np.zeros(14)
        self.time = 0.0

    @property
    def q(self) -> np.ndarray:
        """[rad] arm joint positions, shape (14,)."""
        return np.array(self.data.qpos[self._qadr])

    @property
    def dq(self) -> np.ndarray:
        """[rad/s] arm joint velocities, shape (14,)."""
        return np.array(self.data.qvel[self._dadr])

    @property
    def gripper_q(self) -> np.ndarray:
        """[rad] gripper joint positions (0 open .. GRIPPER_Q_MAX closed), shape (2,)."""
        return np.array(self.data.qpos[self._gq])

    @property
    def gripper_dq(self) -> np.ndarray:
        """[rad/s] gripper joint velocities, shape (2,)."""
        return np.array(self.data.qvel[self._gd])

    @property
    def gripper_effort(self) -> np.ndarray:
        """[N m] gripper actuator torques of the last step, shape (2,)."""
        return np.array(self.data.ctrl[self._gact])

    def set_arm_sdk(self, targets: MotorTargets, weight: float) -> None:
        """Latch the newest valid ``rt/arm_sdk`` command (it stays in effect until the next one)."""
        self.sdk, self.weight = targets, weight

    def set_gripper(self, index: int, q_des: float, effort_max: float, enable: bool) -> None:
        """Latch a gripper command frame (disabled: zero effort)."""
        self.gripper_q_des[index] = min(max(q_des, 0.0), GRIPPER_Q_MAX)
        self.gripper_effort_max[index] = min(max(effort_max, 0.0), GRIPPER_EFFORT_MAX) if enable else 0.0

    def _robot_targets(self) -> MotorTargets:
        # The robot's own hold: PD on HOME_Q with the static gravity torque (qfrc_bias at dq ~ 0).
        gravity = np.array(self.data.qfrc_bias[self._dadr])
        return MotorTargets(q=self.home_q, dq=np.zeros(14), kp=ROBOT_HOLD_KP, kd=ROBOT_HOLD_KD, tau=gravity)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, applying the blended motor law on every one."""
        for _ in range(n):
            cmd = blend(self._robot_targets(), self.sdk, self.weight)
            self.tau_applied = motor_torque(self.q, self.dq, cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau, self.tau_limit)
            self.data.ctrl[self._act] = self.tau_applied
            self.data.ctrl[self._gact] = gripper_torque(self.gripper_q, self.gripper_dq, self.gripper_q_des,
                                                        self.gripper_effort_max, GRIPPER_KP, GRIPPER_KD, GRIPPER_EFFORT_MAX)
            mujoco.mj_step(self.model, self.data)
            self.time += self.dt
