"""Commands are validated once at the edge: bad ones are refused (and the node ignores them)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lcm_types import joint_command_t
from sim_bridge.command import MotorCommand
from sim_bridge.errors import SimBridgeError


def _msg() -> joint_command_t:
    c = joint_command_t()
    c.seq = 3
    c.q_des, c.dq_des, c.kp, c.kd, c.tau_ff = [0.1] * 14, [0.0] * 14, [60.0] * 14, [1.5] * 14, [0.0] * 14
    c.gripper_q_des, c.gripper_effort_max = [0.0, 1.0], [1.0, 1.0]
    return c


def test_valid_command_parses_read_only() -> None:
    cmd = MotorCommand.from_lcm(_msg())
    assert cmd.seq == 3 and cmd.q_des.shape == (14,)
    with pytest.raises(ValueError):
        cmd.q_des[0] = 1.0


@pytest.mark.parametrize(("field", "value"), [("q_des", [math.nan] * 14), ("kp", [-1.0] * 14),
                                              ("gripper_effort_max", [-1.0, 0.0]), ("tau_ff", [math.inf] * 14)])
def test_bad_command_is_refused(field: str, value: list[float]) -> None:
    msg = _msg()
    setattr(msg, field, value)
    with pytest.raises(SimBridgeError, match=field):
        MotorCommand.from_lcm(msg)


def test_wrong_size_is_refused() -> None:
    with pytest.raises(SimBridgeError, match="shape"):
        MotorCommand(q_des=np.zeros(7), dq_des=np.zeros(14), kp=np.zeros(14), kd=np.zeros(14), tau_ff=np.zeros(14),
                     gripper_q_des=np.zeros(2), gripper_effort_max=np.zeros(2))
