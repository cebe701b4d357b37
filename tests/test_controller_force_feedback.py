"""Force feedback and force limits in the controller (rt_controller.force_feedback + Controller).

The fake robot tracks perfectly; a "push" is made by reporting the motor torques that would hold
the arm against a force F at the right hand, tau_est = tau_ff − Jᵀ F, so the controller's
estimator sees F while the robot does not move. The fake robot has no friction and its tau_est
carries no inertial torque, so the estimator runs without friction correction here and the
checks leave a few N for the accelerations of the trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest

from launcher.sim_episode import run_task_episode
from lcm_types import controller_status_t
from lcm_types.joints import Arm
from rt_controller.config import ControllerConfig
from rt_controller.controller import Controller, TickInputs, TickOutput
from rt_controller.errors import ConfigError
from rt_controller.fake_robot import FakeRobot
from rt_controller.force_feedback import deadband, force_limit_step, model_input
from rt_controller.model import ArmModel
from rt_controller.testing import arm_gains, gain_set, task_command

MODE = controller_status_t


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel()


class PushRig:
    """Controller + fake robot whose tau_est carries a push F [N] on the right hand."""

    def __init__(self, model: ArmModel, cfg: ControllerConfig) -> None:
        cfg = cfg.replace(wrench_friction_nm=0.0)  # the fake robot has no friction
        self.model, self.c, self.robot, self.tick = model, Controller(cfg, model), FakeRobot(), 0
        self.push = np.zeros(3)

    def step(self, **kw: list[bytes]) -> TickOutput:
        st = self.robot.state()
        _, _, jac = self.model.jacobians(np.asarray(st.q))
        tau = np.asarray(st.tau_est)
        tau[7:] -= jac[Arm.RIGHT, :3, :].T @ self.push
        st.tau_est = tau.tolist()
        out = self.c.step(self.tick, TickInputs(states=[st.encode()], **kw))
        self.tick += 1
        if out.command is not None:
            self.robot.apply(out.command)
        return out

    def start(self, f_max: float = 0.0) -> None:
        self.step()
        self.step(gain_sets=[gain_set(1, [arm_gains(Arm.RIGHT, (3, 3, 3), (2, 2, 2), F_max_N=f_max)],
                                      trajectory="follow_surface").encode()])
        self.step(task_commands=[task_command(1, "follow_surface").encode()])


def _x_cmd_after(model: ArmModel, mode: str, push: np.ndarray, ticks: int = 60, after: int = 0,
                 **cfg: float) -> tuple[np.ndarray, list[TickOutput]]:
    """Start follow_surface, run ``after`` ticks unpushed, then ``ticks`` with ``push`` on the right hand."""
    rig = PushRig(model, ControllerConfig(impedance_mode=mode, **cfg))
    rig.start()
    for _ in range(after):
        rig.step()
    rig.push = push
    outs = [rig.step() for _ in range(ticks)]
    return np.asarray(outs[-1].status.arms[Arm.RIGHT].x_cmd), outs


# ------------------------------------------------------------------------------ pure functions
def test_deadband_is_radial_and_continuous() -> None:
    F = np.array([[0.0, 0.0, 2.0], [0.0, 3.0, 4.0]])
    out = deadband(F, 3.0)
    np.testing.assert_allclose(out[0], 0.0)
    np.testing.assert_allclose(out[1], F[1] * (1 - 3.0 / 5.0))  # same direction, magnitude |F| - band


def test_model_input_turns_force_into_acceleration() -> None:
    a = model_input(np.zeros((1, 3)), np.array([[0.0, 0.0, 10.0]]), np.ones(3), 100.0)
    np.testing.assert_allclose(a, [[0.0, 0.0, -0.1]])  # e_c = x_ref - x_cmd decreases: x_cmd goes up


def test_force_limit_backs_off_along_the_force_then_returns() -> None:
    off = np.zeros((1, 3))
    F_max = np.array([10.0])
    off, lim = force_limit_step(off, np.array([[0.0, 0.0, 12.0]]), F_max, step=0.001)
    assert lim[0] and np.allclose(off, [[0.0, 0.0, 0.001]])  # along F (away from what pushes)
    off2, lim2 = force_limit_step(off, np.array([[0.0, 0.0, 9.5]]), F_max, step=0.001)
    assert not lim2[0] and np.allclose(off2, off)  # between 0.9 F_max and F_max: stays
    off3, _ = force_limit_step(off, np.array([[0.0, 0.0, 5.0]]), F_max, step=0.0004)
    np.testing.assert_allclose(off3, [[0.0, 0.0, 0.0006]])  # well below: returns toward 0


# ------------------------------------------------------------------------------------- modes
def test_unknown_impedance_mode_is_rejected() -> None:
    with pytest.raises(ConfigError, match="impedance_mode"):
        ControllerConfig(impedance_mode="admittance")


def test_force_mode_yields_to_a_push_and_paper_mode_does_not(model: ArmModel) -> None:
    push = np.array([0.0, 0.0, 15.0])  # [N] up, below the default limit
    base_force, _ = _x_cmd_after(model, "force", np.zeros(3))
    pushed_force, outs = _x_cmd_after(model, "force", push)
    base_paper, _ = _x_cmd_after(model, "paper", np.zeros(3))
    pushed_paper, outs_p = _x_cmd_after(model, "paper", push)
    # The estimate sees the push in both modes (published as F_ext).
    for o in (outs, outs_p):
        np.testing.assert_allclose(o[-1].status.arms[Arm.RIGHT].F_ext, push, atol=2.0)
    # Paper mode: the command ignores it.
    np.testing.assert_allclose(pushed_paper, base_paper, atol=1e-9)
    # Force mode: the command yields up by about (|F| - dead band) / (force_scale K) = 12 / 300 m,
    # and 1.2 s after the push the model (omega 1.7 rad/s, zeta 0.58) has covered most of it.
    dz = pushed_force[2] - base_force[2]
    assert 0.02 < dz < 0.06
    assert abs(pushed_force[0] - base_force[0]) < 0.01 and abs(pushed_force[1] - base_force[1]) < 0.01
    assert all(o.status.stability_ok for o in outs)


def test_f_virt_is_the_model_spring_damper_force_in_both_modes(model: ArmModel) -> None:
    """F_virt = K e_c + D ė_c of the impedance model (e_c = x_ref − x_cmd), not of the measured error."""
    push = np.array([0.0, 0.0, 15.0])
    # pushed from after the approach's end (3 s), where the force is tared again in free space
    _, outs = _x_cmd_after(model, "force", push, ticks=400, after=160)
    a = outs[-1].status.arms[Arm.RIGHT]
    K, e_c = np.asarray(a.K), np.asarray(a.x_ref) - np.asarray(a.x_cmd)
    # Settled on the push (ω 1.7 rad/s, ζ 0.58: 8 s is many time constants): ė_c ≈ 0, and the
    # spring balances the driving force, K e_c = −(|F| − dead band) / force_scale.
    np.testing.assert_allclose(a.F_virt, K * e_c, atol=2e-3)
    assert a.F_virt[2] == pytest.approx(-(15.0 - 3.0) / 100.0, abs=0.02)
    # Between ticks: F_virt − K e_c = D ė_c, ė_c the model's rate (checked against its finite difference).
    prev, cur = outs[-30].status.arms[Arm.RIGHT], outs[-29].status.arms[Arm.RIGHT]
    de_fd = ((np.asarray(cur.x_ref) - np.asarray(cur.x_cmd)) - (np.asarray(prev.x_ref) - np.asarray(prev.x_cmd))) / 0.02
    np.testing.assert_allclose(np.asarray(cur.F_virt) - K * (np.asarray(cur.x_ref) - np.asarray(cur.x_cmd)),
                               np.asarray(cur.D) * de_fd, atol=2e-3)
    # Paper mode: the model is not driven by the force, and neither is F_virt (bit for bit).
    _, plain = _x_cmd_after(model, "paper", np.zeros(3))
    _, pushed = _x_cmd_after(model, "paper", push)
    assert [o.status.arms[Arm.RIGHT].F_virt for o in plain] == [o.status.arms[Arm.RIGHT].F_virt for o in pushed]


# ------------------------------------------------------------------------------- force limit
def test_force_limit_backs_off_reports_and_holds_when_persistent(model: ArmModel) -> None:
    push = np.array([0.0, 0.0, 25.0])
    base, _ = _x_cmd_after(model, "paper", np.zeros(3), ticks=20)
    rig = PushRig(model, ControllerConfig(impedance_mode="paper", force_hold_s=1.0))
    rig.start(f_max=20.0)
    rig.push = push
    outs = [rig.step() for _ in range(80)]
    running = [o for o in outs if o.status.mode == MODE.MODE_RUNNING]
    limited = [o for o in running if o.status.arms[Arm.RIGHT].force_limited]
    assert limited and limited[0].status.arms[Arm.RIGHT].F_max == 20.0
    # Backing off: x_cmd rises above where the unpushed run had it (along F, away from the contact).
    assert running[18].status.arms[Arm.RIGHT].x_cmd[2] > base[2] + 0.01
    holds = [o for o in outs if o.status.mode == MODE.MODE_HOLD_FAULT]
    assert holds, "a force over the limit for force_hold_s must hold the arm"
    assert "force limit" in holds[0].status.fault_reason and "RIGHT" in holds[0].status.fault_reason
    first_hold = outs.index(holds[0])
    assert 45 <= first_hold <= 55  # 1 s of limit at 50 Hz after the estimate crossed it
    assert rig.c.task is None  # the task was aborted


def test_gain_set_without_a_limit_uses_the_default(model: ArmModel) -> None:
    rig = PushRig(model, ControllerConfig(force_max_default_n=33.0))
    rig.start(f_max=0.0)
    out = rig.step()
    assert out.status.arms[Arm.RIGHT].F_max == 33.0


# ----------------------------------------------------------------------------------- replay
@pytest.mark.physics
def test_force_mode_episode_in_the_sim_is_bit_identical_on_a_second_run() -> None:
    a = run_task_episode("apply_pressure", 1, cfg=ControllerConfig(impedance_mode="force"))
    b = run_task_episode("apply_pressure", 1, cfg=ControllerConfig(impedance_mode="force"))
    assert a.outcome.success
    assert [t.status.encode() for t in a.ticks] == [t.status.encode() for t in b.ticks]
    assert max(abs(t.status.arms[Arm.RIGHT].F_ext[2]) for t in a.ticks if t.status.arms) > 3.0  # it felt the ball


def _log_force_mode_episode(path: str, cfg: ControllerConfig, model: ArmModel, ticks: int = 400) -> None:
    """An in-process force-mode sim episode written as the controller node logs it (start marker,
    inputs, command, status per tick), for :func:`rt_controller.replay.replay_log`."""
    import lcm

    from g1_description.joint_command import JointCommand
    from launcher.sim_episode import database_gain_set
    from lcm_types import channels
    from sim_bridge.sim import G1Sim

    sim = G1Sim("apply_pressure", 2)
    ctrl = Controller(cfg, model)
    gs = database_gain_set("apply_pressure", sim)
    log = lcm.EventLog(path, "w", overwrite=True)
    utime = 0

    def write(channel: str, data: bytes) -> None:
        nonlocal utime
        utime += 1
        log.write_event(utime, channel, data)

    marker = controller_status_t()
    marker.tick, marker.run_id = -1, 7
    write(channels.CONTROLLER_STATUS, marker.encode())
    for k in range(ticks):
        state = sim.read_state()
        state.seq = k
        inputs = TickInputs(states=[state.encode()], gain_sets=[gs.encode()] if k == 0 else [],
                            task_commands=[task_command(1, gs.trajectory, gain_set_seq=gs.seq).encode()] if k == 5 else [])
        for channel, batch in ((channels.G1_STATE, inputs.states), (channels.GAIN_SET, inputs.gain_sets),
                               (channels.TASK_COMMAND, inputs.task_commands)):
            for data in batch:
                write(channel, data)
        out = ctrl.step(k, inputs)
        if out.command is not None:
            write(channels.G1_COMMAND, out.command.encode())
            sim.write_command(JointCommand.from_lcm(out.command))
        out.status.run_id = 7
        write(channels.CONTROLLER_STATUS, out.status.encode())
        sim.advance()
    log.close()


@pytest.mark.physics
def test_a_force_mode_log_replays_bit_identically_and_not_in_paper_mode(model: ArmModel, tmp_path) -> None:
    from rt_controller.replay import replay_log

    path = str(tmp_path / "force.lcmlog")
    cfg = ControllerConfig(impedance_mode="force")
    _log_force_mode_episode(path, cfg, model)
    result = replay_log(path, Controller(cfg, model))
    assert len(result.recorded) == 400
    assert result.identical, f"first mismatch at command {result.first_mismatch}"
    # The mode is part of what is replayed: the same inputs through a paper-mode controller differ
    # once the ball touches the cushion.
    other = replay_log(path, Controller(ControllerConfig(impedance_mode="paper"), model))
    assert not other.identical


def test_switching_the_mode_between_tasks_needs_a_new_controller_and_keeps_the_estimate(model: ArmModel) -> None:
    """The mode is configuration (fixed for a run); the estimate and the force limit run in both modes."""
    push = np.array([0.0, 0.0, 12.0])
    for mode in ("paper", "force"):
        _, outs = _x_cmd_after(model, mode, push)
        st = outs[-1].status.arms[Arm.RIGHT]
        np.testing.assert_allclose(st.F_ext, push, atol=2.0)
        assert st.F_max > 0.0 and not st.force_limited
    with pytest.raises(ConfigError):
        ControllerConfig(impedance_mode="force", force_ref_weight=-1.0)


def test_the_force_is_tared_again_where_a_segment_ends_at_rest_in_free_space(model: ArmModel) -> None:
    """follow_surface's approach (3 s) ends at rest above the surface (Segment.tare): a force that
    appeared during the approach after the START's tare (a posture-dependent estimate bias, say) drives
    the model until then and is taken as zero after it (the model settles back: F_virt → 0)."""
    rig = PushRig(model, ControllerConfig(impedance_mode="force"))
    rig.start()
    for _ in range(50):
        rig.step()
    rig.push = np.array([0.0, 0.0, 10.0])
    outs = [rig.step() for _ in range(220)]  # to 5.4 s after the START
    approach = [o.status.arms[Arm.RIGHT].F_virt[2] for o in outs if o.status.segment == "approach"]
    contact = [o.status.arms[Arm.RIGHT].F_virt[2] for o in outs if o.status.segment == "contact"]
    assert approach[-1] < -0.03  # driven by the push: −(10 − 3 dead band) / 100 when settled
    assert abs(contact[-1]) < 0.01  # tared at the approach's end: no drive left
    assert all(abs(np.asarray(o.status.arms[Arm.RIGHT].F_ext)[2] - 10.0) < 1.0 for o in outs[20:])  # the raw estimate
