"""Task trajectories: segments of minimum-jerk hand references, relative to the hand start pose.

Each task of the paper is a list of :class:`Segment` (approach, contact, action, retreat, ...).
Waypoints are offsets [m] in world axes (x forward, y left, z up) from the task's start pose:
the **task anchor** (the hand pose latched when the controller first seeds, i.e. the robot's start
pose the offsets were tuned from; :mod:`rt_controller.connect`). A START from anywhere else (after
a STOP, a hold or a finished task) first runs a connecting move to the anchor (segments named
``"connect"``, prepended by :func:`plan`); from within a few mm of it the task is laid out from the
held pose itself, as it always was. A START that carries the task's object positions
(``task_command_t.objects``) moves the anchor so that each offset keeps its tuned relation to the
object (``TaskTrajectory.object_at``, :mod:`rt_controller.object_layout`). Between
consecutive waypoints the reference follows a minimum-jerk profile (zero velocity and acceleration at both ends), so every
segment end is a rest point: these ends are the **task boundaries** at which a pending gain set
may be applied. Grasp phases set the gripper to the gain set's "open" / "close" target, also along
a minimum-jerk profile. :data:`TRAJECTORIES` is keyed on the catalogue's
:class:`~lcm_types.tasks.TrajectoryName` (what the impedance database's ``trajectory`` field names).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np

from lcm_types.joints import Arm
from lcm_types.tasks import TrajectoryName
from rt_controller.connect import CONNECT_SEGMENT, ConnectLeg

__all__ = ["TRAJECTORIES", "RefSample", "Segment", "TaskPlan", "TaskTrajectory", "closes_gripper", "min_jerk", "plan", "sample"]

Grip = Literal["open", "close"] | None
_ZERO: Final = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Segment:
    """One phase of a task.

    Attributes:
        name: e.g. "approach", "contact", "action", "retreat".
        duration: [s] nominal duration (scaled by ``trajectory_time_scale``).
        offset: per moving arm, end waypoint relative to the start pose, [m] world axes.
        gripper: per arm, gripper target reached at the segment end ("open"/"close"), or absent.
        tare: the segment ends with the hands at rest in free space just before a contact: the
            controller tares the force estimate there (its posture-dependent bias, several N across
            the placement region, cancels at a pose close to the contact's).
    """

    name: str
    duration: float
    offset: dict[Arm, tuple[float, float, float]]
    gripper: dict[Arm, Literal["open", "close"]]
    tare: bool = False


@dataclass(frozen=True)
class TaskTrajectory:
    """A task: the arms it moves and its segments, in order.

    ``object_at``: per arm, where the object that arm's segments act on (the grasped object, the
    surface followed, pressed or poked, the plate placed onto) stood, relative to the task anchor,
    when the offsets were tuned [m] world axes: its footprint centre (x, y at its centre, z the table
    top under it). A START that says where the object is (``task_command_t.objects``) lays the arm's
    segments out from the anchor ``object − object_at`` (:mod:`rt_controller.object_layout`): the
    offsets keep their tuned relation to the object wherever it stands.
    """

    name: TrajectoryName
    arms: tuple[Arm, ...]
    segments: tuple[Segment, ...]
    object_at: dict[Arm, tuple[float, float, float]] = field(default_factory=dict)

    def duration(self, time_scale: float = 1.0) -> float:
        """[s] Total duration."""
        return sum(s.duration for s in self.segments) * time_scale


@dataclass(frozen=True)
class RefSample:
    """The references at one instant.

    Attributes:
        x: hand reference positions, shape (2, 3) [m] (row = Arm).
        v: velocities, shape (2, 3) [m/s].
        a: accelerations, shape (2, 3) [m/s²].
        gripper: gripper targets, shape (2,) [rad].
        segment_index: index of the running segment (len(segments) once finished).
        progress: [0, 1] within the segment (1 once finished).
        done: the task has ended.
    """

    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    gripper: np.ndarray
    segment_index: int
    progress: float
    done: bool


def min_jerk(tau: float) -> tuple[float, float, float]:
    """Minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two τ-derivatives, τ in [0, 1]."""
    t = min(max(tau, 0.0), 1.0)
    s = t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
    ds = 30.0 * t * t * (1.0 - t) * (1.0 - t)
    dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
    return s, ds, dds


def _seg(name: str, duration: float, *, right: tuple[float, float, float] | None = None,
         left: tuple[float, float, float] | None = None, grip_right: Grip = None, grip_left: Grip = None,
         tare: bool = False) -> Segment:
    offset: dict[Arm, tuple[float, float, float]] = {}
    grip: dict[Arm, Literal["open", "close"]] = {}
    for arm, off, g in ((Arm.RIGHT, right, grip_right), (Arm.LEFT, left, grip_left)):
        if off is not None:
            offset[arm] = off
        if g is not None:
            grip[arm] = g
    return Segment(name, duration, offset, grip, tare)


_R = (Arm.RIGHT,)
# [m] y offset of the grasp lane (align .. hold of GRASP_LIFT) from the hand's start: the TCP passes
# at y = -0.174 + 0.030 = -0.144 m, 0.4 cm on the fixed jaw's side (-y) of the grasp slot's nominal
# y (-0.14 m, sim_bridge.scenes._GRASP_XY, ±1.5 cm). The open jaws are asymmetric: the fixed jaw's
# inner face lies 2.4 cm (at the TCP) to 3.0 cm (at its tip) on the -y side of the TCP, the open
# moving jaw 6-7.5 cm on the +y side. An object toward -y meets the fixed jaw's tip on its flank
# during the approach and is pushed forward out of the V of the jaws (lane 0.035: the 6 cm cup at
# 1.3 cm toward -y, grasp_rigid seeds 4 and 7, failed); a narrow egg toward +y slips out of the
# closing jaws instead (lane 0.025: grasp_fragile seeds 3, 4, 6, 7, the egg 1.6-2.3 cm toward +y of
# the lane, failed). Measured in force mode with scripts/force_rows.py, seeds 0-9: at 0.030
# grasp_fragile 0-9 and grasp_rigid 0-5, 8, 9 lift; grasp_rigid 7 (cup 0.8 cm toward -y of the lane)
# does not, and seed 6's bottle spawns intersecting the right wrist. (Those seeds placed the object
# up to 1.5 cm from the slot with the lane fixed; a START with the object's perceived position lays
# the lane out from it: ``object_at``.)
_GRASP_LANE_Y: Final = 0.030
# [m] The hand start the offsets were tuned from (the task anchor at the scenes' nominal arm pose,
# sim_bridge.scenes.NOMINAL_ARM_Q) and the table top: ``object_at`` is each tuned object position
# (its footprint centre, sim_bridge.scenes.SCENES) minus this.
_TUNED_ANCHOR: Final = {Arm.LEFT: (0.4207, 0.1742, 0.8777), Arm.RIGHT: (0.4207, -0.1742, 0.8777)}
_TABLE_Z: Final = 0.72


def _at(arm: Arm, x: float, y: float) -> dict[Arm, tuple[float, float, float]]:
    """``object_at`` of an object tuned at world (x, y) on the table, for ``arm``."""
    a = _TUNED_ANCHOR[arm]
    return {arm: (round(x - a[0], 4), round(y - a[1], 4), round(_TABLE_Z - a[2], 4))}


# Offsets fit the sim scenes (sim_bridge.scenes): the hands start ~16 cm above the table at
# (0.42, ±0.17, 0.88) m (the scenes' posture jitter keeps that point), pointing forward and 0.3 rad
# down; the task objects sit at x ≈ 0.28–0.36 m, y ≈ ±0.15 m (±1.5 cm), i.e. ~0.1 m behind and
# slightly inside the hands.
#
# Two facts set the numbers. (1) The impedance model (M ë + D ė + K e = M ẍ_ref, the paper's
# gains: ζ = D / 2√(KM) ≈ 0.35–0.7) lags and then overshoots every min-jerk move by roughly
# 6 M L / (K T²) … 3 M L / (D T²): a 7.5 cm move in 1.5 s at K 2, D 1 leaves |e_z| = 6 cm, in 3 s
# 2.5 cm. Vertical moves are therefore >= 2.5–3 s long, and the reference ends where the
# overshoot, not the reference, first meets a surface. (2) The joint servos are stiff: once in
# contact the hand pushes ~3–6 N per mm that the compliant target x_cmd lies past the surface, so
# contact targets are only a few mm past the measured contact height (follow_surface: the open
# jaw's tip touches the dome top at TCP z ≈ 0.801 m, the target is 0.785 m: 1.6 cm past it, so
# the compliant force mode, which yields at force_scale × K = 300 N/m above its 3 N dead band,
# still keeps contact (88-92 % of the action ticks, seeds 0-4; 0.789 m gave 80-86 %, seed 3 under
# the 80 % rule); peaks 6-7 N in force mode, 9-9.5 N in paper mode).
TRAJECTORIES: Final[dict[str, TaskTrajectory]] = {
    t.name: t
    for t in (
        # (1) follow the curved dome with the right hand: above it, onto it, 8 cm along its top
        # (y, its long axis; the open moving jaw, 7 cm inside the TCP, is what touches), back.
        TaskTrajectory(TrajectoryName.FOLLOW_SURFACE, _R, (
            _seg("approach", 3.0, right=(-0.08, 0.075, -0.065), tare=True),
            _seg("contact", 2.5, right=(-0.08, 0.075, -0.093)),
            _seg("action", 4.0, right=(-0.08, -0.005, -0.093)),
            _seg("lift", 1.5, right=(-0.08, -0.005, -0.05)),
            _seg("retreat", 2.0, right=_ZERO),
        ), _at(Arm.RIGHT, 0.34, -0.14)),
        # (2) press the held massage ball onto the cushion (gripper closed throughout).
        TaskTrajectory(TrajectoryName.APPLY_PRESSURE, _R, (
            _seg("approach", 2.5, right=(-0.12, 0.025, -0.04), grip_right="close", tare=True),
            _seg("contact", 1.5, right=(-0.12, 0.025, -0.075)),
            _seg("action", 3.0, right=(-0.12, 0.025, -0.10)),
            _seg("release", 1.5, right=(-0.12, 0.025, -0.04)),
            _seg("retreat", 2.5, right=_ZERO),
        ), _at(Arm.RIGHT, 0.30, -0.15)),
        # (3) bimanual placement: sauce bottle (left, taller) and egg (right) onto the plates, then
        # let go; the lift and retreat are slow (the right arm's K 2, D 1 is the least damped). The
        # left hand backs off the 19 cm bottle, closes its jaws and passes beside it (inside, -y):
        # going forward over or through it drags it over.
        TaskTrajectory(TrajectoryName.DUAL_PLACEMENT, (Arm.LEFT, Arm.RIGHT), (
            _seg("approach", 2.5, right=(-0.11, 0.0, -0.05), left=(-0.11, 0.0, -0.03), grip_right="close",
                 grip_left="close", tare=True),
            _seg("contact", 2.0, right=(-0.11, 0.0, -0.121), left=(-0.11, 0.0, -0.068)),
            _seg("release", 1.0, right=(-0.11, 0.0, -0.121), left=(-0.11, 0.0, -0.068), grip_right="open",
                 grip_left="open"),
            _seg("lift", 3.0, right=(-0.11, 0.0, -0.05), left=(-0.17, 0.0, -0.03), grip_left="close"),
            _seg("clear", 1.5, right=(-0.11, 0.0, -0.05), left=(-0.17, -0.065, -0.03)),
            _seg("retreat", 3.5, right=_ZERO, left=(-0.02, -0.065, -0.03)),
            _seg("return", 2.0, right=_ZERO, left=_ZERO, grip_left="open"),
        ), {**_at(Arm.LEFT, 0.31, 0.18), **_at(Arm.RIGHT, 0.31, -0.18)}),
        # (4) poke the tomato with the held fork: the tine tips are 0.116 m ahead of and 0.031 m
        # below the TCP, so the hand goes 0.177 m back to put them over the tomato, then ~1 cm into it.
        TaskTrajectory(TrajectoryName.TOOL_POKE, _R, (
            _seg("approach", 3.0, right=(-0.177, 0.04, -0.04), grip_right="close", tare=True),
            _seg("contact", 2.0, right=(-0.177, 0.04, -0.065)),
            _seg("action", 1.5, right=(-0.177, 0.04, -0.08)),
            _seg("withdraw", 1.5, right=(-0.177, 0.04, -0.04)),
            _seg("retreat", 3.0, right=_ZERO),
        ), _at(Arm.RIGHT, 0.36, -0.15)),
        # (5) grasp a tabletop object from behind (the hand points forward) and lift it; ends holding
        # it up. The jaws stay closed (narrow) while the hand goes up, out (-y) and back past the
        # objects (a sauce bottle is 19 cm tall) and only open behind them: wide open, the moving jaw
        # reaches 7 cm sideways. The grasp height (TCP 0.75 m) is 9 mm above the egg's centre, in
        # the lower half of the cup and bottle, and keeps the jaw tips 1 cm clear of the table.
        TaskTrajectory(TrajectoryName.GRASP_LIFT, _R, (
            _seg("clear", 1.2, right=(0.0, -0.035, 0.03), grip_right="close"),
            _seg("pregrasp", 3.0, right=(-0.21, -0.035, 0.03)),
            _seg("align", 1.5, right=(-0.21, _GRASP_LANE_Y, 0.03), grip_right="open"),
            _seg("descend", 3.0, right=(-0.21, _GRASP_LANE_Y, -0.098), tare=True),
            _seg("approach", 3.0, right=(-0.13, _GRASP_LANE_Y, -0.128)),
            _seg("grasp", 1.5, right=(-0.13, _GRASP_LANE_Y, -0.128), grip_right="close"),
            _seg("lift", 3.0, right=(-0.13, _GRASP_LANE_Y, -0.028)),
            _seg("hold", 1.0, right=(-0.13, _GRASP_LANE_Y, -0.028)),
        ), _at(Arm.RIGHT, 0.29, -0.14)),
        # (6) place the held ball on the plate and withdraw.
        TaskTrajectory(TrajectoryName.PLACE_SINGLE, _R, (
            _seg("approach", 2.5, right=(-0.12, 0.045, -0.05), grip_right="close", tare=True),
            _seg("contact", 2.0, right=(-0.12, 0.045, -0.115)),
            _seg("release", 1.0, right=(-0.12, 0.045, -0.115), grip_right="open"),
            _seg("lift", 1.5, right=(-0.12, 0.045, -0.05)),
            _seg("retreat", 2.0, right=_ZERO),
        ), _at(Arm.RIGHT, 0.30, -0.13)),
    )
}


@dataclass(frozen=True)
class TaskPlan:
    """A task laid out from a start pose: every segment's end points, precomputed once per task.

    A START away from the task anchor prefixes the task's segments with the legs of its connecting
    move (:mod:`rt_controller.connect`, each named ``"connect"``): ``names`` / ``n_connect`` say
    which segments are which.

    Attributes:
        traj: the task.
        t_end: [s] end time of each segment, shape (n,).
        duration: [s] each segment's duration, shape (n,).
        x_from: [m] hand positions at each segment start, shape (n, 2, 3).
        x_to: [m] hand positions at each segment end, shape (n, 2, 3).
        g_from: [rad] gripper targets at each segment start, shape (n, 2).
        g_to: [rad] gripper targets at each segment end, shape (n, 2).
        names: each segment's name, (n,): ``n_connect`` times ``"connect"``, then the task's.
        n_connect: how many of the first segments are the connecting move (0: none).
    """

    traj: TaskTrajectory
    t_end: np.ndarray
    duration: np.ndarray
    x_from: np.ndarray
    x_to: np.ndarray
    g_from: np.ndarray
    g_to: np.ndarray
    names: tuple[str, ...] = ()
    n_connect: int = 0

    def sample(self, t: float) -> RefSample:
        """References at ``t`` [s] since the task start (tick count × dt, never a clock)."""
        index = int(np.searchsorted(self.t_end, t, side="right"))
        if index >= len(self.t_end):
            zeros = np.zeros((2, 3))
            return RefSample(self.x_to[-1].copy(), zeros, zeros.copy(), self.g_to[-1].copy(), index, 1.0, True)
        T = float(self.duration[index])
        tau = (t - (float(self.t_end[index]) - T)) / T
        s, ds, dds = min_jerk(tau)
        x0 = self.x_from[index]
        delta = self.x_to[index] - x0
        g0 = self.g_from[index]
        return RefSample(x=x0 + delta * s, v=delta * (ds / T), a=delta * (dds / (T * T)),
                         gripper=g0 + (self.g_to[index] - g0) * s, segment_index=index, progress=max(tau, 0.0),
                         done=False)


def closes_gripper(traj: TaskTrajectory, arm: Arm) -> bool:
    """Whether any segment of ``traj`` closes ``arm``'s gripper (a grasp, or holding an object)."""
    return any(seg.gripper.get(arm) == "close" for seg in traj.segments)


def plan(
    traj: TaskTrajectory,
    *,
    start: np.ndarray,
    gripper_start: np.ndarray,
    gripper_open: np.ndarray,
    gripper_close: np.ndarray,
    time_scale: float = 1.0,
    connect: Sequence[ConnectLeg] = (),
) -> TaskPlan:
    """Lay ``traj`` out from the hand start pose, after the legs of a connecting move if any.

    Args:
        traj: the task.
        start: hand start positions, shape (2, 3) [m] (where the task's offsets are from: with a
            connecting move, where its last leg ends).
        gripper_start: gripper targets at the start, shape (2,) [rad] (held through the connecting move).
        gripper_open: per-arm "open" targets, shape (2,) [rad].
        gripper_close: per-arm "close" targets, shape (2,) [rad].
        time_scale: multiplies every segment duration of the task (not the connecting move's, which
            come from its speed and acceleration limits).
        connect: the connecting move's legs (:func:`rt_controller.connect.plan_connect`), run first,
            each a segment named ``"connect"``; empty: none (the plan is what it always was).

    Returns:
        The plan; arms the task does not move hold their start position.
    """
    # On Python floats (the same one addition per value as numpy's, so the same bits), arrays at the
    # end: numpy's per-call cost on 3 values made this ~75 us of the task's first tick.
    base: list[list[float]] = np.asarray(start, dtype=float).tolist()
    g_open = np.asarray(gripper_open, dtype=float).tolist()
    g_close = np.asarray(gripper_close, dtype=float).tolist()
    wp, grip = [row[:] for row in base], np.asarray(gripper_start, dtype=float).tolist()
    x_from: list[object] = [leg.x_from_world for leg in connect]
    x_to: list[object] = [leg.x_to_world for leg in connect]
    g_from: list[list[float]] = [grip[:] for _ in connect]
    g_to: list[list[float]] = [grip[:] for _ in connect]
    for seg in traj.segments:
        x_from.append([row[:] for row in wp])
        g_from.append(grip[:])
        for arm, off in seg.offset.items():
            b = base[arm]
            wp[arm] = [b[0] + off[0], b[1] + off[1], b[2] + off[2]]
        for arm, g in seg.gripper.items():
            grip[arm] = g_open[arm] if g == "open" else g_close[arm]
        x_to.append([row[:] for row in wp])
        g_to.append(grip[:])
    duration = np.array([*(leg.duration_s for leg in connect), *(seg.duration * time_scale for seg in traj.segments)])
    names = (CONNECT_SEGMENT,) * len(connect) + tuple(seg.name for seg in traj.segments)
    return TaskPlan(traj, np.cumsum(duration), duration, np.array(x_from, dtype=float), np.array(x_to, dtype=float),
                    np.array(g_from, dtype=float), np.array(g_to, dtype=float), names=names, n_connect=len(connect))


def sample(
    traj: TaskTrajectory,
    t: float,
    *,
    start: np.ndarray,
    gripper_start: np.ndarray,
    gripper_open: np.ndarray,
    gripper_close: np.ndarray,
    time_scale: float = 1.0,
) -> RefSample:
    """References of ``traj`` at time ``t`` [s] since its start (see :func:`plan` for the arguments)."""
    return plan(traj, start=start, gripper_start=gripper_start, gripper_open=gripper_open,
                gripper_close=gripper_close, time_scale=time_scale).sample(t)
