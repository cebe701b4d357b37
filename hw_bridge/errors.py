"""Root exception of the hardware bridge and the few specific failures a user must act on."""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "DdsUnavailableError",
    "HwBridgeError",
    "NoArmSdkReaderError",
    "NoGripperStateError",
    "NoLowStateError",
    "SingleWriterError",
]


class HwBridgeError(RuntimeError):
    """Root of every error the hardware bridge raises on purpose."""


class ConfigError(HwBridgeError, ValueError):
    """A bridge, gripper or emulator setting is invalid; the message names the field."""


class DdsUnavailableError(HwBridgeError):
    """The DDS binding (``unitree_sdk2py`` + ``cyclonedds``) is missing or the domain cannot be opened."""


class NoLowStateError(HwBridgeError):
    """No ``rt/lowstate`` arrived on the chosen interface / domain within the start-up window."""


class NoArmSdkReaderError(HwBridgeError):
    """No ``rt/arm_sdk`` reader (the robot's motion service) matched the bridge's writer within its wait."""


class NoGripperStateError(HwBridgeError):
    """The chosen gripper backend gave no state within its start-up timeout (e.g. no ``rt/dex1/*/state``)."""


class SingleWriterError(HwBridgeError):
    """Another writer of ``rt/arm_sdk`` or another publisher of the bridge's LCM channels was seen."""
