"""Scripted right-hand grasps on a :class:`sim_bridge.sim.G1Sim` for the sim tests (no controller).

The arm is driven joint-space through the simulator's own motor law: 6D IK waypoints of the right
TCP along straight lines (hand pointing forward, pitched :data:`PITCH` down, jaws level), a PD hold
at the default hold gains with the gravity torque as feed-forward, and the gripper set point.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from g1_description import TCP_SITE, gripper_angle_for_width
from g1_description.joint_command import JointCommand
from g1_description.robot import DEFAULT_HOLD_KD, DEFAULT_HOLD_KP
from lcm_types.joints import Arm, ArmJoint
from rt_controller.config import ControllerConfig
from sim_bridge.objects import CATALOGUE
from sim_bridge.scenes import sample_variation
from sim_bridge.sim import G1Sim

__all__ = [
    "EFFORT",
    "GRASP_DZ",
    "GRASP_MAT",
    "LIFT_M",
    "RIGHT",
    "GraspOutcome",
    "approach",
    "close_and_lift",
    "command",
    "gravity",
    "ik",
    "line",
    "move",
    "seed_with_target",
]

RIGHT = [int(j) for j in ArmJoint.of_arm(Arm.RIGHT)]
_RIGHT_JOINT_NAMES = [f"right_{n}" for n in ("shoulder_pitch_joint", "shoulder_roll_joint", "shoulder_yaw_joint",
                                              "elbow_joint", "wrist_roll_joint", "wrist_pitch_joint", "wrist_yaw_joint")]

# Grasp orientation of the right hand: pointing forward (+x), pitched 0.5 rad down, jaws level.
PITCH = 0.5
GRASP_MAT = np.array([[np.cos(PITCH), 0.0, np.sin(PITCH)], [0.0, 1.0, 0.0], [-np.sin(PITCH), 0.0, np.cos(PITCH)]])
# [m] grasp height offset from the object centre: the low egg a bit above its equator (the jaw tips
# clear the table), the tall bottle a bit below its centre (it tips less).
GRASP_DZ = {"egg": 0.014, "sauce_bottle": -0.03}
LIFT_M = 0.11  # [m] the TCP goes this far up after closing (the object must rise > 9 cm)
# [N m] Gripper effort limit: the controller's default (what it sends for an entry without a lower
# effort_max_nm; the controller sends min(this, the entry's effort_max_nm)).
EFFORT = ControllerConfig().gripper_effort_max


def ik(sim: G1Sim, q0: np.ndarray, target_pos: np.ndarray, target_mat: np.ndarray) -> np.ndarray:
    """Damped-least-squares 6D IK of the right TCP on a scratch copy of the model (right arm only)."""
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.data.qpos
    qadr, dadr = sim._arm_qadr[RIGHT], sim._arm_dadr[RIGHT]
    d.qpos[qadr] = q0[RIGHT]
    site = m.site(TCP_SITE[Arm.RIGHT]).id
    jnt = [m.joint(n).id for n in _RIGHT_JOINT_NAMES]
    lo, hi = m.jnt_range[jnt, 0], m.jnt_range[jnt, 1]
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for _ in range(1500):
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        err_p = target_pos - d.site_xpos[site]
        cur = d.site_xmat[site].reshape(3, 3)
        err_r = 0.5 * sum(np.cross(cur[:, i], target_mat[:, i]) for i in range(3))
        if np.linalg.norm(err_p) < 1e-4:
            break
        mujoco.mj_jacSite(m, d, jp, jr, site)
        J = np.vstack([jp[:, dadr], 0.3 * jr[:, dadr]])
        e = np.concatenate([err_p, 0.3 * err_r])
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-3 * np.eye(6), e)
        # Null-space pull toward the start posture keeps the elbow and the wrist roll sensible.
        N = np.eye(7) - np.linalg.pinv(J) @ J
        dq += N @ (0.02 * (q0[RIGHT] - d.qpos[qadr]))
        dq *= min(1.0, 0.05 / max(np.abs(dq).max(), 1e-12))
        d.qpos[qadr] = np.clip(d.qpos[qadr] + dq, lo, hi)
    q = q0.copy()
    q[RIGHT] = d.qpos[qadr]
    return q


def gravity(sim: G1Sim, q: np.ndarray) -> np.ndarray:
    """[N m] Static gravity torque of the arms at ``q`` (the hold's feed-forward)."""
    d = mujoco.MjData(sim.model)
    d.qpos[:] = sim.data.qpos
    d.qpos[sim._arm_qadr] = q
    mujoco.mj_forward(sim.model, d)
    return d.qfrc_bias[sim._arm_dadr].copy()


def command(sim: G1Sim, q: np.ndarray, grip_right: float, effort: float = EFFORT, *, grip_left: float = 0.0,
            effort_left: float | None = None) -> JointCommand:
    """Hold ``q`` at the default hold gains; grippers at ``grip_left`` (default open) and ``grip_right``.

    ``effort`` [N m] is the right gripper's effort limit, ``effort_left`` the left's (default: ``effort``).
    """
    left = effort if effort_left is None else effort_left
    return JointCommand(q_des=q, dq_des=np.zeros(14), kp=np.array(DEFAULT_HOLD_KP), kd=np.array(DEFAULT_HOLD_KD),
                        tau_ff=gravity(sim, q),
                        gripper_q_des=np.array([grip_left, grip_right]), gripper_effort_max=np.array([left, effort]), seq=0)


def move(sim: G1Sim, q_from: np.ndarray, q_to: np.ndarray, grip_right: float, periods: int, *, effort: float = EFFORT,
         grip_left: float = 0.0, effort_left: float | None = None) -> None:
    """Ramp the arm set point from ``q_from`` to ``q_to`` over 80 % of ``periods`` control periods, then hold."""
    for k in range(1, periods + 1):
        q = q_from + (q_to - q_from) * min(1.0, k / (0.8 * periods))
        sim.write_command(command(sim, q, grip_right, effort, grip_left=grip_left, effort_left=effort_left))
        sim.advance()


def line(sim: G1Sim, q: np.ndarray, p_from: np.ndarray, p_to: np.ndarray, *, grip_right: float, periods: int,
         grip_left: float = 0.0, effort: float = EFFORT, effort_left: float | None = None) -> np.ndarray:
    """Move the right TCP along a straight line at GRASP_MAT orientation (IK waypoints, each seeded by the last)."""
    n_way = 10
    for i in range(1, n_way + 1):
        q_next = ik(sim, q, p_from + (p_to - p_from) * i / n_way, GRASP_MAT)
        move(sim, q, q_next, grip_right, periods // n_way, grip_left=grip_left, effort=effort, effort_left=effort_left)
        q = q_next
    return q


def approach(sim: G1Sim, obj: str, dz: float = 0.0, open_q: float | None = None) -> np.ndarray:
    """Bring the right gripper, open at ``open_q``, around ``obj`` along the hand axis; return the arm pose.

    ``open_q`` defaults to 0.4 rad wider than the object's contact angle.
    """
    q = np.array(sim.variation.arm_q_start)
    p_obj = sim.truth.object_position(obj) + np.array([0.0, 0.0, dz])
    if open_q is None:
        open_q = max(0.0, gripper_angle_for_width(CATALOGUE[obj].nominal_width_m) - 0.4)
    p_pre = p_obj - 0.10 * GRASP_MAT[:, 0] + np.array([0.0, 0.0, 0.04])
    p_high = p_pre + np.array([0.0, 0.0, 0.10])  # come from above: tall objects stay clear of the jaws
    q = line(sim, q, sim.tcp_position(Arm.RIGHT), p_high, grip_right=open_q, periods=50)
    q = line(sim, q, p_high, p_pre, grip_right=open_q, periods=40)
    return line(sim, q, p_pre, p_obj, grip_right=open_q, periods=100)


@dataclass(frozen=True)
class GraspOutcome:
    """What :func:`close_and_lift` measured.

    Attributes:
        rise_m: [m] how far the object's origin rose from its start height.
        jaw_q_closed: [rad] the right gripper joint angle after closing (before the lift).
        held_by_right: the object the right hand holds at the end (``sim.truth.holding()``), or None.
        egg_peak_force_n: [N] the simulator's peak egg squeeze (0 when there is no egg).
    """

    rise_m: float
    jaw_q_closed: float
    held_by_right: str | None
    egg_peak_force_n: float


def close_and_lift(sim: G1Sim, target: str, close_q: float, *, open_q: float | None = None, dz: float | None = None,
                   close_periods: int = 25, hold_periods: int = 50, effort: float = EFFORT) -> GraspOutcome:
    """Approach ``target`` (open at ``open_q``, ``dz`` above its centre, default GRASP_DZ), close to
    ``close_q`` with gripper effort limit ``effort`` [N m], lift the TCP LIFT_M and hold ``hold_periods``
    control periods."""
    z0 = sim.truth.object_position(target)[2]
    q_at = approach(sim, target, dz=GRASP_DZ.get(target, 0.0) if dz is None else dz, open_q=open_q)
    move(sim, q_at, q_at, close_q, close_periods, effort=effort)
    jaw_q = float(sim.data.qpos[sim._grip_qadr[Arm.RIGHT]])
    p_tcp = sim.tcp_position(Arm.RIGHT)
    q_up = line(sim, q_at, p_tcp, p_tcp + np.array([0.0, 0.0, LIFT_M]), grip_right=close_q, periods=60, effort=effort)
    move(sim, q_up, q_up, close_q, hold_periods, effort=effort)
    return GraspOutcome(float(sim.truth.object_position(target)[2] - z0), jaw_q, sim.truth.holding().get(Arm.RIGHT),
                        float(sim.truth.egg_peak_force))


def seed_with_target(scene: str, target: str) -> int:
    """The first seed whose variation of ``scene`` has ``target`` as its target object."""
    return next(s for s in range(100) if sample_variation(scene, s).target == target)


def place_at(sim: G1Sim, obj: str, xy: tuple[float, float]) -> None:
    """Move table object ``obj`` (its free joint) to world ``xy``, same height and orientation, at rest."""
    jnt = sim.model.joint(f"{obj}_free")
    adr, dof = jnt.qposadr[0], jnt.dofadr[0]
    sim.data.qpos[adr:adr + 2] = xy
    sim.data.qvel[dof:dof + 6] = 0.0
    mujoco.mj_forward(sim.model, sim.data)
