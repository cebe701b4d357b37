"""The command sanitiser of the hardware bridge: the shared checks of
:mod:`g1_description.command_checks` (the sim bridge applies the same ones) with the bounds of a
:class:`hw_bridge.config.BridgeConfig` (slew ``max_joint_speed * speed_scale``, margins, gains).

See :func:`g1_description.command_checks.sanitise` for the recipe; every clamp is reported by
name, so a log and the hil-sim verdict can tell a command used as sent from one that was altered.
"""

from __future__ import annotations

import numpy as np

from g1_description.command_checks import ArmLimits, CommandBounds, GripperLimits, SanitiseResult
from g1_description.command_checks import sanitise as _sanitise
from g1_description.joint_command import JointCommand
from hw_bridge.config import BridgeConfig

__all__ = ["GripperLimits", "SanitiseResult", "bounds_of", "sanitise"]


def bounds_of(config: BridgeConfig) -> CommandBounds:
    """The command bounds a bridge configuration stands for."""
    speed = config.max_joint_speed * config.speed_scale
    return CommandBounds(max_step_per_tick=config.max_step_per_tick, dq_max=speed, limit_margin=config.limit_margin,
                         kp_min=config.kp_min, kp_max=config.kp_max, kd_min=config.kd_min, kd_max=config.kd_max,
                         tau_ff_fraction=config.tau_ff_fraction)


def sanitise(cmd: JointCommand, q_des_prev: np.ndarray, limits: ArmLimits, grippers: GripperLimits,
             config: BridgeConfig) -> SanitiseResult:
    """Make ``cmd`` safe to send, or refuse it with a reason (see :func:`g1_description.command_checks.sanitise`)."""
    return _sanitise(cmd, q_des_prev, limits, grippers, bounds_of(config))
