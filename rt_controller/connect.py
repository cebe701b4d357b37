"""The connecting move: from wherever the hands rest to the task's anchor, planned once per START.

Tasks (:data:`rt_controller.trajectories.TRAJECTORIES`) are offsets from a start pose and were
tuned from the pose the hands have when the controller first seeds (the robot's start pose). Laid
out from anywhere else (a STOP mid-task, a hold, the end of a task) the offsets put waypoints out
of reach or into the table. So a task is laid out from its **anchor** and a START first moves the
hands there.

Task anchor (``x_anchor_world``, (2, 3) [m], world frame, row = Arm): the hand positions latched
from the measured pose when the controller first seeds, and latched again when a robot-side
restart re-seeds it (a restarted bridge may be another scene or robot: its start pose is the new
one). It is *not* moved by the re-seed after a hold, by a STOP or by the end of a task: those
leave the hands somewhere along (or off) a task, not at a pose a task was tuned from.

Connecting move (:func:`plan_connect`): for the task's arms, from the held hand position
``x_hold_world`` (the idle reference) to the anchor, as up to three straight legs, each a
minimum-jerk segment (rest at both ends: its ends are task boundaries like any other):

    rise    (x0, y0, z0) → (x0, y0, z_top)       when the hand is below the anchor
    across  (x0, y0, z_top) → (x1, y1, z_top)
    descend (x1, y1, z_top) → (x1, y1, z1)        when the hand is above the anchor

with ``z_top = max(z0, z1)``: z is monotone along every leg, so the path never passes lower than
the lower of its two ends (a hand stopped on the table rises off it before it moves across; one
stopped above the anchor moves across before it comes down). Legs every arm travels less than
:data:`MIN_LEG_M` on are dropped. Each leg's duration is the shortest whole number of ticks at
which the minimum-jerk profile's peak speed (15/8 L / T) and peak acceleration (10/√3 L / T²)
stay within ``connect_speed_max`` and ``connect_accel_max``; both arms share the legs' timing.
Arms the task does not move stay where they are.

When every task arm is within ``connect_tolerance`` of the anchor there is no connecting move
and the task is laid out from the held pose exactly as before (the tuned start *is* the anchor:
those runs are bit-identical). A START whose connecting move would leave the workspace box, is
longer than ``connect_distance_max``, or that the IK cannot follow (:func:`path_unreachable`) is
refused with the reason published: the controller never starts what would end in an IK failure
mid-air.

Everything here runs once per START, never on a tick.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final

import numpy as np

if TYPE_CHECKING:  # the IK pulls in the compiled kernels; the planner itself needs only numpy
    from rt_controller.ik import DlsIk

__all__ = ["CONNECT_SEGMENT", "MIN_LEG_M", "ConnectLeg", "ConnectPlan", "connect_refusal", "connect_waypoints",
           "leg_duration", "path_unreachable", "plan_connect"]

CONNECT_SEGMENT: Final = "connect"  # the name of every leg of a connecting move (status ``segment``)
MIN_LEG_M: Final = 1e-4  # [m] a leg no arm travels farther than this on is dropped
PEAK_SPEED_FACTOR: Final = 15.0 / 8.0  # max of ds/dτ of the minimum-jerk profile s(τ)
PEAK_ACCEL_FACTOR: Final = 10.0 / math.sqrt(3.0)  # max of |d²s/dτ²|
REACH_STEP_M: Final = 0.03  # [m] spacing of the points the IK check follows along a leg
REACH_MAX_SOLVES: Final = 8  # IK solves at most per such point (the controller does one per tick, ≤ 2 mm apart)
REACH_CONVERGED: Final = 0.5  # a point counts as reached at this fraction of the residual bound (no more solves)


@dataclass(frozen=True)
class ConnectLeg:
    """One straight leg of a connecting move, both arms (row = Arm).

    Attributes:
        x_from_world: [m] hand positions at the leg's start, shape (2, 3), world frame.
        x_to_world: [m] hand positions at its end, shape (2, 3).
        duration_s: [s] its duration, a whole number of ticks.
    """

    x_from_world: np.ndarray
    x_to_world: np.ndarray
    duration_s: float


@dataclass(frozen=True)
class ConnectPlan:
    """A START's connecting move and where the task is laid out from.

    Attributes:
        legs: the legs, in order (empty: the hands are at the anchor, no connecting move).
        x_task_start_world: [m] the pose the task is laid out from, shape (2, 3): the anchor for
            the task's arms when there are legs, else the held pose (as it was, bit for bit).
        distance_m: [m] the largest distance of a task arm from its anchor.
    """

    legs: tuple[ConnectLeg, ...]
    x_task_start_world: np.ndarray
    distance_m: float

    @property
    def duration_s(self) -> float:
        """[s] Total duration of the legs."""
        return sum(leg.duration_s for leg in self.legs)


def leg_duration(length_m: float, *, speed_max_mps: float, accel_max_mps2: float, dt_s: float) -> float:
    """The shortest whole-tick duration of a minimum-jerk move of ``length_m`` within the limits.

    Args:
        length_m: [m] distance travelled (>= 0).
        speed_max_mps: [m/s] bound on the peak speed, 15/8 L / T.
        accel_max_mps2: [m/s²] bound on the peak acceleration, 10/√3 L / T².
        dt_s: [s] the tick: the duration is rounded up to a multiple of it (at least one tick).

    Returns:
        [s] the duration T.
    """
    t_speed = PEAK_SPEED_FACTOR * length_m / speed_max_mps
    t_accel = math.sqrt(PEAK_ACCEL_FACTOR * length_m / accel_max_mps2)
    ticks = max(1, math.ceil(max(t_speed, t_accel) / dt_s - 1e-9))
    return ticks * dt_s


def connect_waypoints(x_start_world: np.ndarray, x_end_world: np.ndarray, arms: Sequence[int]) -> list[np.ndarray]:
    """The corner points of the rise / across / descend path, both arms, consecutive duplicates dropped.

    Args:
        x_start_world: [m] hand positions at the start, shape (2, 3), world frame (z up).
        x_end_world: [m] hand positions at the end, shape (2, 3).
        arms: the arms (row indices) that move; the others stay at their start position.

    Returns:
        The waypoints, each shape (2, 3), starting with ``x_start_world`` and ending exactly at the
        end pose for the moving arms (just the start when no arm moves farther than
        :data:`MIN_LEG_M`). Along every straight piece z is monotone and within
        [min(z_start, z_end), max(z_start, z_end)] per arm.
    """
    p0 = np.array(x_start_world, dtype=float)
    p1 = p0.copy()
    rise, across = p0.copy(), p0.copy()
    for arm in arms:
        x0, y0, z0 = p0[arm]
        x1, y1, z1 = (float(v) for v in x_end_world[arm])
        z_top = max(z0, z1)
        rise[arm] = (x0, y0, z_top)
        across[arm] = (x1, y1, z_top)
        p1[arm] = (x1, y1, z1)
    out = [p0]
    for p in (rise, across):
        if _far(p, out[-1]):
            out.append(p)
    if _far(p1, out[-1]):
        out.append(p1)
    elif len(out) > 1:
        out[-1] = p1  # the last corner is (within MIN_LEG_M) the end: end exactly there
    return out


def _far(a: np.ndarray, b: np.ndarray) -> bool:
    return float(np.max(np.linalg.norm(a - b, axis=1))) > MIN_LEG_M


def plan_connect(x_hold_world: np.ndarray, x_anchor_world: np.ndarray, arms: Sequence[int], *,
                 speed_max_mps: float, accel_max_mps2: float, tolerance_m: float, dt_s: float) -> ConnectPlan:
    """The connecting move of a START: from the held hands to the task's anchor (see the module doc).

    Args:
        x_hold_world: [m] where the hands rest now (the idle reference), shape (2, 3), world frame.
        x_anchor_world: [m] the task anchor, shape (2, 3).
        arms: the task's arms (row indices); the others stay at ``x_hold_world``.
        speed_max_mps: [m/s] peak speed of a leg (``connect_speed_max``).
        accel_max_mps2: [m/s²] peak acceleration of a leg (``connect_accel_max``).
        tolerance_m: [m] every task arm this close to its anchor: no connecting move.
        dt_s: [s] the tick (leg durations are whole ticks).

    Returns:
        The plan: no legs (and the task laid out from ``x_hold_world`` itself) within the tolerance.
    """
    hold = np.asarray(x_hold_world, dtype=float)
    anchor = np.asarray(x_anchor_world, dtype=float)
    distance = max((float(np.linalg.norm(anchor[arm] - hold[arm])) for arm in arms), default=0.0)
    if distance <= tolerance_m:
        return ConnectPlan((), hold.copy(), distance)
    points = connect_waypoints(hold, anchor, arms)
    legs = []
    for a, b in itertools.pairwise(points):
        length = float(np.max(np.linalg.norm(b - a, axis=1)))
        legs.append(ConnectLeg(a, b, leg_duration(length, speed_max_mps=speed_max_mps, accel_max_mps2=accel_max_mps2,
                                                  dt_s=dt_s)))
    return ConnectPlan(tuple(legs), points[-1].copy(), distance)


def connect_refusal(plan: ConnectPlan, *, workspace_lo: np.ndarray, workspace_hi: np.ndarray,
                    distance_max_m: float) -> str | None:
    """Why a connecting move may not run (``None``: it may). Pure geometry; the IK check is :func:`path_unreachable`.

    Args:
        plan: the connecting move.
        workspace_lo: [m] per-arm lower corners of the hand workspace box, shape (2, 3), world frame.
        workspace_hi: [m] upper corners, shape (2, 3).
        distance_max_m: [m] the farthest a task arm may be from its anchor.
    """
    if not plan.legs:
        return None
    if plan.distance_m > distance_max_m:
        return (f"the hands are {plan.distance_m * 100:.1f} cm from the task anchor, more than "
                f"connect_distance_max {distance_max_m * 100:.1f} cm: move them closer first")
    lo, hi = np.asarray(workspace_lo, dtype=float), np.asarray(workspace_hi, dtype=float)
    # The box is convex and every leg is straight: its corners decide.
    for point in [plan.legs[0].x_from_world, *(leg.x_to_world for leg in plan.legs)]:
        outside = np.argwhere((point < lo) | (point > hi))
        if outside.size:
            arm, axis = (int(v) for v in outside[0])
            return (f"the connecting move to the task anchor leaves the workspace box (arm {arm}, axis "
                    f"{'xyz'[axis]} at {point[arm, axis]:.3f} m)")
    return None


def path_unreachable(ik: DlsIk, plan: ConnectPlan, arms: Sequence[int], *, q_seed: np.ndarray,
                     R_world: np.ndarray, q_rest: np.ndarray, residual_max_m: float,
                     what: str = "the connecting move to the task anchor") -> str | None:
    """Follow the connecting move with the IK, as the controller would; why it cannot (``None``: it can).

    From ``q_seed`` the IK is warm-started along every leg at points :data:`REACH_STEP_M` apart (the
    last one the anchor, the task's first waypoint), solved at each until its position residual on
    every task arm is below :data:`REACH_CONVERGED` × ``residual_max_m``, at most
    :data:`REACH_MAX_SOLVES` times. A point still missed by more than ``residual_max_m`` makes the
    move unreachable. Deterministic (no state kept); about a millisecond once per START.

    Args:
        ik: the IK solver (its own iteration count per solve).
        plan: the connecting move.
        arms: the task's arms (row indices): the residuals that count.
        q_seed: [rad] the last joint command, shape (14,).
        R_world: hand orientation targets, shape (2, 3, 3), world-from-TCP (the orientation reference).
        q_rest: [rad] the IK's rest posture, shape (14,).
        residual_max_m: [m] the largest admissible position residual (``connect_reach_residual``).
        what: the path, in words, for the reason (a task laid out from its object is checked this way too).
    """
    rows = list(arms)
    q = np.asarray(q_seed, dtype=float)
    converged = REACH_CONVERGED * residual_max_m
    for leg in plan.legs:
        a, b = leg.x_from_world, leg.x_to_world
        n = max(1, math.ceil(float(np.max(np.linalg.norm(b - a, axis=1))) / REACH_STEP_M))
        for i in range(1, n + 1):
            x = a + (b - a) * (i / n)
            for _ in range(REACH_MAX_SOLVES):
                result = ik.solve(q, x, R_world, q_rest=q_rest)
                q = result.q
                worst = float(np.max(result.pos_residual[rows]))
                if not result.ok or worst <= converged:
                    break
            if not result.ok:
                return f"the IK cannot follow {what} (non-finite solution)"
            if worst > residual_max_m:
                arm = rows[int(np.argmax(result.pos_residual[rows]))]
                return (f"out of reach: the IK misses {what} at {np.round(x[arm], 3).tolist()} m (arm {arm}) "
                        f"by {worst * 100:.1f} cm")
    return None
