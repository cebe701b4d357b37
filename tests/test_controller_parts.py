"""The controller's parts on their own: the explicit run mode, pure reference sampling, the input stage."""

from __future__ import annotations

import numpy as np
import pytest

from lcm_types.joints import Arm
from rt_controller.config import ControllerConfig
from rt_controller.controller import Controller, TickInputs
from rt_controller.fake_robot import FakeRobot
from rt_controller.input_stage import InputStage, OutOfDistribution
from rt_controller.model import ArmModel
from rt_controller.task_runner import RunMode, TaskRunner
from rt_controller.telemetry import EventLog
from rt_controller.testing import arm_gains, gain_set, task_command
from rt_controller.trajectories import TRAJECTORIES


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel()


def test_the_mode_walks_unseeded_idle_running_holding_idle(model: ArmModel) -> None:
    c, robot = Controller(ControllerConfig(), model), FakeRobot()
    c.step(0, TickInputs())
    assert c.mode is RunMode.UNSEEDED  # no state yet
    c.step(1, TickInputs(states=[robot.state().encode()]))
    assert c.mode is RunMode.IDLE
    gs = gain_set(1, [arm_gains(Arm.RIGHT)])
    c.step(2, TickInputs(states=[robot.state().encode()], gain_sets=[gs.encode()]))
    c.step(3, TickInputs(states=[robot.state().encode()], task_commands=[task_command(1).encode()]))
    assert c.mode is RunMode.RUNNING and c.task is not None
    bad = robot.state()
    bad.fault, bad.fault_reason = True, "test"
    c.step(4, TickInputs(states=[bad.encode()]))
    assert c.mode is RunMode.HOLDING and c.task is None  # the task was aborted
    c.step(5, TickInputs(states=[robot.state().encode()]))
    assert c.mode is RunMode.IDLE  # re-seeded once the cause cleared


def test_sampling_the_reference_changes_nothing() -> None:
    runner = TaskRunner(ControllerConfig())
    runner.seed(np.array([[0.3, 0.2, 1.0], [0.3, -0.2, 1.0]]), np.tile(np.eye(3), (2, 1, 1)))
    runner.start(0, TRAJECTORIES["follow_surface"], hand_start=runner.x_hold, gripper_start=np.zeros(2),
                 active=None)
    a = runner.sample(40, np.zeros(2))
    b = runner.sample(40, np.zeros(2))
    np.testing.assert_array_equal(a.x, b.x)
    assert runner.segment_index == -1 and runner.mode is RunMode.RUNNING  # only advance() moves it on
    first = runner.advance(runner.sample(0, np.zeros(2)))
    assert first.segment_ended and not first.finished and runner.segment_index == 0
    end = runner.advance(runner.sample(10**6, np.zeros(2)))
    assert end.finished and runner.mode is RunMode.IDLE and runner.task is None
    assert runner.sample(0, np.zeros(2)).x is runner.x_hold  # idle: the reference rests at the task's end pose


def test_the_input_stage_types_gain_sets_and_reports_refusals() -> None:
    log = EventLog(0.02)
    stage = InputStage(ControllerConfig(), log)
    ok, ood = gain_set(5, [arm_gains(Arm.RIGHT)]), gain_set(6, [arm_gains(Arm.RIGHT)], out_of_distribution=True)
    old = gain_set(4, [arm_gains(Arm.RIGHT)])
    out = stage.gain_sets(0, [ok.encode(), ood.encode(), old.encode(), b"garbage"])
    assert [type(x).__name__ for x in out] == ["GainSet", "OutOfDistribution"]
    assert isinstance(out[1], OutOfDistribution) and out[1].seq == 6
    assert log.gain_rx == 4 and log.rejected_count == 3  # the OOD report, the old seq, the garbage
    assert "gain set rejected" in log.last_rejection_reason
