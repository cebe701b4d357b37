"""The narrow gripper interface the bridge loop talks to, whatever carries the grippers.

Two implementations: :class:`hw_bridge.gripper_bus.GripperBus` (our CAN frames through python-can)
and :class:`hw_bridge.dex1_link.Dex1Grippers` (a stock G1's Dex1-1 grippers over DDS). Both speak
the contract's units: angle [rad] 0 open ... ``GRIPPER_Q_MAX`` closed, effort limit [N m]; the
mapping to the wire lives in a pure module per backend (:mod:`hw_bridge.can_frames`,
:mod:`hw_bridge.dex1_mapping`). ``--gripper none`` uses no backend at all.
"""

from __future__ import annotations

from typing import Final, Protocol

from hw_bridge.can_frames import GripperState

__all__ = ["GRIPPER_BACKENDS", "GripperBackend"]

# The values of ``python -m hw_bridge --gripper``; the first is the default (a stock G1).
GRIPPER_BACKENDS: Final = ("dex1", "can", "none")


class GripperBackend(Protocol):
    """What the bridge loop needs from the grippers (index 0 left, 1 right)."""

    @property
    def description(self) -> str:
        """One log line: which backend, where (``"Dex1-1 over DDS rt/dex1/*"``, ``"CAN socketcan:can0"``)."""
        ...

    @property
    def state_label(self) -> str:
        """What a missing state sample is called in a fault reason (``"rt/dex1/left/state sample"``)."""
        ...

    def poll(self) -> list[GripperState | None]:
        """The newest state per gripper since the last poll (``None`` where none came); once per tick."""
        ...

    def send_targets(self, q_des: list[float], effort_max: list[float]) -> list[str]:
        """Send (or, in a dry run, only describe) the sanitised targets: [rad] ``q_des``, [N m] ``effort_max``.

        Returns:
            One human-readable line per gripper of what was (or would be) sent.
        """
        ...

    def close(self) -> None:
        """Release the transport."""
        ...
