"""The waist hold every arm_sdk command carries (see ``BridgeConfig.waist_hold`` for why)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["WaistHold"]


@dataclass(frozen=True)
class WaistHold:
    """Hold of the waist at [rad] ``q`` (yaw, roll, pitch; shape (3,)) with [N m/rad] ``kp``, [N m s/rad] ``kd``.

    Latched once, at the first activation, from the measured waist angles; never changed after.
    """

    q: np.ndarray
    kp: float
    kd: float
