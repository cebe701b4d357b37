"""hw_bridge: the real G1 over Unitree DDS (``rt/lowstate`` in, ``rt/arm_sdk`` out) and its grippers.

The robot side of the message contract, like ``sim_bridge``: it subscribes ``G1_COMMAND``
(``joint_command_t``) and publishes ``G1_STATE`` (``robot_state_t``, ``SOURCE_HARDWARE``, or
``SOURCE_EMULATED_G1`` against :mod:`hw_bridge.emulated_g1`). Data flow of one 50 Hz tick::

    rt/lowstate (LowState_, SDK CRC checked) ──► state_mapping ──► G1_STATE
    G1_COMMAND ──► sanitiser (NaN refused; slew, joint limits - margin, kp/kd, tau_ff clamped)
        ──► bridge_core (stale-command policy, weight_ramp state machine)
        ──► command_mapping (arms 15..28 + weight in motor_cmd[29].q, SDK CRC) ──► rt/arm_sdk
    gripper targets (contract units) ──► one gripper_backend, chosen with --gripper:
        dex1 (default): dex1_mapping ──► dex1_link ──► rt/dex1/left|right/cmd (MotorCmds_); .../state back
        can:            can_frames ──► gripper_bus (python-can) ──► CAN; state frames back the same way

Everything above except :mod:`hw_bridge.node`, :mod:`hw_bridge.dds_link`, :mod:`hw_bridge.dex1_link`
and :mod:`hw_bridge.gripper_bus` is pure and unit-tested. Run with ``python -m hw_bridge``; rehearse
with ``make hil-sim``. The bring-up guide is ``hw_bridge/README.md``.
"""

from __future__ import annotations

from hw_bridge.config import BridgeConfig
from hw_bridge.errors import (
    ConfigError,
    DdsUnavailableError,
    HwBridgeError,
    NoGripperStateError,
    NoLowStateError,
    SingleWriterError,
)
from hw_bridge.weight_ramp import BringUpState, WeightRamp

__all__ = [
    "BridgeConfig",
    "BringUpState",
    "ConfigError",
    "DdsUnavailableError",
    "HwBridgeError",
    "NoGripperStateError",
    "NoLowStateError",
    "SingleWriterError",
    "WeightRamp",
]
