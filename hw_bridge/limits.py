"""G1 arm joint limits read from the shared robot model (never hard-coded here).

The joint ranges and motor torque limits come from Menagerie's ``g1.xml`` (``range``,
``actuatorfrcrange``) through :mod:`g1_description`, the same model the simulator and the controller
use. Example: shoulder roll is asymmetric (left [-1.588, 2.252], right [-2.252, 1.588] rad).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from lcm_types.joints import ARM_JOINT_NAMES

__all__ = ["ArmLimits", "arm_limits_from_model"]


@dataclass(frozen=True)
class ArmLimits:
    """Per-joint limits in :class:`lcm_types.joints.ArmJoint` order.

    Attributes:
        q_min, q_max: [rad] shape (14,) joint range.
        tau_max: [N m] shape (14,) symmetric motor torque limit (> 0).
    """

    q_min: np.ndarray
    q_max: np.ndarray
    tau_max: np.ndarray

    def __post_init__(self) -> None:
        for name in ("q_min", "q_max", "tau_max"):
            arr = np.asarray(getattr(self, name), dtype=float).copy()
            if arr.shape != (14,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"ArmLimits.{name}: need 14 finite values, got shape {arr.shape}")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if np.any(self.q_min >= self.q_max) or np.any(self.tau_max <= 0.0):
            raise ValueError("ArmLimits: need q_min < q_max and tau_max > 0 for every joint")


@functools.lru_cache(maxsize=1)
def arm_limits_from_model() -> ArmLimits:
    """The 14 arm joints' range and torque limit from Menagerie ``g1.xml`` (via :mod:`g1_description`).

    Raises:
        g1_description.G1AssetError: the model package is not installed (``make setup``).
    """
    import mujoco

    from g1_description import menagerie_g1_xml

    # The parsed spec (default classes applied, no meshes compiled) gives the same values as the
    # compiled model in about 2 ms instead of about 1 s.
    spec = mujoco.MjSpec.from_file(str(menagerie_g1_xml()))
    q_min, q_max, tau_max = [], [], []
    for name in ARM_JOINT_NAMES:
        joint = spec.joint(name)
        q_min.append(float(joint.range[0]))
        q_max.append(float(joint.range[1]))
        lo, hi = joint.actfrcrange
        tau_max.append(float(min(abs(lo), abs(hi))))
    return ArmLimits(q_min=np.array(q_min), q_max=np.array(q_max), tau_max=np.array(tau_max))
