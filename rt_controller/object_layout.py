"""Tasks laid out from where their objects are: the START's object estimates → the task's anchor.

A task's offsets (:data:`rt_controller.trajectories.TRAJECTORIES`) were tuned with its object at
``object_at`` from the task anchor (per arm). A START that says where the object is
(``task_command_t.objects``, copied from perception's ``task_label_t``) moves that arm's anchor to
``object.position − object_at``: every segment (approach, pre-grasp, grasp lane, contact height,
placement) then keeps its tuned relation to the object, wherever it stands. The START's connecting
move (:mod:`rt_controller.connect`) takes the hands from where they rest to that anchor.

:func:`object_anchor` is pure. It refuses, with the reason the controller publishes, a START whose
estimates are malformed (an arm the task does not move, an arm twice, a task arm without one,
non-finite numbers), too uncertain (``object_uncertainty_max``), off the table
(``object_region_lo`` / ``_hi``) or farther from the tuned placement than the tasks were validated
on (``object_shift_max``). Reach is checked after it, on the laid-out path (:func:`task_legs` +
:func:`rt_controller.connect.path_unreachable`): a target the arm cannot reach is refused at START,
never attempted.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Final

import numpy as np

from lcm_types.joints import Arm
from rt_controller.connect import ConnectLeg
from rt_controller.trajectories import TaskTrajectory

__all__ = ["MAX_OBJECTS", "object_anchor", "task_legs", "waypoint_outside"]

MAX_OBJECTS: Final = 2  # one per arm at most


def _arm_name(arm: int) -> str:
    return Arm(arm).name.lower() if arm in (0, 1) else str(arm)


def object_anchor(traj: TaskTrajectory, objects: Sequence[Any], x_anchor_world: np.ndarray, *,
                  uncertainty_max_m: float, shift_max_m: float, region_lo: Sequence[float],
                  region_hi: Sequence[float]) -> tuple[np.ndarray, str | None]:
    """The anchor ``traj`` is laid out from, given the START's object estimates, and why not (``None``: fine).

    Args:
        traj: the task.
        objects: the START's ``object_estimate_t`` entries (``arm``, ``position``, ``uncertainty``, ``object``).
        x_anchor_world: [m] the task anchor latched at seeding, shape (2, 3): arms without an object keep it.
        uncertainty_max_m: [m] ``object_uncertainty_max``.
        shift_max_m: [m] ``object_shift_max``: bound on |new anchor − latched anchor| per arm.
        region_lo: [m] lower corner of the box footprint centres must lie in, (3,).
        region_hi: [m] its upper corner.

    Returns:
        ``(anchor, None)``, shape (2, 3) (a copy of ``x_anchor_world`` when ``objects`` is empty), or
        ``(x_anchor_world copy, reason)``.
    """
    anchor = np.array(x_anchor_world, dtype=float)
    if not objects:
        return anchor, None
    if len(objects) > MAX_OBJECTS:
        return anchor, f"{len(objects)} object estimates (at most {MAX_OBJECTS}, one per arm)"
    lo, hi = np.asarray(region_lo, dtype=float), np.asarray(region_hi, dtype=float)
    seen: set[int] = set()
    for est in objects:
        arm = int(est.arm)
        reason = _estimate_refusal(traj, est, seen, uncertainty_max_m=uncertainty_max_m, lo=lo, hi=hi)
        if reason is not None:
            return anchor, reason
        seen.add(arm)
        new = np.asarray(est.position, dtype=float) - np.asarray(traj.object_at[Arm(arm)], dtype=float)
        shift = float(np.linalg.norm(new - anchor[arm]))
        if shift > shift_max_m:
            return anchor, (f"the {_arm_name(arm)} arm's {str(est.object)[:40] or 'object'} is {shift * 100:.1f} cm "
                            f"from where {traj.name!r} was tuned with it (object_shift_max {shift_max_m * 100:.1f} cm)")
        anchor[arm] = new
    missing = sorted(set(traj.object_at) - seen)
    if missing:
        return np.array(x_anchor_world, dtype=float), (
            f"no position for the {_arm_name(int(missing[0]))} arm's object ({traj.name!r} lays both arms out from theirs)")
    return anchor, None


def _estimate_refusal(traj: TaskTrajectory, est: Any, seen: set[int], *, uncertainty_max_m: float, lo: np.ndarray,
                      hi: np.ndarray) -> str | None:
    """Why one estimate cannot lay ``traj`` out (``None``: it can): its arm (``seen``: the arms already
    given one), its numbers, its uncertainty, the table."""
    arm = int(est.arm)
    what = f"the {_arm_name(arm)} arm's {str(est.object)[:40] or 'object'}"
    if arm not in traj.object_at:
        return f"an object estimate for the {_arm_name(arm)} arm, which {traj.name!r} does not lay out from an object"
    if arm in seen:
        return f"two object estimates for the {_arm_name(arm)} arm"
    pos = np.asarray(est.position, dtype=float)
    sigma = float(est.uncertainty)
    if pos.shape != (3,) or not np.all(np.isfinite(pos)) or not math.isfinite(sigma) or sigma < 0:
        return f"{what}: position / uncertainty not finite"
    if sigma > uncertainty_max_m:
        return (f"{what} is too uncertain: ±{sigma * 100:.1f} cm expected, more than "
                f"object_uncertainty_max {uncertainty_max_m * 100:.1f} cm")
    outside = np.flatnonzero((pos < lo) | (pos > hi))
    if outside.size:
        axis = int(outside[0])
        return (f"{what} at {np.round(pos, 3).tolist()} m is off the table (axis {'xyz'[axis]} "
                f"outside [{lo[axis]:.2f}, {hi[axis]:.2f}] m, object_region)")
    return None


def task_legs(traj: TaskTrajectory, start: np.ndarray) -> tuple[ConnectLeg, ...]:
    """The task's segments as straight legs between their end points, laid out from ``start`` ((2, 3) [m]).

    For the reach and workspace checks only (durations 0): the references move along these lines.
    """
    base = np.asarray(start, dtype=float)
    wp = base.copy()
    legs = []
    for seg in traj.segments:
        nxt = wp.copy()
        for arm, off in seg.offset.items():
            nxt[arm] = base[arm] + np.asarray(off, dtype=float)
        legs.append(ConnectLeg(wp, nxt, 0.0))
        wp = nxt
    return tuple(legs)


def waypoint_outside(legs: Sequence[ConnectLeg], arms: Sequence[int], lo: np.ndarray, hi: np.ndarray) -> str | None:
    """Why a leg end leaves the per-arm workspace box ((2, 3) corners), ``None``: every one is inside."""
    for leg in legs:
        for arm in arms:
            p = leg.x_to_world[arm]
            outside = np.flatnonzero((p < lo[arm]) | (p > hi[arm]))
            if outside.size:
                axis = int(outside[0])
                return (f"the task laid out from its object leaves the workspace box ({_arm_name(arm)} arm, "
                        f"axis {'xyz'[axis]} at {p[axis]:.3f} m)")
    return None
