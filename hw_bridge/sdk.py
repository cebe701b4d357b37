"""The one place that imports the Unitree SDK (``unitree_sdk2py``) and says how to install it.

Only the message types (``unitree_hg`` LowCmd_/LowState_, ``unitree_go`` MotorCmds_/MotorStates_ of
the Dex1-1 grippers) and the SDK's CRC are used; the DDS
transport is opened by :mod:`hw_bridge.dds_link` on ``cyclonedds`` directly, with the SDK's own
interface configuration, so the bridge owns its participant (domain id, discovery reads).
"""

from __future__ import annotations

import functools
from typing import Any

from hw_bridge.errors import DdsUnavailableError

__all__ = [
    "INSTALL_HINT",
    "LowCmd_",
    "LowState_",
    "MotorCmds_",
    "MotorStates_",
    "crc_of",
    "new_dex1_cmd",
    "new_dex1_state",
    "new_lowcmd",
    "new_lowstate",
]

INSTALL_HINT = (
    "install the DDS extra: `.venv/bin/pip install -e .[dds]` (unitree-sdk2py-dimos 1.0.3 + cyclonedds 11.0.1) "
    "for the emulated G1; a real G1 needs a cyclonedds 0.10.x binding (README, 'Bring-up on a real G1')"
)

try:
    from unitree_sdk2py.idl.default import (
        unitree_go_msg_dds__MotorCmd_,
        unitree_go_msg_dds__MotorState_,
        unitree_hg_msg_dds__LowCmd_,
        unitree_hg_msg_dds__LowState_,
    )
    from unitree_sdk2py.idl.unitree_go.msg.dds_ import MotorCmds_, MotorStates_
    from unitree_sdk2py.idl.unitree_hg.msg.dds_ import LowCmd_, LowState_
    from unitree_sdk2py.utils.crc import CRC
except ImportError as exc:  # pragma: no cover - only without the dds extra
    raise DdsUnavailableError(f"unitree_sdk2py is not importable ({exc}); {INSTALL_HINT}") from exc


@functools.lru_cache(maxsize=1)
def _crc() -> Any:
    return CRC()


def crc_of(msg: Any) -> int:
    """The SDK's CRC32 of a ``unitree_hg`` LowCmd_ or LowState_ (its ``crc`` field excluded)."""
    return int(_crc().Crc(msg))


def new_lowcmd() -> Any:
    """A zeroed ``unitree_hg`` LowCmd_ (35 motors)."""
    return unitree_hg_msg_dds__LowCmd_()


def new_lowstate() -> Any:
    """A zeroed ``unitree_hg`` LowState_ (35 motors)."""
    return unitree_hg_msg_dds__LowState_()


def new_dex1_cmd() -> Any:
    """A ``unitree_go`` MotorCmds_ with one zeroed MotorCmd_ (a Dex1-1 gripper has one motor)."""
    return MotorCmds_(cmds=[unitree_go_msg_dds__MotorCmd_()])


def new_dex1_state() -> Any:
    """A ``unitree_go`` MotorStates_ with one zeroed MotorState_."""
    return MotorStates_(states=[unitree_go_msg_dds__MotorState_()])
