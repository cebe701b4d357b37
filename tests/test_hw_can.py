"""Gripper CAN frame layout and the python-can bus wrapper (virtual interface, one process)."""

from __future__ import annotations

import pytest

from hw_bridge.can_frames import STATUS_ENABLED, STATUS_FAULT, GripperFrameLayout, GripperState, GripperTarget
from hw_bridge.errors import ConfigError
from hw_bridge.gripper_bus import GripperBus, GripperCanConfig


def test_command_frame_layout_bytes() -> None:
    layout = GripperFrameLayout()
    data = layout.encode_target(GripperTarget(q_des=0.5, effort_max=1.25, enable=True, counter=7))
    assert data == bytes([0x88, 0x13, 0xE2, 0x04, 0x01, 0x07, 0, 0])  # 5000 LE, 1250 LE, enable, counter
    back = layout.decode_target(data)
    assert back == GripperTarget(q_des=0.5, effort_max=1.25, enable=True, counter=7)


def test_state_frame_roundtrip_and_saturation() -> None:
    layout = GripperFrameLayout()
    s = GripperState(q=1.1, dq=-0.25, effort=-0.75, status=STATUS_ENABLED | STATUS_FAULT, counter=255)
    back = layout.decode_state(layout.encode_state(s))
    assert back.q == pytest.approx(1.1) and back.dq == pytest.approx(-0.25) and back.effort == pytest.approx(-0.75)
    assert back.fault and back.counter == 255
    assert layout.decode_state(layout.encode_state(GripperState(q=99.0, dq=0, effort=0))).q == pytest.approx(3.2767)
    with pytest.raises(ValueError):
        layout.decode_state(b"\x00" * 7)


def test_layout_is_configurable_and_validated() -> None:
    layout = GripperFrameLayout(cmd_ids=(0x10, 0x11), state_ids=(0x20, 0x21), q_scale=1e-3)
    assert layout.decode_target(layout.encode_target(GripperTarget(q_des=0.123, effort_max=0.0))).q_des == pytest.approx(0.123)
    assert layout.gripper_of_state_id(0x21) == 1 and layout.gripper_of_cmd_id(0x20) is None
    with pytest.raises(ConfigError):
        GripperFrameLayout(cmd_ids=(0x201, 0x201))
    with pytest.raises(ConfigError):
        GripperFrameLayout(cmd_ids=(0x800, 0x801))  # beyond 11 bits
    GripperFrameLayout(cmd_ids=(0x800, 0x801), extended_id=True)


def test_gripper_bus_over_python_can_virtual() -> None:
    import can

    cfg = GripperCanConfig(interface="virtual", channel="hvlm_test_grippers")
    bus = GripperBus(cfg)
    peer = can.Bus(interface="virtual", channel="hvlm_test_grippers")
    try:
        bus.send_targets([0.2, 0.9], [1.0, 2.0])
        frames = [peer.recv(timeout=1.0) for _ in range(2)]
        assert [f.arbitration_id for f in frames] == [0x201, 0x202]
        assert cfg.layout.decode_target(bytes(frames[1].data)).q_des == pytest.approx(0.9)
        peer.send(can.Message(arbitration_id=0x282, is_extended_id=False,
                              data=cfg.layout.encode_state(GripperState(q=0.8, dq=0.0, effort=0.3))))
        peer.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x00" * 8))  # not ours: ignored
        got: list[GripperState | None] = [None, None]
        for _ in range(50):
            for i, s in enumerate(bus.poll()):
                got[i] = s or got[i]
            if got[1] is not None:
                break
        assert got[0] is None and got[1] is not None and got[1].q == pytest.approx(0.8)
    finally:
        peer.shutdown()
        bus.close()
