"""The arm + gripper command the bridge sends: shared with the sim bridge, defined in
:mod:`g1_description.arm_command` (re-exported here for the hardware bridge's modules)."""

from __future__ import annotations

from g1_description.arm_command import ArmCommand

__all__ = ["ArmCommand"]
