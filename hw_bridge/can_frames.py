"""CAN frame layout of the 1-DoF grippers: encode / decode, configurable (pure).

Classic CAN, 8 data bytes, little-endian, one command and one state frame per gripper:

Command frame, ID ``cmd_ids[i]`` (default 0x201 left, 0x202 right), bridge -> gripper::

    byte 0-1  int16   position target   [q_scale rad]       (default 1e-4 rad/LSB, +-3.27 rad)
    byte 2-3  uint16  effort limit      [effort_scale N m]  (default 1e-3 N m/LSB, 0..65.5 N m)
    byte 4    uint8   flags             bit0 enable (0 = motor off / coast)
    byte 5    uint8   counter           +1 per frame, wraps (lets the gripper detect a stuck sender)
    byte 6-7  -       reserved, 0

State frame, ID ``state_ids[i]`` (default 0x281 left, 0x282 right), gripper -> bridge::

    byte 0-1  int16   position          [q_scale rad]
    byte 2-3  int16   velocity          [dq_scale rad/s]    (default 1e-3 rad/s/LSB)
    byte 4-5  int16   effort            [effort_scale N m]
    byte 6    uint8   status            bit0 fault, bit1 enabled, bit2 object detected (stalled at effort limit)
    byte 7    uint8   counter

Position convention = the project's (``g1_description``): 0 = fully open, GRIPPER_Q_MAX = closed.
A gripper with another protocol gets its own layout object or codec; IDs, scales and the extended-ID
flag are set from the command line (``python -m hw_bridge --help``) or a JSON file.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from hw_bridge.errors import ConfigError

__all__ = ["STATUS_ENABLED", "STATUS_FAULT", "STATUS_OBJECT", "GripperFrameLayout", "GripperState", "GripperTarget"]

STATUS_FAULT = 0x01
STATUS_ENABLED = 0x02
STATUS_OBJECT = 0x04
_CMD = struct.Struct("<hHBB2x")
_STATE = struct.Struct("<hhhBB")


@dataclass(frozen=True)
class GripperTarget:
    """One command frame's content: [rad] q_des, [N m] effort_max, enable, frame counter."""

    q_des: float
    effort_max: float
    enable: bool = True
    counter: int = 0


@dataclass(frozen=True)
class GripperState:
    """One state frame's content: [rad] q, [rad/s] dq, [N m] effort, status bits, frame counter."""

    q: float
    dq: float
    effort: float
    status: int = STATUS_ENABLED
    counter: int = 0

    @property
    def fault(self) -> bool:
        """Whether the gripper reports a fault."""
        return bool(self.status & STATUS_FAULT)


def _to_int(value: float, scale: float, lo: int, hi: int) -> int:
    return max(lo, min(hi, round(value / scale)))


@dataclass(frozen=True, kw_only=True)
class GripperFrameLayout:
    """Arbitration IDs and fixed-point scales of the gripper frames (see the module docstring).

    Attributes:
        cmd_ids: (left, right) arbitration IDs of the command frames.
        state_ids: (left, right) arbitration IDs of the state frames.
        extended_id: 29-bit IDs instead of 11-bit.
        q_scale: [rad/LSB] position scale.
        dq_scale: [rad/s/LSB] velocity scale.
        effort_scale: [N m/LSB] effort scale.
    """

    cmd_ids: tuple[int, int] = (0x201, 0x202)
    state_ids: tuple[int, int] = (0x281, 0x282)
    extended_id: bool = False
    q_scale: float = 1e-4
    dq_scale: float = 1e-3
    effort_scale: float = 1e-3

    def __post_init__(self) -> None:
        id_max = 0x1FFFFFFF if self.extended_id else 0x7FF
        ids = (*self.cmd_ids, *self.state_ids)
        if len(self.cmd_ids) != 2 or len(self.state_ids) != 2:
            raise ConfigError("GripperFrameLayout: cmd_ids and state_ids need one ID per gripper (left, right)")
        if any(not 0 <= i <= id_max for i in ids) or len(set(ids)) != 4:
            raise ConfigError(f"GripperFrameLayout: IDs must be 4 distinct values in [0, 0x{id_max:X}], got {ids}")
        for name in ("q_scale", "dq_scale", "effort_scale"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"GripperFrameLayout.{name} must be > 0")

    def encode_target(self, target: GripperTarget) -> bytes:
        """8 data bytes of a command frame (values saturate at the field range)."""
        return _CMD.pack(_to_int(target.q_des, self.q_scale, -32768, 32767),
                         _to_int(target.effort_max, self.effort_scale, 0, 65535),
                         1 if target.enable else 0, target.counter & 0xFF)

    def decode_target(self, data: bytes) -> GripperTarget:
        """Inverse of :meth:`encode_target` (used by the emulated gripper).

        Raises:
            ValueError: not 8 bytes.
        """
        if len(data) != _CMD.size:
            raise ValueError(f"gripper command frame needs {_CMD.size} bytes, got {len(data)}")
        q, effort, flags, counter = _CMD.unpack(bytes(data))
        return GripperTarget(q_des=q * self.q_scale, effort_max=effort * self.effort_scale, enable=bool(flags & 1),
                             counter=counter)

    def encode_state(self, state: GripperState) -> bytes:
        """8 data bytes of a state frame (used by the emulated gripper)."""
        return _STATE.pack(_to_int(state.q, self.q_scale, -32768, 32767),
                           _to_int(state.dq, self.dq_scale, -32768, 32767),
                           _to_int(state.effort, self.effort_scale, -32768, 32767),
                           state.status & 0xFF, state.counter & 0xFF)

    def decode_state(self, data: bytes) -> GripperState:
        """Decode a state frame.

        Raises:
            ValueError: not 8 bytes.
        """
        if len(data) != _STATE.size:
            raise ValueError(f"gripper state frame needs {_STATE.size} bytes, got {len(data)}")
        q, dq, effort, status, counter = _STATE.unpack(bytes(data))
        return GripperState(q=q * self.q_scale, dq=dq * self.dq_scale, effort=effort * self.effort_scale, status=status,
                            counter=counter)

    def gripper_of_state_id(self, arbitration_id: int) -> int | None:
        """0/1 when ``arbitration_id`` is a state frame of the left/right gripper, else ``None``."""
        return self.state_ids.index(arbitration_id) if arbitration_id in self.state_ids else None

    def gripper_of_cmd_id(self, arbitration_id: int) -> int | None:
        """0/1 when ``arbitration_id`` is a command frame of the left/right gripper, else ``None``."""
        return self.cmd_ids.index(arbitration_id) if arbitration_id in self.cmd_ids else None
