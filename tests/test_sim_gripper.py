"""Gripper behaviour on real scenes: grasp, lift 10 cm and hold; the egg breaks only under a hard squeeze."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from g1_description import GRIPPER_Q_MAX, TCP_SITE, gripper_angle_for_width
from lcm_types.joints import Arm, ArmJoint
from sim_bridge.command import DEFAULT_HOLD_KD, DEFAULT_HOLD_KP, MotorCommand
from sim_bridge.objects import CATALOGUE, EGG_BREAK_FORCE_N
from sim_bridge.scenes import sample_variation
from sim_bridge.sim import G1Sim

pytestmark = pytest.mark.slow

RIGHT = [int(j) for j in ArmJoint.of_arm(Arm.RIGHT)]


def _ik(sim: G1Sim, q0: np.ndarray, target_pos: np.ndarray, target_mat: np.ndarray) -> np.ndarray:
    """Damped-least-squares 6D IK of the right TCP on a scratch copy of the model (right arm only)."""
    m = sim.model
    d = mujoco.MjData(m)
    d.qpos[:] = sim.data.qpos
    qadr, dadr = sim._arm_qadr[RIGHT], sim._arm_dadr[RIGHT]
    d.qpos[qadr] = q0[RIGHT]
    site = m.site(TCP_SITE[Arm.RIGHT]).id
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
        d.qpos[qadr] = np.clip(d.qpos[qadr] + dq, m.jnt_range[[sim.model.joint(f"right_{n}").id for n in
                                                             ("shoulder_pitch_joint", "shoulder_roll_joint", "shoulder_yaw_joint",
                                                              "elbow_joint", "wrist_roll_joint", "wrist_pitch_joint",
                                                              "wrist_yaw_joint")], 0],
                               m.jnt_range[[sim.model.joint(f"right_{n}").id for n in
                                            ("shoulder_pitch_joint", "shoulder_roll_joint", "shoulder_yaw_joint", "elbow_joint",
                                             "wrist_roll_joint", "wrist_pitch_joint", "wrist_yaw_joint")], 1])
    q = q0.copy()
    q[RIGHT] = d.qpos[qadr]
    return q


def _gravity(sim: G1Sim, q: np.ndarray) -> np.ndarray:
    d = mujoco.MjData(sim.model)
    d.qpos[:] = sim.data.qpos
    d.qpos[sim._arm_qadr] = q
    mujoco.mj_forward(sim.model, d)
    return d.qfrc_bias[sim._arm_dadr].copy()


def _command(sim: G1Sim, q: np.ndarray, grip_right: float, effort: float = 2.0) -> MotorCommand:
    return MotorCommand(q_des=q, dq_des=np.zeros(14), kp=DEFAULT_HOLD_KP, kd=DEFAULT_HOLD_KD, tau_ff=_gravity(sim, q),
                        gripper_q_des=np.array([0.0, grip_right]), gripper_effort_max=np.array([2.0, effort]), seq=0)


def _move(sim: G1Sim, q_from: np.ndarray, q_to: np.ndarray, grip_right: float, periods: int, *, effort: float = 2.0) -> None:
    for k in range(1, periods + 1):
        q = q_from + (q_to - q_from) * min(1.0, k / (0.8 * periods))
        sim.write_command(_command(sim, q, grip_right, effort))
        sim.advance()


# Grasp orientation of the right hand: pointing forward (+x), pitched 0.5 rad down, jaws level.
_PITCH = 0.5
GRASP_MAT = np.array([[np.cos(_PITCH), 0.0, np.sin(_PITCH)], [0.0, 1.0, 0.0], [-np.sin(_PITCH), 0.0, np.cos(_PITCH)]])


def _approach(sim: G1Sim, obj: str, dz: float = 0.0) -> np.ndarray:
    """Bring the right gripper, opened 0.4 rad wider than ``obj``, around it along the hand axis; return the arm pose."""
    q = np.array(sim.variation.arm_q_start)
    p_obj = sim.object_position(obj) + np.array([0.0, 0.0, dz])
    open_q = max(0.0, gripper_angle_for_width(CATALOGUE[obj].nominal_width_m) - 0.4)
    p_pre = p_obj - 0.10 * GRASP_MAT[:, 0] + np.array([0.0, 0.0, 0.04])
    p_high = p_pre + np.array([0.0, 0.0, 0.10])  # come from above: tall objects stay clear of the jaws
    q = _line(sim, q, sim.tcp_position(Arm.RIGHT), p_high, grip_right=open_q, periods=50)
    q = _line(sim, q, p_high, p_pre, grip_right=open_q, periods=40)
    return _line(sim, q, p_pre, p_obj, grip_right=open_q, periods=100)


def _line(sim: G1Sim, q: np.ndarray, p_from: np.ndarray, p_to: np.ndarray, *, grip_right: float, periods: int) -> np.ndarray:
    """Move the right TCP along a straight line at GRASP_MAT orientation (IK waypoints, each seeded by the last)."""
    n_way = 10
    for i in range(1, n_way + 1):
        q_next = _ik(sim, q, p_from + (p_to - p_from) * i / n_way, GRASP_MAT)
        _move(sim, q, q_next, grip_right, periods // n_way)
        q = q_next
    return q


def _seed_with_target(scene: str, target: str) -> int:
    return next(s for s in range(100) if sample_variation(scene, s).target == target)


# [rad] squeeze past the contact angle per category (the gripper database's job; these are test values).
_SQUEEZE = {"fragile": 0.05, "rigid": 0.15, "soft": 0.1, "deformable": 0.2}
# [m] grasp height offset from the object centre: the low egg a bit above its equator (the jaw tips
# clear the table), the tall bottle a bit below its centre (it tips less).
_DZ = {"egg": 0.014, "sauce_bottle": -0.03}


@pytest.mark.parametrize(("scene", "target"), [("grasp_rigid", "cup"), ("grasp_rigid", "sauce_bottle"),
                                               ("grasp_soft", "tomato"), ("grasp_soft", "banana"),
                                               ("grasp_deformable", "sponge"), ("grasp_deformable", "massage_ball")])
def test_grasp_lift_10cm_and_hold(scene: str, target: str) -> None:
    sim = G1Sim(scene, _seed_with_target(scene, target))
    z0 = sim.object_position(target)[2]
    q_at = _approach(sim, target, dz=_DZ.get(target, 0.0))
    close = gripper_angle_for_width(CATALOGUE[target].nominal_width_m) + _SQUEEZE[CATALOGUE[target].category]
    _move(sim, q_at, q_at, close, 25)
    assert sim.data.qpos[sim._grip_qadr[Arm.RIGHT]] < GRIPPER_Q_MAX - 0.2, "the jaws must stop on the object"
    p_tcp = sim.tcp_position(Arm.RIGHT)
    q_up = _line(sim, q_at, p_tcp, p_tcp + np.array([0.0, 0.0, 0.11]), grip_right=close, periods=60)
    _move(sim, q_up, q_up, close, 50)  # hold 1 s
    assert sim.object_position(target)[2] - z0 > 0.09
    assert sim.holding().get(Arm.RIGHT) == target
    gt = sim.ground_truth()
    assert gt.object_lifted and not gt.egg_broken
    assert json.loads(gt.scene_description)["hands"]["right"] == target


def _squeeze_egg(grip_q: float) -> G1Sim:
    sim = G1Sim("grasp_fragile", 0)
    q_at = _approach(sim, "egg", dz=_DZ["egg"])
    _move(sim, q_at, q_at, grip_q, 40)
    return sim


def test_egg_breaks_under_hard_squeeze() -> None:
    sim = _squeeze_egg(GRIPPER_Q_MAX)
    assert sim.egg_broken and sim.egg_peak_force > EGG_BREAK_FORCE_N
    assert sim.ground_truth().egg_broken


def test_egg_survives_fragile_setting_and_lifts() -> None:
    fragile = gripper_angle_for_width(CATALOGUE["egg"].nominal_width_m) + 0.05
    sim = _squeeze_egg(fragile)
    assert not sim.egg_broken, f"peak {sim.egg_peak_force:.1f} N"
    assert sim.egg_peak_force > 0.5, "the jaws must actually touch the egg"
    q_at = np.array(sim.command.q_des)
    p_tcp = sim.tcp_position(Arm.RIGHT)
    z0 = sim.object_position("egg")[2]
    q_up = _line(sim, q_at, p_tcp, p_tcp + np.array([0.0, 0.0, 0.11]), grip_right=fragile, periods=60)
    _move(sim, q_up, q_up, fragile, 25)
    assert sim.object_position("egg")[2] - z0 > 0.09
    assert not sim.egg_broken
    assert sim.ground_truth().object_lifted


def test_start_held_objects_are_released_when_the_gripper_opens() -> None:
    sim = G1Sim("dual_placement", 0)
    assert sim.holding() == {Arm.LEFT: "sauce_bottle", Arm.RIGHT: "egg"}
    q = np.array(sim.variation.arm_q_start)
    z0 = {n: sim.object_position(n)[2] for n in ("sauce_bottle", "egg")}
    cmd = _command(sim, q, 0.0)
    sim.write_command(MotorCommand(q_des=cmd.q_des, dq_des=cmd.dq_des, kp=cmd.kp, kd=cmd.kd, tau_ff=cmd.tau_ff,
                                   gripper_q_des=np.zeros(2), gripper_effort_max=np.full(2, 2.0), seq=1))
    for _ in range(50):
        sim.advance()
    assert sim.holding() == {}
    assert all(sim.object_position(n)[2] < z0[n] - 0.05 for n in z0), "released objects fall"


def test_pressing_the_held_ball_shows_in_the_ground_truth() -> None:
    sim = G1Sim("apply_pressure", 0)
    q = np.array(sim.variation.arm_q_start)
    cushion = sim.object_position("cushion")
    ball = sim.object_position("massage_ball")
    hold_q = sim.command.gripper_q_des[Arm.RIGHT]
    target = np.array([cushion[0], cushion[1], cushion[2] + 0.02 + 0.035 - 0.01]) + (sim.tcp_position(Arm.RIGHT) - ball)
    mat = sim.data.site_xmat[sim.model.site(TCP_SITE[Arm.RIGHT]).id].reshape(3, 3).copy()
    for i in range(1, 11):  # straight down onto the cushion, 1 cm past contact
        q_next = _ik(sim, q, sim.tcp_position(Arm.RIGHT) + (target - sim.tcp_position(Arm.RIGHT)) * i / 10, mat)
        _move(sim, q, q_next, hold_q, 6)
        q = q_next
    _move(sim, q, q, hold_q, 25)
    gt = sim.ground_truth()
    press = next(c for c in gt.contacts if {c.body_a, c.body_b} == {"massage_ball", "cushion"})
    assert press.normal_force > 1.0
    assert gt.hand_contact_force[Arm.RIGHT] > 1.0 and gt.hand_contact_force[Arm.LEFT] == 0.0
