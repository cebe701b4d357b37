"""What the controller is doing (an explicit mode) and the hand reference that follows from it.

Modes (:class:`RunMode`): ``UNSEEDED`` before the first seeding from a measured pose; ``HOLDING``
after a hold, until the cause clears and the controller re-seeds; ``IDLE`` (the hands hold the
pose latched at seeding or where the last task ended); ``RUNNING`` a task. The task anchor
(``x_anchor_world``, :mod:`rt_controller.connect`) is latched by the first seeding and by the
re-seed after a robot-side restart, never by the re-seed after a hold, a STOP or a task's end; a
task runs from it, after the connecting move its START planned. Reference sampling is a
pure query (:meth:`TaskRunner.sample`); what follows from a sample — a segment ended (a task
boundary: pending gains apply), the task finished — is applied by :meth:`TaskRunner.advance`, which
reports it, so the caller acts on task boundaries explicitly.

Gripper targets and the per-arm gripper effort limit (min of the configured ``gripper_effort_max``
and the gain set's ``gripper_effort_max_nm`` when > 0) are those of the gain set in force when the
task starts; they stay latched after the task ends (an object still in the jaws keeps its gentle
limit) until the next task start. :func:`start_refusal` is the rule for whether a START may run.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lcm_types import task_command_t
from lcm_types.joints import Arm
from rt_controller.config import ControllerConfig
from rt_controller.connect import ConnectLeg
from rt_controller.gain_validation import GainSet
from rt_controller.kernels import segment_sample
from rt_controller.trajectories import TRAJECTORIES, RefSample, TaskPlan, TaskTrajectory, closes_gripper, plan

__all__ = ["Boundary", "RunMode", "TaskRunner", "sample_plan", "start_refusal"]


def sample_plan(p: TaskPlan, t: float) -> RefSample:
    """``p.sample(t)`` in one compiled call (:func:`rt_controller.kernels.segment_sample`: the segment
    lookup and its minimum-jerk references; tested bit-identical to :meth:`TaskPlan.sample`, the
    definition, on every tick of every task). Here, not in :mod:`rt_controller.trajectories`, so that
    the tools that only read the task table do not import numba."""
    x, v, a, g = np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3)), np.empty(2)
    index, progress = segment_sample(p.t_end, p.duration, p.x_from, p.x_to, p.g_from, p.g_to, float(t), x, v, a, g)
    if index >= len(p.t_end):  # the plan is over: the definition's own end sample
        return p.sample(t)
    return RefSample(x=x, v=v, a=a, gripper=g, segment_index=int(index), progress=progress, done=False)


class RunMode(enum.Enum):
    """The controller's mode (what a tick does with a valid state)."""

    UNSEEDED = "unseeded"  # no seeding yet: the next valid tick latches everything from the measured pose
    HOLDING = "holding"  # a hold is in force: re-seed once its cause clears
    IDLE = "idle"  # seeded, no task: the reference holds still
    RUNNING = "running"  # a task runs


@dataclass(frozen=True)
class Boundary:
    """What :meth:`TaskRunner.advance` found at a sample.

    Attributes:
        segment_ended: a new segment began (a task boundary: pending gains apply).
        finished: the task ended with this sample (the runner is idle at its end pose).
        task_began: the segment that began is the task's first after a connecting move (the hands
            are at rest at the anchor: the controller tares the force there, as at a START).
        tare: the segment that ended is one whose end is a free-space rest just before a contact
            (``Segment.tare``): the controller tares the force there too.
    """

    segment_ended: bool = False
    finished: bool = False
    task_began: bool = False
    tare: bool = False


_NO_BOUNDARY = Boundary()


def start_refusal(msg: task_command_t, *, task: TaskTrajectory | None, holding: bool, have_state: bool,
                  ood_latched: bool, candidate: GainSet | None, allow_default: bool) -> str | None:
    """Why a START may not run now (``None``: it may).

    Args:
        msg: the START.
        task: the running task, if any.
        holding: a hold is in force.
        have_state: a valid robot state has arrived.
        ood_latched: the last gain set was out of distribution / a default set.
        candidate: the gain set the task would run with (pending, else active).
        allow_default: ``allow_default_gains_start``.
    """
    if msg.trajectory not in TRAJECTORIES:
        return f"unknown trajectory; known {sorted(TRAJECTORIES)}"
    if task is not None:
        return f"task {task.name!r} is running (send STOP first)"
    if holding or not have_state:
        return "controller is holding or has no robot state"
    if ood_latched:
        return "the last gain set was out of distribution / default (scene not recognised)"
    return _gain_set_refusal(msg, candidate, allow_default)


def _gain_set_refusal(msg: task_command_t, candidate: GainSet | None, allow_default: bool) -> str | None:
    """Why the START's gain set (the one named, else the candidate or the defaults) may not run it."""
    want = int(msg.gain_set_seq)
    if want >= 0 and (candidate is None or candidate.seq != want):
        have = -1 if candidate is None else candidate.seq
        return f"gain set {want} is not the accepted one (newest accepted: {have})"
    # Named or not (gain_set_seq -1: "the one in force"), a set retrieved for another task never runs this one.
    if candidate is not None and candidate.trajectory and candidate.trajectory != msg.trajectory:
        return f"gain set {candidate.seq} was retrieved for {candidate.trajectory!r}, not {msg.trajectory!r}"
    if candidate is None and not allow_default:
        return "no retrieved gain set accepted yet (controller defaults do not start tasks)"
    if candidate is not None:
        traj = TRAJECTORIES[msg.trajectory]
        for arm, entry in sorted(candidate.arms.items()):
            if entry.gripper_below_floor and closes_gripper(traj, arm):
                return (f"{arm.name} arm has no gripper entry (object unknown to the gripper database, stage 2 "
                        f"below its floor) and {msg.trajectory!r} closes that gripper")
    return None


class TaskRunner:
    """The mode, the running task and the references of both hands (row = Arm).

    Args:
        cfg: configuration (gripper defaults, trajectory time scale).
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        self.dt = cfg.dt_nominal
        self.mode = RunMode.UNSEEDED
        self.task: TaskTrajectory | None = None  # set exactly while RUNNING
        self.plan: TaskPlan | None = None
        self.start_tick = 0
        self.segment_index = -1
        self.segment_progress = 0.0
        self.x_hold = np.zeros((2, 3))  # [m] where the hands rest when no task runs
        self.x_anchor_world = np.zeros((2, 3))  # [m] the task anchor: tasks are laid out from it
        self.n_connect = 0  # segments of the running plan that are its connecting move
        self.connecting = False  # the running segment is one of them
        self.R_ref = np.tile(np.eye(3), (2, 1, 1))  # hand orientation references (latched at seeding)
        self.grip_open = np.full(2, cfg.gripper_default_open)
        self.grip_close = np.full(2, cfg.gripper_default_close)
        self.grip_effort = np.full(2, cfg.gripper_effort_max)  # [N m] per-arm effort limit sent
        self._zeros23 = np.zeros((2, 3))
        self._zeros23.flags.writeable = False  # shared by every idle sample: must never be written

    @property
    def holding(self) -> bool:
        """A hold is in force."""
        return self.mode is RunMode.HOLDING

    @property
    def needs_seed(self) -> bool:
        """The next valid tick must seed from the measured pose (at start and after a hold)."""
        return self.mode is RunMode.UNSEEDED or self.mode is RunMode.HOLDING

    # ------------------------------------------------------------------------------ references
    def sample(self, tick: int, gripper_idle: np.ndarray) -> RefSample:
        """The references at ``tick`` (pure: changes nothing).

        Args:
            tick: the tick.
            gripper_idle: [rad] gripper targets when no task runs, shape (2,).
        """
        if self.task is None:
            z = self._zeros23
            return RefSample(self.x_hold, z, z, gripper_idle, -1, 0.0, False)
        if self.plan is None:  # pragma: no cover - a task always has a plan
            raise RuntimeError("task without a plan")
        return sample_plan(self.plan, (tick - self.start_tick) * self.dt)

    def advance(self, ref: RefSample) -> Boundary:
        """Take a sample of the running task as the current one: its segment, its progress, and the
        task's end when it is done (the hands then rest at its end pose)."""
        if self.task is None:
            return _NO_BOUNDARY
        ended = ref.segment_index != self.segment_index
        began = tare = False
        if ended:
            done = ref.segment_index - 1 - self.n_connect  # the task segment that just ended (< 0: none)
            tare = 0 <= done < len(self.task.segments) and self.task.segments[done].tare
            self.segment_index = ref.segment_index
            began = self.connecting and ref.segment_index >= self.n_connect
            self.connecting = ref.segment_index < self.n_connect
        self.segment_progress = ref.progress
        if ref.done:
            self.x_hold = ref.x.copy()
            self._idle()
            return Boundary(segment_ended=ended, finished=True, task_began=began, tare=tare)
        return Boundary(segment_ended=ended, task_began=began, tare=tare) if ended else _NO_BOUNDARY

    @property
    def segment_name(self) -> str:
        """The running segment's name (``"connect"`` during a connecting move; ``""`` when no task runs)."""
        if self.task is None or self.plan is None:
            return ""
        return self.plan.names[self.segment_index]

    # ----------------------------------------------------------------------------- transitions
    def seed(self, pos: np.ndarray, rot: np.ndarray, *, restarted: bool = False) -> None:
        """Latch the references on the measured hand poses ((2, 3) [m], (2, 3, 3)); idle.

        The task anchor is latched too on the first seeding and after a robot-side restart
        (``restarted``), not on the re-seed after a hold: it stays the pose the tasks were tuned from.
        """
        if restarted or self.mode is RunMode.UNSEEDED:
            self.x_anchor_world = np.array(pos, dtype=float)
        self.x_hold, self.R_ref = pos, rot
        self._idle()

    def hold(self) -> None:
        """A hold: any task is aborted; the next valid tick re-seeds."""
        self.task, self.segment_index = None, -1
        self.connecting = False
        self.mode = RunMode.HOLDING

    def stop(self, x_hold: np.ndarray) -> None:
        """End the running task here (the hands rest at ``x_hold``)."""
        self.x_hold = x_hold
        self._idle()

    def _idle(self) -> None:
        self.task, self.segment_index = None, -1
        self.connecting = False
        self.mode = RunMode.IDLE

    def start(self, tick: int, traj: TaskTrajectory, *, hand_start: np.ndarray, gripper_start: np.ndarray,
              active: GainSet | None, connect: Sequence[ConnectLeg] = ()) -> None:
        """Lay ``traj`` out from ``hand_start`` ((2, 3) [m]: the anchor, or the held hand poses when they are
        at it), after the legs of ``connect`` (its connecting move, from the held poses); latch ``active``'s
        gripper settings."""
        cfg = self.cfg
        if active is not None:
            for arm in Arm:
                entry = active.arms.get(arm)
                self.grip_open[arm] = entry.gripper_open if entry else cfg.gripper_default_open
                self.grip_close[arm] = entry.gripper_close if entry else cfg.gripper_default_close
                effort = cfg.gripper_effort_max
                if entry is not None and entry.gripper_effort > 0.0:
                    effort = min(effort, entry.gripper_effort)
                self.grip_effort[arm] = effort
        self.task, self.start_tick, self.segment_index = traj, tick, -1
        self.mode = RunMode.RUNNING
        self.plan = plan(traj, start=hand_start, gripper_start=gripper_start, gripper_open=self.grip_open,
                         gripper_close=self.grip_close, time_scale=cfg.trajectory_time_scale, connect=connect)
        self.n_connect = self.plan.n_connect
        self.connecting = self.n_connect > 0
