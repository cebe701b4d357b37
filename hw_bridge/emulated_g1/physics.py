"""The emulated G1's arms in MuJoCo: the robot's own arm hold, the arm_sdk blend and the motor law.

Model: ``g1_description.robot_mjcf_path()`` (fixed pelvis, 14 arm joints with torque motors whose
limits are Menagerie's ``actuatorfrcrange``, two 1-DoF grippers). Every 2 ms physics step applies
the G1 motor law (``g1_description.motor_law``, the one the MuJoCo bridge uses) to the **latest**
blended command, as the robot's motor drivers do; nothing is held from one command to the next.

The robot's own arm controller (weight 0) is emulated as a PD hold of :data:`HOME_Q` with gravity
feed-forward: the arms stay where the robot put them until a bridge takes them over.

With a ``scene`` (a ``sim_bridge`` scene name, e.g. ``grasp_rigid``) the model is that scene's
(table, objects: ``sim_bridge.scene_model.build_scene_model``) and the robot's own hold is the
scene's arm start pose, as if the operator had put the hands above the table before starting.

Grippers, two ways: a CAN command latches (q_des, effort) for the simulator's pincer servo
(``g1_description.motor_law.gripper_torque``); a Dex1-1 command (:meth:`EmulatedG1Physics.set_gripper_motor`)
drives the same pincer joint as the Dex1 motor would: the motor PD law ``kp (q - q_m) + kd (dq - dq_m)
+ tau`` in motor coordinates (:mod:`hw_bridge.dex1_mapping`), clipped to :data:`DEX1_MOTOR_TAU_MAX`,
through the mapping's transmission onto the hinge.

Torque measurement (:mod:`sim_bridge.torque_sensing`, as the MuJoCo bridge): the arm joints have
``frictionloss`` = ``sensing.arm_friction_nm`` (0.6 N m by default) and :meth:`EmulatedG1Physics.tau_est`
reports the motor torque of the last step plus white noise (``sensing.tau_noise_nm``, seeded by
``seed``), as the motors' ``tau_est`` in ``rt/lowstate``.
"""

from __future__ import annotations

from typing import Final

import mujoco
import numpy as np

from g1_description import GRIPPER_EFFORT_MAX, GRIPPER_JOINT, GRIPPER_Q_MAX, robot_mjcf_path
from g1_description.gripper import GRIPPER_KD, GRIPPER_KP
from g1_description.motor_law import gripper_torque, motor_torque
from g1_description.robot import NUM_ARM_JOINTS, ONBOARD_HOLD_KD, ONBOARD_HOLD_KP
from hw_bridge.dex1_mapping import Dex1Command, Dex1Mapping
from hw_bridge.emulated_g1.arm_sdk_blend import MotorTargets, blend
from hw_bridge.errors import ConfigError
from lcm_types.joints import ARM_JOINT_NAMES, Arm
from sim_bridge.torque_sensing import TorqueSensing

__all__ = ["DEX1_MOTOR_TAU_MAX", "HOME_Q", "EmulatedG1Physics"]

# [rad] Arms hanging beside the body, elbows slightly bent (same pose as rt_controller's fake robot).
HOME_Q: Final = np.array([0.0, 0.2, 0.0, -0.3, 0.0, 0.0, 0.0, 0.0, -0.2, 0.0, -0.3, 0.0, 0.0, 0.0])
_ONBOARD_KP: Final = np.array(ONBOARD_HOLD_KP)  # [N m/rad]
_ONBOARD_KD: Final = np.array(ONBOARD_HOLD_KD)  # [N m s/rad]
# [N m motor] torque limit of the emulated Dex1 motor (an assumption: above the 0.9 N m that
# xr_teleoperate's kp 5 x 0.18 rad window can ask for, so the window, not this, bounds the squeeze).
DEX1_MOTOR_TAU_MAX: Final = 1.0


class EmulatedG1Physics:
    """MuJoCo G1 arms obeying the arm_sdk blend; advance with :meth:`step`.

    Args:
        q0: [rad] shape (14,) initial arm joint positions (default :data:`HOME_Q`, or the scene's start pose).
        scene: a ``sim_bridge`` scene name (table and objects), or ``None`` for the robot alone.
        seed: the scene variation (and the seed of the tau_est noise).
        sensing: joint friction and tau_est noise (default: :class:`TorqueSensing` defaults, on).

    Raises:
        ConfigError: an unknown scene, or one whose hands start holding an object (not emulated here).
    """

    def __init__(self, q0: np.ndarray | None = None, scene: str | None = None, seed: int = 0, *,
                 sensing: TorqueSensing | None = None) -> None:
        self.scene = scene
        self._target_body: int | None = None
        self._target_z0 = 0.0
        if scene is None:
            self.model = mujoco.MjModel.from_xml_path(str(robot_mjcf_path()))
        else:
            from sim_bridge.scene_model import build_scene_model
            from sim_bridge.scenes import sample_variation, scene_names

            if scene not in scene_names():
                raise ConfigError(f"emulated G1: unknown scene {scene!r} (known: {', '.join(scene_names())})")
            var = sample_variation(scene, seed)
            if any(var.held_by(a) is not None for a in Arm):
                raise ConfigError(f"emulated G1: scene {scene!r} starts with a held object, which is not emulated")
            self.variation = var
            self.model = build_scene_model(var)
            q0 = var.arm_q_start if q0 is None else q0
        jids = [self.model.joint(n).id for n in ARM_JOINT_NAMES]
        self._qadr = np.array([self.model.jnt_qposadr[j] for j in jids])
        self._dadr = np.array([self.model.jnt_dofadr[j] for j in jids])
        self.sensing = sensing or TorqueSensing()
        self.model.dof_frictionloss[self._dadr] = self.sensing.arm_friction_nm
        self._tau_rng = np.random.default_rng([int(seed), 0x7A0E])
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self._act = np.array([self.model.actuator(n).id for n in ARM_JOINT_NAMES])
        self.tau_limit = np.array([self.model.actuator_ctrlrange[a][1] for a in self._act])
        gj = [self.model.joint(GRIPPER_JOINT[a]).id for a in Arm]
        self._gq = np.array([self.model.jnt_qposadr[j] for j in gj])
        self._gd = np.array([self.model.jnt_dofadr[j] for j in gj])
        self._gact = np.array([self.model.actuator(GRIPPER_JOINT[a]).id for a in Arm])
        self.data.qpos[self._qadr] = HOME_Q if q0 is None else q0
        mujoco.mj_forward(self.model, self.data)
        if scene is not None:
            self._target_body = self.model.body(self.variation.target).id
            self._target_z0 = float(self.data.xpos[self._target_body][2])
        self.dex1 = Dex1Mapping()
        self._dex1_cmd: list[Dex1Command | None] = [None, None]
        self.dex1_tau = np.zeros(2)  # [N m motor] last emulated Dex1 motor torques
        self.home_q = np.array(self.data.qpos[self._qadr])
        zeros = np.zeros(NUM_ARM_JOINTS)
        self.sdk = MotorTargets(q=self.home_q.copy(), dq=zeros.copy(), kp=zeros.copy(), kd=zeros.copy(), tau=zeros.copy())
        self.weight = 0.0
        self.gripper_q_des = np.zeros(2)
        self.gripper_effort_max = np.zeros(2)
        self.tau_applied = np.zeros(NUM_ARM_JOINTS)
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

    def tau_est(self) -> np.ndarray:
        """[N m] What the arm motors report as ``tau_est``: the last step's motor torque + noise, shape (14,)."""
        if self.sensing.tau_noise_nm == 0.0:
            return self.tau_applied.copy()
        return self.tau_applied + self._tau_rng.normal(0.0, self.sensing.tau_noise_nm, NUM_ARM_JOINTS)

    def set_arm_sdk(self, targets: MotorTargets, weight: float) -> None:
        """Latch the newest valid ``rt/arm_sdk`` command (it stays in effect until the next one)."""
        self.sdk, self.weight = targets, weight

    def target_lift(self) -> float:
        """[m] how far the scene's target object is above its start height (0 without a scene)."""
        if self._target_body is None:
            return 0.0
        return float(self.data.xpos[self._target_body][2]) - self._target_z0

    @property
    def dex1_motor_q(self) -> np.ndarray:
        """[rad motor] the grippers as the Dex1 motor sees them (0 closed ... 5.4 open), shape (2,)."""
        return np.array([self.dex1.motor_q(a) for a in self.gripper_q])

    @property
    def dex1_motor_dq(self) -> np.ndarray:
        """[rad/s motor] motor velocities (closing is negative), shape (2,)."""
        return np.array([-self.dex1.transmission(a) * v for a, v in zip(self.gripper_q, self.gripper_dq, strict=True)])

    def set_gripper_motor(self, index: int, cmd: Dex1Command) -> None:
        """Latch a Dex1-1 ``MotorCmd_`` for gripper ``index``: from now on the motor law drives that pincer."""
        self._dex1_cmd[index] = cmd

    def _dex1_torques(self, tau: np.ndarray) -> np.ndarray:
        # Motor PD in motor coordinates, onto the hinge by virtual work: tau_hinge = -n(a) tau_motor.
        # Scalar code on purpose: this runs every 2 ms physics step, in real time.
        if self._dex1_cmd[0] is None and self._dex1_cmd[1] is None:
            return tau
        out = tau.copy()
        qpos, qvel, m = self.data.qpos, self.data.qvel, self.dex1
        for i, cmd in enumerate(self._dex1_cmd):
            if cmd is None:
                continue
            a = float(qpos[self._gq[i]])
            n = m.transmission(a)
            tau_m = cmd.kp * (cmd.q - m.motor_q(a)) + cmd.kd * (cmd.dq + n * float(qvel[self._gd[i]])) + cmd.tau
            tau_m = min(max(tau_m, -DEX1_MOTOR_TAU_MAX), DEX1_MOTOR_TAU_MAX)
            self.dex1_tau[i] = tau_m
            out[i] = min(max(-n * tau_m, -GRIPPER_EFFORT_MAX), GRIPPER_EFFORT_MAX)
        return out

    def set_gripper(self, index: int, q_des: float, effort_max: float, enable: bool) -> None:
        """Latch a gripper command frame (disabled: zero effort)."""
        self.gripper_q_des[index] = min(max(q_des, 0.0), GRIPPER_Q_MAX)
        self.gripper_effort_max[index] = min(max(effort_max, 0.0), GRIPPER_EFFORT_MAX) if enable else 0.0

    def _robot_targets(self) -> MotorTargets:
        # The robot's own hold: PD on HOME_Q with the static gravity torque (qfrc_bias at dq ~ 0).
        gravity = np.array(self.data.qfrc_bias[self._dadr])
        return MotorTargets(q=self.home_q, dq=np.zeros(NUM_ARM_JOINTS), kp=_ONBOARD_KP, kd=_ONBOARD_KD, tau=gravity)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, applying the blended motor law on every one."""
        for _ in range(n):
            cmd = blend(self._robot_targets(), self.sdk, self.weight)
            self.tau_applied = motor_torque(self.q, self.dq, cmd.q, cmd.dq, cmd.kp, cmd.kd, cmd.tau, self.tau_limit)
            self.data.ctrl[self._act] = self.tau_applied
            tau_g = gripper_torque(self.gripper_q, self.gripper_dq, self.gripper_q_des, self.gripper_effort_max,
                                   GRIPPER_KP, GRIPPER_KD, GRIPPER_EFFORT_MAX)
            self.data.ctrl[self._gact] = self._dex1_torques(tau_g)
            mujoco.mj_step(self.model, self.data)
            self.time += self.dt
