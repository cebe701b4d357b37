"""G1 arm joint limits read from the shared robot model (never hard-coded here).

Defined in :mod:`g1_description.command_checks` (shared with the sim bridge) and re-exported here.
Example: shoulder roll is asymmetric (left [-1.588, 2.252], right [-2.252, 1.588] rad).
"""

from __future__ import annotations

from g1_description.command_checks import ArmLimits, arm_limits_from_model

__all__ = ["ArmLimits", "arm_limits_from_model"]
