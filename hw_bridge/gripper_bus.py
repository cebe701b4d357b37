"""The grippers' CAN bus through python-can (thin I/O around :mod:`hw_bridge.can_frames`).

Any python-can interface works: ``socketcan`` on a robot (``can0``), ``udp_multicast`` between
processes on one machine (the emulated G1; SocketCAN/vcan is not available on the project's CI
machines), ``virtual`` inside one process.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hw_bridge.can_frames import GripperFrameLayout, GripperState, GripperTarget
from hw_bridge.errors import ConfigError, HwBridgeError

__all__ = ["GripperBus", "GripperCanConfig"]


@dataclass(frozen=True, kw_only=True)
class GripperCanConfig:
    """Where the grippers are.

    Attributes:
        interface: python-can interface name (``socketcan``, ``udp_multicast``, ``virtual``, ...).
        channel: python-can channel (``can0``; a multicast group such as ``239.74.163.2`` for udp_multicast).
        layout: frame IDs and scales.
        options: extra keyword arguments for ``can.Bus`` (e.g. ``{"port": 43113}``, ``{"bitrate": 1000000}``).
        state_timeout_ticks: bridge ticks without a state frame after which the gripper is reported stale.
    """

    interface: str
    channel: str
    layout: GripperFrameLayout = field(default_factory=GripperFrameLayout)
    options: dict[str, Any] = field(default_factory=dict)
    state_timeout_ticks: int = 10

    def __post_init__(self) -> None:
        if not self.interface or not self.channel:
            raise ConfigError("GripperCanConfig: interface and channel are required")
        if self.state_timeout_ticks < 1:
            raise ConfigError("GripperCanConfig.state_timeout_ticks must be >= 1")


class GripperBus:
    """Sends target frames and collects state frames of the two grippers (a :class:`GripperBackend`).

    Raises:
        HwBridgeError: the bus cannot be opened (the message names interface and channel).
    """

    def __init__(self, config: GripperCanConfig) -> None:
        import can

        self.config = config
        self._counter = 0
        try:
            self._bus = can.Bus(interface=config.interface, channel=config.channel, **config.options)
        except Exception as exc:  # python-can raises CanError, OSError, ImportError, ... by backend
            raise HwBridgeError(f"cannot open CAN bus {config.interface}:{config.channel}: {exc!r}") from exc

    @property
    def description(self) -> str:
        """Backend and bus, for the log."""
        return f"grippers on CAN {self.config.interface}:{self.config.channel}"

    @property
    def state_label(self) -> str:
        """What a missing state sample is called in a fault reason."""
        return "CAN state frame"

    def send_targets(self, q_des: list[float], effort_max: list[float], enable: bool = True) -> list[str]:
        """One command frame per gripper: [rad] ``q_des``, [N m] ``effort_max`` (index 0 left, 1 right)."""
        import can

        layout = self.config.layout
        sent = []
        for i in range(2):
            data = layout.encode_target(GripperTarget(q_des=q_des[i], effort_max=effort_max[i], enable=enable,
                                                      counter=self._counter))
            self._bus.send(can.Message(arbitration_id=layout.cmd_ids[i], data=data, is_extended_id=layout.extended_id,
                                       is_fd=False))
            sent.append(f"CAN 0x{layout.cmd_ids[i]:X} {data.hex()}")
        self._counter = (self._counter + 1) & 0xFF
        return sent

    def poll(self) -> list[GripperState | None]:
        """The newest state frame per gripper received since the last poll (``None`` where none came)."""
        latest: list[GripperState | None] = [None, None]
        layout = self.config.layout
        while True:
            msg = self._bus.recv(timeout=0.0)
            if msg is None:
                return latest
            i = layout.gripper_of_state_id(msg.arbitration_id)
            if i is None or len(msg.data) != 8:
                continue
            latest[i] = layout.decode_state(bytes(msg.data))

    def close(self) -> None:
        """Shut the bus down."""
        self._bus.shutdown()
