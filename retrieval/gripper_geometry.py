"""The simulator's 1-DoF gripper convention and the width -> contact-angle model used for the database.

Convention (implemented by sim_bridge, one hinge per hand): ``q = 0`` rad is fully open, ``q = 1.2``
rad is fingers touching (nothing held). A close target for an object must therefore be below
:data:`Q_TOUCH_RAD`; how far past the contact angle it goes sets the squeeze.

The gripper database stores explicit ``close_rad`` values; they were derived with
:func:`contact_angle_rad` plus a per-category squeeze margin (:data:`SQUEEZE_MARGIN_RAD`), from each
entry's ``nominal_width_m``. The finger opening is modelled as linear in ``q`` with an opening of
:data:`MAX_OPENING_M` at ``q = 0``: a project default, **not validated** on the simulator or the
robot. When the sim team measures the real opening curve, recompute ``close_rad`` from the same
widths and margins (``python -m retrieval`` does not do it silently: the database stays explicit).
"""

from __future__ import annotations

from typing import Final

__all__ = ["MAX_OPENING_M", "Q_OPEN_RAD", "Q_TOUCH_RAD", "SQUEEZE_MARGIN_RAD", "contact_angle_rad"]

Q_OPEN_RAD: Final = 0.0  # [rad] fully open
Q_TOUCH_RAD: Final = 1.2  # [rad] fingers touching; every close target is strictly below this
MAX_OPENING_M: Final = 0.10  # [m] finger gap at q = 0 (project default, unvalidated)

# [rad] how far past the contact angle each category closes. The egg (fragile) closes only just
# past contact; deformable objects need a deeper squeeze to hold.
SQUEEZE_MARGIN_RAD: Final[dict[str, float]] = {
    "fragile": 0.03,
    "tool": 0.08,
    "rigid": 0.10,
    "soft": 0.15,
    "deformable": 0.20,
}


def contact_angle_rad(width_m: float, max_opening_m: float = MAX_OPENING_M) -> float:
    """Gripper angle at which the fingers first touch an object of a given width.

    Args:
        width_m: object width across the grasp [m], ``0 <= width_m <= max_opening_m``.
        max_opening_m: finger gap at ``q = 0`` [m].

    Returns:
        The contact angle [rad] in ``[0, Q_TOUCH_RAD]`` (linear opening model).

    Raises:
        ValueError: the width is negative or wider than the open gripper.
    """
    if not 0.0 <= width_m <= max_opening_m:
        raise ValueError(f"width {width_m} m outside [0, {max_opening_m}] m")
    return Q_TOUCH_RAD * (1.0 - width_m / max_opening_m)
