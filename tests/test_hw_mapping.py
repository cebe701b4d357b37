"""LCM <-> unitree_hg translation with the real SDK types and the SDK's CRC."""

from __future__ import annotations

import numpy as np
import pytest

from g1_description.joint_command import JointCommand
from hw_bridge.command_mapping import arm_sdk_lowcmd
from hw_bridge.emulated_g1.arm_sdk_blend import targets_from_lowcmd, untouched_motor_fields, waist_fields
from hw_bridge.g1_motors import ARM_MOTORS, WEIGHT_MOTOR
from hw_bridge.sdk import crc_of, new_lowstate
from hw_bridge.state_mapping import GripperReading, arm_reading, lowstate_crc_ok, robot_state_message
from hw_bridge.waist_hold import WaistHold
from lcm_types import robot_state_t
from lcm_types.codec import decode, encode
from lcm_types.joints import UNITREE_ARM_MOTOR_OFFSET


def _cmd() -> JointCommand:
    i = np.arange(14, dtype=float)
    return JointCommand(q_des=0.01 * i, dq_des=0.001 * i, kp=40.0 + i, kd=1.0 + 0.1 * i, tau_ff=0.05 * i,
                      gripper_q_des=np.zeros(2), gripper_effort_max=np.ones(2), seq=7)


def test_arm_motors_are_15_to_28_and_weight_is_29() -> None:
    assert ARM_MOTORS == tuple(range(UNITREE_ARM_MOTOR_OFFSET, UNITREE_ARM_MOTOR_OFFSET + 14)) == tuple(range(15, 29))
    assert WEIGHT_MOTOR == 29


def test_lowcmd_carries_the_arm_targets_the_weight_and_a_valid_sdk_crc() -> None:
    cmd = _cmd()
    msg = arm_sdk_lowcmd(cmd, 0.37, mode_machine=5)
    assert msg.crc == crc_of(msg) and msg.crc != 0
    targets, weight = targets_from_lowcmd(msg)
    assert abs(weight - 0.37) < 1e-6
    for name, got in (("q_des", targets.q), ("dq_des", targets.dq), ("kp", targets.kp), ("kd", targets.kd),
                      ("tau_ff", targets.tau)):
        assert np.allclose(got, getattr(cmd, name), atol=1e-6), name
    assert msg.mode_machine == 5
    assert untouched_motor_fields(msg) == []  # legs 0-11 and 30-34 all zero
    assert all(not any(w) for w in waist_fields(msg))  # no waist hold given: zeros there too


def test_waist_hold_fills_the_waist_motors_only() -> None:
    msg = arm_sdk_lowcmd(_cmd(), 1.0, 5, WaistHold(q=np.array([0.1, -0.2, 0.05]), kp=60.0, kd=1.5))
    assert [w[1] for w in waist_fields(msg)] == pytest.approx([0.1, -0.2, 0.05])
    assert all(w[2] == 0 and w[3] == 0 and w[4] == 60.0 for w in waist_fields(msg))
    assert untouched_motor_fields(msg) == [] and msg.crc == crc_of(msg)


def test_crc_changes_with_any_field() -> None:
    a = arm_sdk_lowcmd(_cmd(), 0.5, 5)
    b = arm_sdk_lowcmd(_cmd(), 0.5 + 1e-3, 5)
    assert a.crc != b.crc
    b.motor_cmd[WEIGHT_MOTOR].q = a.motor_cmd[WEIGHT_MOTOR].q
    assert crc_of(b) == a.crc  # CRC is a function of the content only


def test_weight_is_clipped_as_a_last_guard() -> None:
    assert arm_sdk_lowcmd(_cmd(), 3.0, 0).motor_cmd[WEIGHT_MOTOR].q == 1.0
    assert arm_sdk_lowcmd(_cmd(), -1.0, 0).motor_cmd[WEIGHT_MOTOR].q == 0.0


def _lowstate(fault_motor: int | None = None) -> object:
    low = new_lowstate()
    low.tick = 1234
    low.mode_machine = 5
    for i, m in enumerate(ARM_MOTORS):
        low.motor_state[m].q = 0.1 * i
        low.motor_state[m].dq = -0.01 * i
        low.motor_state[m].tau_est = 0.5 * i
    low.motor_state[3].q = 9.0  # a leg motor: never read into the arm state
    if fault_motor is not None:
        low.motor_state[fault_motor].motorstate = 0x4
    low.crc = crc_of(low)
    return low


def test_lowstate_to_robot_state_roundtrips_through_the_contract() -> None:
    low = _lowstate()
    assert lowstate_crc_ok(low)
    reading = arm_reading(low)
    assert reading.fault_reason == "" and reading.tick == 1234
    msg = robot_state_message(reading, GripperReading.zeros(), utime=reading.tick * 1000, seq=4, command_seq=3,
                              source=robot_state_t.SOURCE_HARDWARE)
    back = decode("G1_STATE", encode("G1_STATE", msg))
    assert np.allclose(back.q, 0.1 * np.arange(14), atol=1e-6) and np.allclose(back.tau_est, 0.5 * np.arange(14), atol=1e-5)
    assert back.utime == 1234000 and back.seq == 4 and back.command_seq == 3 and not back.fault


def test_motor_fault_and_bad_crc_are_detected() -> None:
    low = _lowstate(fault_motor=18)
    reading = arm_reading(low)
    assert "left_elbow_joint" in reading.fault_reason and "0x4" in reading.fault_reason
    msg = robot_state_message(reading, GripperReading.zeros(), utime=0, seq=0, command_seq=-1, source=1)
    assert msg.fault and "left_elbow_joint" in msg.fault_reason
    assert arm_reading(low, fault_mask=0x1).fault_reason == ""  # mask selects the bits that count
    low.motor_state[15].q = 1.0  # changed after the CRC was computed
    assert not lowstate_crc_ok(low)
