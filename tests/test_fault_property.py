"""Property test: over random inputs (holds, resumes, restarts, bad and forged messages) every command
stays inside the joint limits and moves at most one slew step per tick.

Seeded random (``hypothesis`` is not a dependency of this project): each seed is one reproducible
random walk through the controller's input space; a failure names the seed and tick.
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from g1_description import GRIPPER_Q_MAX
from lcm_types.joints import Arm
from rt_controller.config import ControllerConfig
from rt_controller.controller import Controller, TickInputs
from rt_controller.fake_robot import FakeRobot
from rt_controller.model import ArmModel
from rt_controller.testing import arm_gains, gain_set, task_command
from rt_controller.trajectories import TRAJECTORIES

TOP = (1 << 63) - 1


@pytest.fixture(scope="module")
def model() -> ArmModel:
    return ArmModel()


def _random_gains(rng: random.Random, seq: int):
    arms = [arm_gains(Arm.RIGHT, [rng.uniform(0.0, 25.0) for _ in range(3)], [rng.uniform(0.0, 12.0) for _ in range(3)],
                      gripper_close=rng.uniform(0.0, 1.3), gripper_effort=rng.choice([0.0, 0.2, 0.6, 3.0]))]
    if rng.random() < 0.3:
        arms.append(arm_gains(Arm.LEFT))
    g = gain_set(seq, arms, trajectory=rng.choice(sorted(TRAJECTORIES)), out_of_distribution=rng.random() < 0.1)
    if rng.random() < 0.05:
        g.seq, g.utime = TOP, TOP
    return g


@pytest.mark.fault_class("property")
@pytest.mark.parametrize("seed", range(6))
def test_commands_stay_within_limits_and_slew_over_random_inputs(model: ArmModel, seed: int) -> None:
    rng = random.Random(seed)
    c = Controller(ControllerConfig(), model)
    robot = FakeRobot(tracking=rng.uniform(0.3, 1.0))
    gain_seq, task_seq = 1, 1
    prev_q: np.ndarray | None = None
    restarts = 0
    for tick in range(1500):
        r = rng.random()
        states: list[bytes] = []
        if r < 0.003:  # the robot side restarts: seq from 0, pose moved
            q = robot.q + rng.uniform(-0.3, 0.3)
            robot = FakeRobot(q0=np.clip(q, c.q_lo, c.q_hi), tracking=robot.tracking)
        if r < 0.85 or rng.random() < 0.2:  # else: a gap (stale holds)
            msg = robot.state()
            kind = rng.random()
            if kind < 0.02:
                msg.q = [float("nan")] * 14
            elif kind < 0.04:
                msg.fault, msg.fault_reason = True, "random fault"
            elif kind < 0.05:
                msg.seq = TOP
            states.append(msg.encode())
        if rng.random() < 0.03:
            states.append(bytes(rng.randbytes(rng.randint(0, 300))))
        gains = []
        if rng.random() < 0.02:
            gains.append(_random_gains(rng, gain_seq).encode())
            gain_seq += 1
        tasks = []
        if rng.random() < 0.02:
            cmd = task_command(task_seq if rng.random() < 0.9 else rng.randint(0, task_seq),
                               rng.choice(sorted(TRAJECTORIES)), start=rng.random() < 0.7)
            tasks.append(cmd.encode())
            task_seq += 1
        before = c.robot_restarts
        out = c.step(tick, TickInputs(states=states, gain_sets=gains, task_commands=tasks))
        if out.command is None:
            continue
        robot.apply(out.command)
        q = np.asarray(out.command.q_des)
        grip = np.asarray(out.command.gripper_q_des)
        where = f"seed {seed} tick {tick}"
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(out.command.tau_ff)), where
        assert np.all(q >= c.q_lo - 1e-12) and np.all(q <= c.q_hi + 1e-12), where
        assert np.all(grip >= 0.0) and np.all(grip <= GRIPPER_Q_MAX), where
        if c.robot_restarts != before:  # re-seeded from the new pose: the slew limit applies from there
            restarts += 1
            meas = np.clip(np.asarray(c.state.q), c.q_lo, c.q_hi)
            assert np.abs(q - meas).max() <= c.slew_step + 1e-9, where
        elif prev_q is not None:
            assert np.abs(q - prev_q).max() <= c.slew_step + 1e-9, where
        prev_q = q
    assert c.fault_count > 0 and c.rejected_count > 0  # the walk did exercise holds and rejections
