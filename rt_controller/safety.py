"""Always-on safety filters: finiteness, workspace box, joint limits minus margin, slew limit.

Each is a small pure function; :mod:`rt_controller.controller` applies them in this order every
tick: reject a non-finite state → clip the compliant hand target into the workspace box → IK
(clamped to the joint limits minus ``joint_limit_margin``) → per-tick slew limit relative to the
last command sent → final finiteness check (anything non-finite → hold the last safe command).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["clip_workspace", "first_non_finite", "joint_target_bounds", "slew_limit"]


def first_non_finite(**arrays: Any) -> str | None:
    """Name and index of the first NaN/inf among ``arrays`` (``"q[3]"``), or ``None`` if all finite."""
    for name, value in arrays.items():
        # Fast path: a sum is finite iff every entry is (barring overflow, which falls through).
        total = sum(value) if isinstance(value, list | tuple) else float(np.sum(value))
        if math.isfinite(total):
            continue
        arr = np.asarray(value, dtype=float).ravel()
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            return f"{name}[{int(bad[0])}] = {arr[bad[0]]}"
    return None


def clip_workspace(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Clip hand targets into their workspace boxes.

    Args:
        x: [m] hand targets, shape (2, 3), world frame.
        lo: [m] lower box corners, shape (2, 3).
        hi: [m] upper box corners, shape (2, 3).

    Returns:
        (clipped targets (2, 3), mask of clipped entries (2, 3)).
    """
    clipped = np.minimum(np.maximum(x, lo), hi)
    return clipped, clipped != x


def joint_target_bounds(q_lower: np.ndarray, q_upper: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint limits shrunk by ``margin`` [rad] on both sides (never crossing: a narrow joint keeps its centre)."""
    centre = 0.5 * (q_lower + q_upper)
    lo = np.minimum(q_lower + margin, centre)
    hi = np.maximum(q_upper - margin, centre)
    return lo, hi


def slew_limit(q_target: np.ndarray, q_last: np.ndarray, max_step: float) -> np.ndarray:
    """Limit every joint's change from the last command to ``max_step`` [rad] (per tick)."""
    # minimum(maximum()) is np.clip's result (NaN propagates the same) without its ~5 us of dispatch.
    return q_last + np.minimum(np.maximum(q_target - q_last, -max_step), max_step)
