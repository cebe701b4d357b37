"""The root exception of the simulator bridge."""

from __future__ import annotations

__all__ = ["SimBridgeError"]


class SimBridgeError(RuntimeError):
    """Anything the sim bridge refuses: unknown scene, bad command, no display for the viewer..."""
