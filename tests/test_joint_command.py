"""The one joint-command value type: shapes enforced on construction, values judged by ``unfit_reason``
(the sim refuses an unfit command; the sanitiser of both bridges refuses non-finite ones)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from g1_description.command_checks import first_non_finite_field
from g1_description.joint_command import JointCommand, JointCommandError
from lcm_types import joint_command_t


def _msg() -> joint_command_t:
    c = joint_command_t()
    c.seq = 3
    c.q_des, c.dq_des, c.kp, c.kd, c.tau_ff = [0.1] * 14, [0.0] * 14, [60.0] * 14, [1.5] * 14, [0.0] * 14
    c.gripper_q_des, c.gripper_effort_max = [0.0, 1.0], [1.0, 1.0]
    return c


def test_valid_command_parses_read_only() -> None:
    cmd = JointCommand.from_lcm(_msg())
    assert cmd.seq == 3 and cmd.q_des.shape == (14,) and cmd.unfit_reason() == ""
    with pytest.raises(ValueError):
        cmd.q_des[0] = 1.0


@pytest.mark.parametrize(("field", "value"), [("q_des", [math.nan] * 14), ("kp", [-1.0] * 14),
                                              ("gripper_effort_max", [-1.0, 0.0]), ("tau_ff", [math.inf] * 14)])
def test_unfit_command_names_the_field(field: str, value: list[float]) -> None:
    msg = _msg()
    setattr(msg, field, value)
    assert field in JointCommand.from_lcm(msg).unfit_reason()


def test_wrong_size_is_refused() -> None:
    with pytest.raises(JointCommandError, match="shape"):
        JointCommand(q_des=np.zeros(7), dq_des=np.zeros(14), kp=np.zeros(14), kd=np.zeros(14), tau_ff=np.zeros(14),
                     gripper_q_des=np.zeros(2), gripper_effort_max=np.zeros(2))


def test_hold_and_held_keep_targets_with_zero_velocity() -> None:
    q = np.full(14, 0.2)
    hold = JointCommand.hold(q, np.full(14, 80.0), np.full(14, 3.0), np.zeros(2), np.ones(2), tau_ff=np.full(14, 0.5))
    assert hold.seq == -1 and np.all(hold.dq_des == 0.0) and np.all(hold.tau_ff == 0.5)
    moving = JointCommand.from_lcm(_msg())
    held = moving.held()
    assert np.array_equal(held.q_des, moving.q_des) and np.all(held.dq_des == 0.0) and held.seq == moving.seq


@pytest.mark.parametrize("field", ["q_des", "dq_des", "kp", "kd", "tau_ff", "gripper_q_des", "gripper_effort_max"])
def test_all_finite_and_the_sanitisers_first_non_finite_value_agree_with_an_elementwise_check(field: str) -> None:
    """The one-sum-per-field shortcut: a NaN or an infinity anywhere is found (and named by the
    sanitiser), finite values whose sum overflows are still finite."""
    for value in (math.nan, math.inf, -math.inf, 1e308):
        msg = _msg()
        arr = list(getattr(msg, field))
        arr[-1] = value
        if value == 1e308:
            arr[0] = 1e308  # finite, but the sum overflows to inf
        setattr(msg, field, arr)
        cmd = JointCommand.from_lcm(msg)
        finite = math.isfinite(value)
        assert cmd.all_finite() is finite
        reason = first_non_finite_field(cmd)
        assert (reason == "") is finite
        if not finite:
            assert reason.startswith(f"{field}[{len(arr) - 1}]")
            assert cmd.unfit_reason().startswith(f"JointCommand.{field}: non-finite")
    assert JointCommand.from_lcm(_msg()).all_finite() and first_non_finite_field(JointCommand.from_lcm(_msg())) == ""
