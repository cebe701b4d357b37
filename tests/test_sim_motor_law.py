"""The motor law as a pure function, and the torques the simulator really applies every physics step."""

from __future__ import annotations

import numpy as np
import pytest

from g1_description.joint_command import JointCommand
from g1_description.motor_law import gripper_target, gripper_torque, motor_torque, slew
from lcm_types.joints import ArmJoint
from sim_bridge.errors import SimBridgeError
from sim_bridge.sim import G1Sim


def test_motor_law_formula_and_clipping() -> None:
    q, dq = np.array([0.1, -0.2]), np.array([0.5, 0.0])
    tau = motor_torque(q, dq, np.array([0.3, 0.0]), np.zeros(2), np.array([10.0, 100.0]), np.array([2.0, 0.0]),
                       np.array([0.5, 0.0]), np.array([25.0, 5.0]))
    np.testing.assert_allclose(tau, [0.5 + 10 * 0.2 + 2 * -0.5, 5.0])
    tau_g = gripper_torque(np.zeros(2), np.zeros(2), np.array([1.0, -1.0]), np.array([0.5, 9.0]), 20.0, 0.3, 2.0)
    assert tau_g.tolist() == [0.5, -2.0]


def test_motor_law_is_np_clip_of_the_formula_bit_for_bit() -> None:
    """The laws clip with np.clip's ufunc directly: the same values as np.clip, bit for bit, at and
    beyond the limits, for signed zeros and NaN."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        q, dq, q_des, dq_des = (rng.normal(0, 2, 14) for _ in range(4))
        kp, kd, tau_ff, lim = rng.uniform(0, 300, 14), rng.uniform(0, 5, 14), rng.normal(0, 20, 14), rng.uniform(1, 50, 14)
        q[:2], tau_ff[2], kp[3] = np.nan, -0.0, 0.0
        want = np.clip(tau_ff + kp * (q_des - q) + kd * (dq_des - dq), -lim, lim)
        assert motor_torque(q, dq, q_des, dq_des, kp, kd, tau_ff, lim).tobytes() == want.tobytes()
        sp, target, step = rng.normal(0, 1, 2), rng.normal(0, 1, 2), float(rng.uniform(0, 0.1))
        assert slew(sp, target, step).tobytes() == (sp + np.clip(target - sp, -step, step)).tobytes()
        jaws = np.array([rng.uniform(-1, 2), np.nan, -0.0, 0.0, 5.0])
        assert gripper_target(jaws, 1.2).tobytes() == np.clip(jaws, 0.0, 1.2).tobytes()
        effort = rng.uniform(-1, 10, 2)
        lim_g = np.clip(effort, 0.0, 4.0)
        want_g = np.clip(30.0 * (target - sp) - 0.4 * dq[:2], -lim_g, lim_g)
        assert gripper_torque(sp, dq[:2], target, effort, 30.0, 0.4, 4.0).tobytes() == want_g.tobytes()


def test_sim_applies_the_motor_law_every_physics_step() -> None:
    sim = G1Sim("grasp_rigid", 1)
    rng = np.random.default_rng(0)
    cmd = JointCommand(q_des=np.array(sim.variation.arm_q_start) + rng.uniform(-0.3, 0.3, 14), dq_des=rng.uniform(-1, 1, 14),
                       kp=rng.uniform(20, 200, 14), kd=rng.uniform(0.5, 3, 14), tau_ff=rng.uniform(-2, 2, 14),
                       gripper_q_des=np.array([0.5, 0.2]), gripper_effort_max=np.array([1.0, 1.0]), seq=7)
    sim.write_command(cmd)
    limit = np.array([sim.model.actuator(j.name).ctrlrange[1] for j in ArmJoint])
    clipped = 0
    for _ in range(25):
        q = sim.data.qpos[sim._arm_qadr].copy()
        dq = sim.data.qvel[sim._arm_dadr].copy()
        expected = motor_torque(q, dq, cmd.q_des, cmd.dq_des, cmd.kp, cmd.kd, cmd.tau_ff, limit)
        sim.physics_step()
        np.testing.assert_array_equal(sim.data.qfrc_actuator[sim._arm_dadr], expected)
        clipped += int(np.any(np.abs(expected) == limit))
    assert clipped > 0, "the test command must exercise the clipping"
    assert sim.read_state().command_seq == 7


def test_before_first_command_holds_start_pose() -> None:
    sim = G1Sim("follow_surface", 2)
    assert sim.read_state().command_seq == -1
    for _ in range(50):
        sim.advance()
    q = np.array(sim.read_state().q)
    assert np.abs(q - sim.variation.arm_q_start).max() < 0.03


def test_sim_refuses_a_command_the_motor_law_may_not_be_given() -> None:
    sim = G1Sim("grasp_rigid", 1)
    before = sim.command
    bad = JointCommand.hold(np.array(sim.variation.arm_q_start), np.full(14, -1.0), np.full(14, 1.0), np.zeros(2), np.ones(2))
    with pytest.raises(SimBridgeError, match="kp"):
        sim.write_command(bad)
    assert sim.command is before
