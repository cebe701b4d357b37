"""Small dense linear algebra on the tick's hot path."""

from __future__ import annotations

import numpy as np
from numpy.linalg import _umath_linalg

__all__ = ["solve"]


def solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(A, B)`` for float64 (stacked) square A and matrix B: the same LAPACK call
    (bit-identical results) without the wrapper's per-call checks and error-state set-up (~10 us a
    call here). For the regularised (positive definite) systems of the IK and the wrench estimate;
    were A ever singular the result would be NaN (not an exception), which the controller's
    finiteness checks turn into a hold."""
    return _umath_linalg.solve(A, B, signature="dd->d")  # type: ignore[no-any-return]
