"""An emulated G1 for rehearsing the hardware bridge without a robot.

It speaks DDS exactly like the robot (``rt/lowstate`` out, ``rt/arm_sdk`` in, ``unitree_hg`` types,
the SDK's CRC), obeys arm_sdk with the weight blend and the G1 motor law on MuJoCo physics
(:mod:`hw_bridge.emulated_g1.physics`), and emulates the grippers on a python-can bus that works
between processes (``udp_multicast``). Run it with ``python -m hw_bridge.emulated_g1``.
"""

from __future__ import annotations

__all__ = ["EmulatorOptions", "run_emulator"]


def __getattr__(name: str) -> object:
    if name in __all__:
        from hw_bridge.emulated_g1 import node

        return getattr(node, name)
    raise AttributeError(name)
