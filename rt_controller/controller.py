"""The controller's update: a pure discrete step x_{k+1} = f(k, x_k, u_k), no clock, no I/O.

:meth:`Controller.step` takes the tick index and the raw LCM bytes received since the previous
tick (per input channel) and returns the joint command and the status to publish. It reads as a
recipe (franka ``update()`` style):

    consume inputs (state, then gain sets, then task commands: a fixed order, so a replay that
    feeds the same bytes to the same ticks reproduces the same commands bit for bit)
    → safety gate (no state yet / non-finite / robot fault / stale → hold the last safe command)
    → seed from the measured pose after start or a hold (no jump)
    → gain transition toward the target (Kronander–Billard rate limit, checked every tick)
    → reference x_ref from the task trajectory (segment ends = task boundaries: pending gains apply)
    → compliant target x_cmd = x_ref − e_c → workspace clip → IK → joint limits − margin → slew
    → gravity feed-forward → joint command; then advance the impedance model one tick.

External force (:mod:`rt_controller.wrench`, :mod:`rt_controller.force_feedback`): every tick with a
valid state the momentum observer turns ``tau_est`` into F_ext per hand (published as
``arm_status_t.F_ext``). During a task, F = F_ext − F_ext at the task start (the tare: a held
object's weight and the estimator's bias at rest) drives the model in ``impedance_mode = "force"``
(after a dead band) and is checked against the arm's force limit in both modes: over the limit the
command backs off along F (``force_limited``); over it for ``force_hold_s`` → hold.

Behaviour before the first valid state: ``MODE_WAIT_STATE``, no joint command is published (the
robot side keeps its own safe posture), status only. On the first valid state the reference, the
impedance model and the IK seed are latched from the measured pose (franka ``starting()``).

Hold rules (always on): a second ``G1_STATE`` publisher (two seq streams interleave, at any time:
:class:`lcm_types.publisher_watch.PublisherWatch`; a state that is neither of the adopted robot
side's stream nor an exact re-send is refused), a non-finite state, a robot-side fault flag, no valid state for
``stale_timeout_s`` (real-time mode), an IK failure or any non-finite computed value → the
command is the last safe joint target (``MODE_HOLD``, zero velocity), the running task is
aborted, ``fault_reason`` says why. When the cause clears, the controller re-seeds from the
measured pose (as at start) and goes idle; the first command after the hold moves at most one
slew step from the held target. The gripper target and effort limit are kept through every hold
(a hold keeps the grasp). After a stale period, state ``seq`` may restart (bridge restart); a
restart is also noticed without a gap (a confirmed re-based seq stream, :mod:`rt_controller.input_gate`)
and then command and gripper target are re-seeded from the new measured state (no jump from the old pose).

Freshness before content, on every input: seq (and, for gain sets / task commands, utime) must lie
in a bounded window after the last *accepted* message (:class:`~rt_controller.input_gate.SeqGate`);
a message out of it is rejected before its content is looked at, and only accepted messages advance
the window (a refused START does not). The operator's STOP is honoured even out of the window.

Gain sets (see :mod:`rt_controller.gains` for validation): an accepted set becomes *pending*; it is
applied when no task runs, at a task start, or at the next segment end; pending sets expire after
``pending_max_age_s``. Gripper targets and the per-arm gripper effort limit (min of the configured
``gripper_effort_max`` and the gain set's ``gripper_effort_max_nm`` when > 0) are those of the gain
set in force when the task starts; they stay latched after the task ends (an object still in the
jaws keeps its gentle limit) until the next task start.
An out-of-distribution or default gain set is rejected, drops any pending set and blocks task
starts until an in-distribution set is accepted; a task start also needs a retrieved gain set
(active or pending) unless ``allow_default_gains_start``. An interpolated set is accepted only
with ``accept_interpolated`` (else it is treated as out of distribution). A start is refused, with
the reason published, when the set flags an arm ``gripper_below_floor`` (unknown object) and the
trajectory closes that arm's gripper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from g1_description import GRIPPER_Q_MAX
from g1_description.robot import NUM_ARM_JOINTS
from lcm_types import arm_status_t, channels, controller_status_t, joint_command_t, robot_state_t, task_command_t
from lcm_types.codec import decode
from lcm_types.errors import ContractError
from lcm_types.joints import Arm, ArmJoint
from lcm_types.publisher_watch import PublisherWatch, state_plausibility
from lcm_types.text_limits import clip_text
from rt_controller.config import ControllerConfig
from rt_controller.force_feedback import deadband, force_limit_step, model_input
from rt_controller.gain_schedule import StabilityCheck, kb_margin, transition_step
from rt_controller.gains import GainSet, GainSetError, validate_gain_content
from rt_controller.ik import DlsIk
from rt_controller.impedance import ImpedanceState, ZohDiscretisation, discretise, impedance_step, virtual_force
from rt_controller.input_gate import STATE_SEQ_WINDOW, GateVerdict, SeqGate
from rt_controller.model import ArmModel
from rt_controller.rotational import RotationalImpedance
from rt_controller.safety import clip_workspace, first_non_finite, joint_target_bounds, slew_limit
from rt_controller.trajectories import TRAJECTORIES, TaskPlan, TaskTrajectory, closes_gripper, plan
from rt_controller.wrench import ObserverState, WrenchEstimator

__all__ = ["Controller", "TickInputs", "TickOutput"]

_Msg = TypeVar("_Msg")


def _freeze(*arrays: np.ndarray) -> None:
    """Make arrays read-only: an in-place write then raises instead of silently going stale."""
    for a in arrays:
        a.flags.writeable = False


def _blank(cls: type[_Msg]) -> _Msg:
    """A message object without its generated ``__init__`` (which fills every array with zeros only
    for us to overwrite them): the caller sets every slot; a missed one fails ``encode()`` loudly."""
    return cls.__new__(cls)

_MODE = controller_status_t

# [rad] After a hold, a measured pose farther than this from the held target means the robot did not
# hold it (restarted, went limp): re-seed the command from the measured pose rather than slew from a
# target the robot is not at (the first command would otherwise be that far from the real pose).
_RESEED_TOLERANCE = 0.1
_WRIST = {ArmJoint.left_wrist_roll_joint, ArmJoint.left_wrist_pitch_joint, ArmJoint.left_wrist_yaw_joint,
          ArmJoint.right_wrist_roll_joint, ArmJoint.right_wrist_pitch_joint, ArmJoint.right_wrist_yaw_joint}


@dataclass(frozen=True)
class TickInputs:
    """Raw LCM payloads received since the previous tick, per input channel, in arrival order."""

    states: Sequence[bytes] = ()
    gain_sets: Sequence[bytes] = ()
    task_commands: Sequence[bytes] = ()


@dataclass(frozen=True)
class TickOutput:
    """What one tick publishes.

    Attributes:
        command: the joint command, or ``None`` before the first valid state.
        status: the controller status (published every tick).
    """

    command: joint_command_t | None
    status: controller_status_t


class Controller:
    """The 50 Hz cartesian impedance + IK controller of both G1 arms.

    Args:
        cfg: configuration.
        model: the arm model (built from :mod:`g1_description` when omitted).
    """

    def __init__(self, cfg: ControllerConfig | None = None, model: ArmModel | None = None) -> None:
        self.cfg = cfg = cfg or ControllerConfig()
        self.model = model or ArmModel()
        self.q_lo, self.q_hi = joint_target_bounds(self.model.q_lower, self.model.q_upper, cfg.joint_limit_margin)
        self.ik = DlsIk(self.model, self.q_lo, self.q_hi, damping=cfg.ik_damping, rot_weight=cfg.ik_rot_weight,
                        iterations=cfg.ik_iterations, posture_gain=cfg.ik_posture_gain)
        self.dt = cfg.dt_nominal
        self.M = np.asarray(cfg.mass)
        self.M6 = np.tile(self.M, 2)
        self.ws_lo = np.asarray(cfg.workspace_lo)
        self.ws_hi = np.asarray(cfg.workspace_hi)
        self.kp = np.array([cfg.kp_wrist if j in _WRIST else cfg.kp_shoulder_elbow for j in ArmJoint])
        self.kd = np.array([cfg.kd_wrist if j in _WRIST else cfg.kd_shoulder_elbow for j in ArmJoint])
        self.slew_step = cfg.slew_rate_max * self.dt  # [rad/tick]
        self._default_K = np.tile(np.asarray(cfg.default_K), (2, 1))
        self._default_D = np.tile(np.asarray(cfg.default_D), (2, 1))
        self._disc_cache: dict[bytes, ZohDiscretisation] = {}
        self._disc_last: tuple[np.ndarray, np.ndarray, ZohDiscretisation] | None = None  # gains of the last lookup
        self._zeros23 = np.zeros((2, 3))
        self._zeros23.flags.writeable = False  # shared by every idle tick: must never be written
        self._zeros14 = np.zeros(NUM_ARM_JOINTS)
        self._zeros14.flags.writeable = False
        self._kp_list, self._kd_list = self.kp.tolist(), self.kd.tolist()  # constant: converted once
        # --- inputs and counters
        self.state: robot_state_t | None = None  # last valid state
        self.state_tick = -1
        self.state_rx = self.gain_rx = self.task_rx = 0
        self.state_watch = PublisherWatch(channels.ROBOT_STATE)  # a second G1_STATE publisher, at any time
        self.rejected_count = self.stale_count = self.fault_count = 0
        self.last_rejection_reason = ""
        self.last_rejection_utime = -1
        self.last_fault_reason = ""
        # --- gains
        self.K = self._default_K.copy()
        self.D = self._default_D.copy()
        self.K_target, self.D_target = self.K.copy(), self.D.copy()
        _freeze(self.K, self.D)  # applied gains are replaced, never written: _disc keys on their identity
        self._in_transition = False  # K, D differ from their targets
        self._steady_check: StabilityCheck | None = None  # the condition for constant gains (cached)
        self.active: GainSet | None = None
        self.pending: GainSet | None = None
        self.pending_tick = -1
        # Freshness windows (rt_controller.input_gate): checked before content; only accepted messages advance them.
        self.gain_gate = SeqGate("gain set")
        self.task_gate = SeqGate("task command")
        self.state_gate = SeqGate("robot state", seq_window=STATE_SEQ_WINDOW, utime_window=None)
        self.ood_latched = False
        self.robot_restarts = 0
        self._robot_restarted = False  # a state re-based the stream (bridge restart): re-seed from it
        # --- task and reference
        self.task: TaskTrajectory | None = None
        self.task_start_tick = 0
        self.plan: TaskPlan | None = None
        self.grip_open = np.full(2, cfg.gripper_default_open)
        self.grip_close = np.full(2, cfg.gripper_default_close)
        self.grip_effort = np.full(2, cfg.gripper_effort_max)  # [N m] per-arm effort limit sent
        self.segment_index = -1
        self.segment_progress = 0.0
        self.x_hold = np.zeros((2, 3))
        self.R_ref = np.tile(np.eye(3), (2, 1, 1))
        self.q_rest = np.zeros(NUM_ARM_JOINTS)  # [rad] IK null-space rest posture (latched at seeding)
        self.e = np.zeros((2, 3))  # impedance model error e_c = x_ref - x_cmd [m], at the current tick
        self.de = np.zeros((2, 3))  # [m/s]
        # --- external force (estimated from tau_est) and force limits
        self.wrench = WrenchEstimator(self.model, dt=self.dt, tau_s=cfg.wrench_tau_s, damping=cfg.wrench_damping,
                                      friction_nm=cfg.wrench_friction_nm, friction_v_s=cfg.wrench_friction_v_s,
                                      band_nm=cfg.wrench_band_nm, band_stick=cfg.wrench_band_stick)
        self._observer: ObserverState | None = None  # None: latch on the next state
        self.rot = RotationalImpedance(cfg)  # issue 12 item 5: optional K_rot / D_rot (rt_controller.rotational)
        self.tau_ext: np.ndarray | None = None  # [N m] friction-corrected joint residual of the last estimate
        self.F_ext = np.zeros((2, 3))  # [N] estimate at the current tick, world frame
        self.F_tare = np.zeros((2, 3))  # [N] F_ext at the task start
        self.F_max = np.full(2, cfg.force_max_default_n)  # [N] limit per arm of the running task
        self.force_offset = np.zeros((2, 3))  # [m] back-off of x_cmd along F while over the limit
        self.force_limited = np.zeros(2, dtype=bool)
        self.force_limited_ticks = np.zeros(2, dtype=np.int64)  # consecutive ticks over the limit
        self.force_limit_count = 0  # ticks any arm spent over its limit since start
        self._force_hold_ticks = max(1, math.ceil(cfg.force_hold_s / self.dt - 1e-9))
        # --- command
        self.needs_seed = True
        self.holding = False
        self.q_cmd: np.ndarray | None = None  # last safe command sent [rad]
        self.gripper_cmd = np.zeros(2)

    # ------------------------------------------------------------------------------------ inputs
    def _measured(self) -> robot_state_t:
        """The last valid state (only called once one arrived)."""
        if self.state is None:  # pragma: no cover - guarded by step()
            raise RuntimeError("no robot state yet")
        return self.state

    @property
    def last_gain_seq(self) -> int:
        """Seq of the last accepted gain set (-1 before the first)."""
        return -1 if self.gain_gate.last_seq is None else self.gain_gate.last_seq

    @property
    def last_task_seq(self) -> int:
        """Seq of the last accepted task command (-1 before the first)."""
        return -1 if self.task_gate.last_seq is None else self.task_gate.last_seq

    def _reject(self, tick: int, reason: str) -> None:
        self.rejected_count += 1
        self.last_rejection_reason = clip_text(reason)  # a message's 1 MB string is never echoed whole
        self.last_rejection_utime = self._utime(tick)

    def _utime(self, tick: int) -> int:
        return round(tick * self.dt * 1e6)

    def _watch_state_publishers(self, tick: int, payloads: Sequence[bytes]) -> tuple[list[tuple[robot_state_t, bool]], str]:
        """Decode the state payloads; return those of the robot side's stream and, while one is seen,
        why a second publisher is assumed.

        Only a payload that decodes under the contract is a message of some publisher: garbage (even
        with the state's fingerprint) is rejected with its reason and never reaches the watch, so a
        flood cannot fake a second publisher; nor can random bytes that happen to decode: a state with
        a joint value beyond any G1 joint is rejected here, a non-finite one skips the watch (it is no
        evidence of a publisher) and only the freshness gate decides whether it forces a hold. Every
        other decoded ``robot_state_t`` goes through
        :class:`lcm_types.publisher_watch.PublisherWatch`: one that is neither of the adopted robot
        side's seq stream nor an exact re-send is refused here (a spoofed or second robot side); a
        restarted one is adopted after three states, and that state is marked as a restart for the
        freshness gate. While a second publisher is seen no state is used at all (the controller holds).
        """
        kept: list[tuple[robot_state_t, bool]] = []
        for data in payloads:
            try:
                msg = decode(channels.ROBOT_STATE, data)
            except ContractError as exc:
                self.state_rx += 1
                self._reject(tick, f"robot state rejected: {exc}")
                continue
            kind = state_plausibility(msg.q, msg.dq)
            if kind == "implausible":
                self.state_rx += 1
                self._reject(tick, f"robot state seq {msg.seq} rejected: a joint value beyond any G1 arm joint")
                continue
            if kind == "non-finite":  # no evidence of a publisher; the freshness gate decides whether it holds
                kept.append((msg, False))
                continue
            seen = self.state_watch.observe(msg.seq, data)
            if seen.accepted or seen.duplicate:
                kept.append((msg, seen.adopted_new))
            else:
                self.state_rx += 1
                self._reject(tick, f"robot state seq {msg.seq} not from the adopted robot side's seq stream")
        second = self.state_watch.second_publisher
        return ([], second) if second else (kept, "")

    def _consume_states(self, tick: int, states: Sequence[tuple[robot_state_t, bool]]) -> str | None:
        """Keep the newest valid state; return a reason when the newest fresh message was non-finite.

        ``states`` are decoded states of the robot side's stream, each with whether the publisher
        watch just adopted a restarted stream with it. Freshness comes before content: a non-finite
        state with an old seq is rejected as old and forces nothing. After a stale gap the next state
        re-syncs the stream whatever its seq (the bridge may have restarted); a state that re-bases
        the stream with a seq that is not after the last one (a gap re-sync, a restart the publisher
        watch adopted, or a confirmed restart, :mod:`rt_controller.input_gate`) marks a robot-side
        restart: the controller re-seeds from that state (no jump from the old pose).
        """
        bad: str | None = None
        resync = self.state is not None and tick - self.state_tick >= self.cfg.stale_ticks
        gate = self.state_gate
        for msg, adopted_new in states:
            self.state_rx += 1
            verdict = gate.check(msg.seq)
            if (resync or adopted_new) and not verdict.ok:
                verdict = GateVerdict(True, restart=True)
            if not verdict.ok:
                gate.note_out_of_window(msg.seq)
                self._reject(tick, f"{verdict.reason}; state ignored")
                continue
            where = first_non_finite(q=msg.q, dq=msg.dq, gripper_q=msg.gripper_q, gripper_dq=msg.gripper_dq)
            if where is not None:
                bad = f"non-finite robot state seq {msg.seq}: {where}"
                self._reject(tick, bad)
                continue
            if verdict.restart and self.state is not None and msg.seq <= self.state.seq:
                self._robot_restarted = True
                self.robot_restarts += 1
            gate.commit(msg.seq, restart=verdict.restart and self.state is not None)
            self.state, self.state_tick, bad, resync = msg, tick, None, False
        return bad

    def _consume_gain_sets(self, tick: int, payloads: Sequence[bytes]) -> None:
        for data in payloads:
            self.gain_rx += 1
            try:
                msg = decode(channels.GAIN_SET, data)
            except ContractError as exc:
                self._reject(tick, f"gain set rejected: {exc}")
                continue
            verdict = self.gain_gate.check(msg.seq, msg.utime)  # freshness before content
            if not verdict.ok:
                self.gain_gate.note_out_of_window(msg.seq, msg.utime)
                self._reject(tick, f"{verdict.reason}; gain set ignored")
                continue
            try:
                gs = validate_gain_content(msg, self.cfg)
            except GainSetError as exc:
                self._reject(tick, str(exc))
                if exc.out_of_distribution:  # a fresh "no task for this scene" report: accepted as such
                    self.gain_gate.commit(msg.seq, msg.utime, restart=verdict.restart)
                    self.pending, self.ood_latched = None, True
                continue
            self.gain_gate.commit(gs.seq, gs.utime, restart=verdict.restart)
            self.pending, self.pending_tick, self.ood_latched = gs, tick, False
        if self.pending is not None and tick - self.pending_tick > self.cfg.pending_max_age_ticks:
            self._reject(tick, f"gain set {self.pending.seq} expired: no task boundary within "
                               f"{self.cfg.pending_max_age_s:g} s")
            self.pending = None
        if self.pending is not None and self.task is None:
            self._apply_pending()  # idle counts as a task boundary

    def _apply_pending(self) -> None:
        gs = self.pending
        if gs is None:
            return
        self.active, self.pending = gs, None
        for arm in Arm:
            entry = gs.arms.get(arm)
            self.K_target[arm] = entry.K if entry is not None else self._default_K[arm]
            self.D_target[arm] = entry.D if entry is not None else self._default_D[arm]
        self._in_transition, self._steady_check = True, None

    def _consume_task_commands(self, tick: int, payloads: Sequence[bytes]) -> None:
        for data in payloads:
            self.task_rx += 1
            try:
                msg = decode(channels.TASK_COMMAND, data)
            except ContractError as exc:
                self._reject(tick, f"task command rejected: {exc}")
                continue
            verdict = self.task_gate.check(msg.seq, msg.utime)  # freshness before content
            if msg.command == task_command_t.COMMAND_STOP:
                # Stopping only ever holds the pose, so a STOP is honoured even outside the window
                # (a lock-out must never disarm the operator's STOP); only a fresh one advances the gate.
                if verdict.ok:
                    self.task_gate.commit(msg.seq, msg.utime, restart=verdict.restart)
                else:
                    self.task_gate.note_out_of_window(msg.seq, msg.utime)
                if self.task is not None:
                    self._end_task(tick, abort=True)
                continue
            if not verdict.ok:
                self.task_gate.note_out_of_window(msg.seq, msg.utime)
                self._reject(tick, f"{verdict.reason}; task command ignored")
                continue
            if msg.command == task_command_t.COMMAND_START:
                reason = self._start_refusal(msg)
                if reason is not None:  # refused: the stored seq does not advance
                    self._reject(tick, f"task command {msg.seq} START {clip_text(repr(msg.trajectory), 80)} "
                                       f"refused: {reason}")
                else:
                    self.task_gate.commit(msg.seq, msg.utime, restart=verdict.restart)
                    self._start_task(tick, TRAJECTORIES[msg.trajectory])
            else:
                self._reject(tick, f"task command {msg.seq}: unknown command {msg.command}")

    def _start_refusal(self, msg: task_command_t) -> str | None:
        if msg.trajectory not in TRAJECTORIES:
            return f"unknown trajectory; known {sorted(TRAJECTORIES)}"
        if self.task is not None:
            return f"task {self.task.name!r} is running (send STOP first)"
        if self.holding or self.state is None:
            return "controller is holding or has no robot state"
        if self.ood_latched:
            return "the last gain set was out of distribution / default (scene not recognised)"
        candidate = self.pending or self.active
        want = int(msg.gain_set_seq)
        if want >= 0:
            if candidate is None or candidate.seq != want:
                have = -1 if candidate is None else candidate.seq
                return f"gain set {want} is not the accepted one (newest accepted: {have})"
            if candidate.trajectory and candidate.trajectory != msg.trajectory:
                return f"gain set {want} was retrieved for {candidate.trajectory!r}"
        if candidate is None and not self.cfg.allow_default_gains_start:
            return "no retrieved gain set accepted yet (controller defaults do not start tasks)"
        if candidate is not None:
            traj = TRAJECTORIES[msg.trajectory]
            for arm, entry in sorted(candidate.arms.items()):
                if entry.gripper_below_floor and closes_gripper(traj, arm):
                    return (f"{arm.name} arm has no gripper entry (object unknown to the gripper database, stage 2 "
                            f"below its floor) and {msg.trajectory!r} closes that gripper")
        return None

    # ------------------------------------------------------------------------------ references
    def _reference(self, tick: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x_ref, v_ref, a_ref (2, 3), gripper (2,)) of the running regime at ``tick``."""
        if self.task is None:
            z = self._zeros23
            return self.x_hold, z, z, self.gripper_cmd
        if self.plan is None:  # pragma: no cover - a task always has a plan
            raise RuntimeError("task without a plan")
        s = self.plan.sample((tick - self.task_start_tick) * self.dt)
        if s.segment_index != self.segment_index:  # a segment ended: a task boundary
            self.segment_index = s.segment_index
            self._apply_pending()
        self.segment_progress = s.progress
        if s.done:
            self.x_hold = s.x.copy()
            self.gripper_cmd = s.gripper.copy()
            self.task, self.segment_index = None, -1
        return s.x, s.v, s.a, s.gripper

    def _rebase(self, x_old: np.ndarray, v_old: np.ndarray, x_new: np.ndarray, v_new: np.ndarray) -> None:
        """Switch the reference while keeping x_cmd and its velocity continuous."""
        x_cmd, v_cmd = x_old - self.e, v_old - self.de
        self.e, self.de = x_new - x_cmd, v_new - v_cmd

    def _start_task(self, tick: int, traj: TaskTrajectory) -> None:
        x_old, v_old, _, _ = self._reference(tick)
        self._apply_pending()  # a task start is a boundary
        if self.active is not None:
            for arm in Arm:
                entry = self.active.arms.get(arm)
                self.grip_open[arm] = entry.gripper_open if entry else self.cfg.gripper_default_open
                self.grip_close[arm] = entry.gripper_close if entry else self.cfg.gripper_default_close
                effort = self.cfg.gripper_effort_max
                if entry is not None and entry.gripper_effort > 0.0:
                    effort = min(effort, entry.gripper_effort)
                self.grip_effort[arm] = effort
                self.F_max[arm] = entry.F_max if entry is not None and entry.F_max > 0.0 else self.cfg.force_max_default_n
        self.F_tare = self.F_ext.copy()
        self.rot.start(self.active.arms if self.active is not None else {})  # rotational gains + moment tare
        self.force_offset = np.zeros((2, 3))
        self.force_limited_ticks = np.zeros(2, dtype=np.int64)
        pos, _ = self.model.fk(np.asarray(self._measured().q, dtype=np.float64))  # measured hand start pose
        self.task, self.task_start_tick, self.segment_index = traj, tick, -1
        self.plan = plan(traj, start=pos, gripper_start=self.gripper_cmd.copy(), gripper_open=self.grip_open,
                         gripper_close=self.grip_close, time_scale=self.cfg.trajectory_time_scale)
        x_new, v_new, _, _ = self._reference(tick)
        self._rebase(x_old, v_old, x_new, v_new)

    def _end_task(self, tick: int, *, abort: bool) -> None:
        x_old, v_old, _, grip = self._reference(tick)
        if self.task is None:  # it ended on its own this tick
            return
        self.x_hold, self.gripper_cmd = x_old.copy(), grip.copy()
        self.task, self.segment_index = None, -1
        self._apply_pending()
        self._rebase(x_old, v_old, self.x_hold, np.zeros((2, 3)))

    # ------------------------------------------------------------------------------------ step
    def _seed(self) -> None:
        """Latch reference, impedance model and IK seed from the measured pose (no jump).

        After a hold the joint command stays the held target, so the first command after it moves at
        most one slew step (the tick's own); the gripper target and effort stay what they were (a
        hold keeps the grasp). On the first state, after a robot-side restart, or when the robot is
        no longer near the held target (``reseed_tolerance``: it did not track it, e.g. it went limp
        under a fault), command and gripper target are re-seeded from the measured state instead:
        the slew limit then applies from where the robot really is.
        """
        q = np.minimum(np.maximum(np.asarray(self._measured().q, dtype=np.float64), self.q_lo), self.q_hi)
        pos, rot = self.model.fk(np.asarray(self._measured().q, dtype=np.float64))
        self.x_hold, self.R_ref, self.q_rest = pos, rot, q
        self.e, self.de = np.zeros((2, 3)), np.zeros((2, 3))
        self.force_offset = np.zeros((2, 3))
        self._observer = None
        self.rot.reset()
        self.task, self.segment_index = None, -1
        restarted, self._robot_restarted = self._robot_restarted, False
        if self.q_cmd is None or restarted or float(np.max(np.abs(q - self.q_cmd))) > _RESEED_TOLERANCE:
            self.gripper_cmd = np.clip(np.asarray(self._measured().gripper_q, dtype=np.float64), 0.0, GRIPPER_Q_MAX)
            self.q_cmd = q
        self.needs_seed = False

    def _disc(self, K: np.ndarray, D: np.ndarray) -> ZohDiscretisation:
        last = self._disc_last
        # Same (read-only) gain arrays as last tick: constant gains, same discretisation.
        if last is not None and last[0] is K and last[1] is D and not (K.flags.writeable or D.flags.writeable):
            return last[2]
        key = K.tobytes() + D.tobytes()
        disc = self._disc_cache.get(key)
        if disc is None:
            if len(self._disc_cache) > 512:  # transitions create many; keep the cache bounded
                self._disc_cache.clear()
            disc = self._disc_cache[key] = discretise(K.ravel(), D.ravel(), self.M6, self.dt)
        self._disc_last = (K, D, disc)
        return disc

    def step(self, tick: int, inputs: TickInputs) -> TickOutput:
        """Run one controller tick.

        Args:
            tick: tick index (increasing by one per call; time = tick × dt_nominal).
            inputs: payloads received since the previous tick.

        Returns:
            The command (``None`` before the first valid state) and the status.
        """
        cfg = self.cfg
        # 1. Inputs, in a fixed order: state, gain sets, task commands.
        states, second_publisher = self._watch_state_publishers(tick, inputs.states)
        nan_reason = self._consume_states(tick, states)
        # 2. Safety gate.
        fault = None
        if self.state is None:
            self._consume_gain_sets(tick, inputs.gain_sets)
            self._consume_task_commands(tick, inputs.task_commands)
            return TickOutput(None, self._status(tick, _MODE.MODE_WAIT_STATE, "", None))
        if second_publisher:
            fault = (_MODE.MODE_HOLD_FAULT, second_publisher)
        elif nan_reason is not None:
            fault = (_MODE.MODE_HOLD_FAULT, nan_reason)
        elif self.state.fault:
            fault = (_MODE.MODE_HOLD_FAULT, f"robot side fault: {self.state.fault_reason or 'unspecified'}")
        elif tick - self.state_tick >= cfg.stale_ticks:
            age_ms = (tick - self.state_tick) * self.dt * 1e3
            fault = (_MODE.MODE_HOLD_STALE, f"stale robot state: none valid for {age_ms:.0f} ms")
        if fault is not None:
            self._consume_gain_sets(tick, inputs.gain_sets)
            self._consume_task_commands(tick, inputs.task_commands)
            return self._hold(tick, *fault)
        if self.needs_seed or self.holding or self._robot_restarted:
            self.holding = False
            self._seed()
        self._consume_gain_sets(tick, inputs.gain_sets)
        self._consume_task_commands(tick, inputs.task_commands)
        # 3. Gains: one rate-limited transition step, Kronander-Billard checked on the change.
        K_prev, D_prev = self.K, self.D
        if self._in_transition or self._steady_check is None:
            self.K, self.D = transition_step(K_prev, D_prev, self.K_target, self.D_target, dt=self.dt,
                                             alpha=cfg.alpha, d_rate_max=cfg.d_rate_max,
                                             k_rise_fraction=cfg.k_rise_fraction)
            _freeze(self.K, self.D)
            stability = kb_margin(K_prev, D_prev, self.K, self.D, self.M, alpha=cfg.alpha, dt=self.dt)
            self._in_transition = not (np.array_equal(self.K, self.K_target) and np.array_equal(self.D, self.D_target))
            self._steady_check = None if self._in_transition else kb_margin(
                self.K, self.D, self.K, self.D, self.M, alpha=cfg.alpha, dt=self.dt)
        else:  # gains constant: the condition's value does not change from tick to tick
            stability = self._steady_check
        # 4. External force from tau_est; force limit (back off along F, hold when persistent).
        q_meas = np.asarray(self._measured().q, dtype=np.float64)
        x_meas, _, jac = self.model.jacobians(q_meas)
        F_drive = self._external_force(q_meas, jac)
        if np.any(self.force_limited_ticks >= self._force_hold_ticks):
            arm = int(np.argmax(self.force_limited_ticks))
            return self._hold(tick, _MODE.MODE_HOLD_FAULT,
                              f"force limit: {Arm(arm).name} |F_ext| {np.linalg.norm(F_drive[arm]):.1f} N > F_max "
                              f"{self.F_max[arm]:.1f} N for {cfg.force_hold_s:g} s")
        # 5. Reference and compliant target (the force limit's back-off added to the model's output).
        x_ref, v_ref, a_ref, gripper = self._reference(tick)
        x_cmd, clipped = clip_workspace(x_ref - self.e + self.force_offset, self.ws_lo, self.ws_hi)
        if clipped.any():  # no wind-up: the model rests on the box face
            self.e = x_ref - x_cmd + self.force_offset
            self.de = np.where(clipped, v_ref, self.de)
        # 6. IK -> limits -> slew.
        q_last = self.q_cmd
        if q_last is None:  # pragma: no cover - set by _seed()
            raise RuntimeError("no command to slew from")
        ik = self.ik.solve(q_last, x_cmd, self.rot.command(self.R_ref), q_rest=self.q_rest)
        if not ik.ok or np.any(ik.pos_residual > cfg.ik_fail_residual):
            return self._hold(tick, _MODE.MODE_HOLD_FAULT, f"IK failure: residual {np.round(ik.pos_residual, 4).tolist()} m")
        q_des = slew_limit(ik.q, q_last, self.slew_step)
        tau_ff = self.model.gravity(q_des)
        gripper = np.minimum(np.maximum(gripper, 0.0), GRIPPER_Q_MAX)  # np.clip without its dispatch cost
        if not math.isfinite(float(q_des.sum() + tau_ff.sum() + gripper.sum() + self.e.sum() + self.de.sum())):
            bad = first_non_finite(q_des=q_des, tau_ff=tau_ff, gripper=gripper, e=self.e, de=self.de)
            return self._hold(tick, _MODE.MODE_HOLD_FAULT, f"non-finite computed value: {bad or 'overflow'}")
        dq_des = (q_des - q_last) / self.dt
        self.q_cmd, self.gripper_cmd = q_des, gripper
        # 7. Telemetry on the measured pose: e = x_ref - x, de = v_ref - v (the paper's definition).
        v_meas = np.einsum("aij,aj->ai", jac[:, :3, :], np.asarray(self._measured().dq, dtype=np.float64).reshape(2, 7))
        e_meas, de_meas = x_ref - x_meas, v_ref - v_meas
        arms = self._arm_statuses(x_ref=x_ref, x_cmd=x_cmd, x=x_meas, e=e_meas, de=de_meas, margin=stability.margin,
                                  clipped=np.asarray(clipped.any(axis=1)), residual=ik.pos_residual)
        mode = _MODE.MODE_RUNNING if self.task is not None else _MODE.MODE_IDLE
        status = self._status(tick, mode, "", arms, stability.ok)
        command = self._command(tick, q_des, dq_des, tau_ff, joint_command_t.MODE_TRACK)
        # 8. Advance the impedance model to the next tick (exact ZOH of its input held over the tick:
        #    paper: ẍ_ref; force: w ẍ_ref − F / (s M)).
        a_in = (model_input(a_ref, F_drive, self.M, cfg.force_scale, cfg.force_ref_weight)
                if cfg.impedance_mode == "force" else a_ref)
        nxt = impedance_step(ImpedanceState(self.e.ravel(), self.de.ravel()), a_in.ravel(), self._disc(self.K, self.D))
        self.e, self.de = nxt.e.reshape(2, 3), nxt.de.reshape(2, 3)
        self.rot.advance(jac, self.tau_ext, self.F_ext, drive=cfg.impedance_mode == "force" and self.task is not None)
        return TickOutput(command, status)

    def _external_force(self, q: np.ndarray, jac: np.ndarray) -> np.ndarray:
        """Update F_ext from the measured state; advance the force limit; return the force that drives
        the model this tick ([N] (2, 3): tared, dead band removed; zero when no task runs)."""
        st = self._measured()
        dq = np.asarray(st.dq, dtype=np.float64)
        tau = np.asarray(st.tau_est, dtype=np.float64)
        if self._observer is None or not np.all(np.isfinite(tau)):
            self._observer = self.wrench.start(q, dq, np.nan_to_num(tau)) if np.all(np.isfinite(tau)) else None
            self.F_ext = np.zeros((2, 3))
        else:
            self._observer, est = self.wrench.update(self._observer, q, dq, tau, jac)
            self.F_ext, self.tau_ext = est.F_ext, est.tau_ext
        if self.task is None:
            self.force_limited[:] = False
            self.force_limited_ticks[:] = 0
            return self._zeros23
        F = self.F_ext - self.F_tare
        self.force_offset, self.force_limited = force_limit_step(self.force_offset, F, self.F_max,
                                                                 step=self.cfg.force_backoff_speed * self.dt)
        self.force_limited_ticks = np.where(self.force_limited, self.force_limited_ticks + 1, 0)
        self.force_limit_count += int(self.force_limited.any())
        return deadband(F, self.cfg.force_deadband_n)

    # ---------------------------------------------------------------------------------- outputs
    def _hold(self, tick: int, mode: int, reason: str) -> TickOutput:
        if not self.holding:
            self.fault_count += 1
        self.holding = True
        self.needs_seed = True
        if self.task is not None:
            self.task, self.segment_index = None, -1
        if mode == _MODE.MODE_HOLD_STALE:
            self.stale_count += 1
        self.last_fault_reason = reason
        if self.q_cmd is None:  # fault on the very first state: hold where the robot is
            self.q_cmd = np.minimum(np.maximum(np.asarray(self._measured().q, dtype=np.float64), self.q_lo), self.q_hi)
            self.gripper_cmd = np.clip(np.asarray(self._measured().gripper_q, dtype=np.float64), 0.0, GRIPPER_Q_MAX)
        command = self._command(tick, self.q_cmd, np.zeros(NUM_ARM_JOINTS), self.model.gravity(self.q_cmd),
                                joint_command_t.MODE_HOLD)
        return TickOutput(command, self._status(tick, mode, reason, None))

    def _command(self, tick: int, q_des: np.ndarray, dq_des: np.ndarray, tau_ff: np.ndarray,
                 mode: int) -> joint_command_t:
        cmd = _blank(joint_command_t)
        cmd.utime = self._utime(tick)
        cmd.seq = tick
        cmd.state_seq = self._measured().seq
        cmd.q_des = q_des.tolist()
        cmd.dq_des = dq_des.tolist()
        cmd.kp = list(self._kp_list)  # a fresh list per message: a caller may keep and change it
        cmd.kd = list(self._kd_list)
        cmd.tau_ff = tau_ff.tolist()
        cmd.gripper_q_des = self.gripper_cmd.tolist()
        cmd.gripper_effort_max = self.grip_effort.tolist()
        cmd.mode = mode
        return cmd

    def _arm_statuses(self, *, x_ref: np.ndarray, x_cmd: np.ndarray, x: np.ndarray, e: np.ndarray, de: np.ndarray,
                      margin: np.ndarray, clipped: np.ndarray, residual: np.ndarray) -> list[arm_status_t]:
        """Telemetry of both arms (arrays of shape (2, ...), row = Arm), converted to lists once."""
        F_virt = virtual_force(self.K, self.D, e, de)
        F_ext_l, F_max_l, limited_l = self.F_ext.tolist(), self.F_max.tolist(), self.force_limited.tolist()
        x_ref_l, x_cmd_l, x_l, e_l, de_l = x_ref.tolist(), x_cmd.tolist(), x.tolist(), e.tolist(), de.tolist()
        F_l, K_l, D_l, grip_l = F_virt.tolist(), self.K.tolist(), self.D.tolist(), self.gripper_cmd.tolist()
        margin_l, clipped_l, residual_l = margin.tolist(), clipped.tolist(), residual.tolist()
        arms = []
        for arm in (0, 1):  # Arm.LEFT, Arm.RIGHT
            s = _blank(arm_status_t)
            s.arm = arm
            s.x_ref, s.x_cmd, s.x = x_ref_l[arm], x_cmd_l[arm], x_l[arm]
            s.e, s.de, s.F_virt = e_l[arm], de_l[arm], F_l[arm]
            s.K, s.D = K_l[arm], D_l[arm]
            s.stability_margin = float(margin_l[arm])
            s.gripper_q_des = float(grip_l[arm])
            s.workspace_clipped = bool(clipped_l[arm])
            s.ik_residual = float(residual_l[arm])
            s.F_ext, s.F_max, s.force_limited = F_ext_l[arm], float(F_max_l[arm]), bool(limited_l[arm])
            arms.append(s)
        return arms

    def _status(self, tick: int, mode: int, fault_reason: str, arms: list[arm_status_t] | None,
                stability_ok: bool = True) -> controller_status_t:
        st = _blank(controller_status_t)
        st.utime = self._utime(tick)
        st.tick = tick
        st.run_id = 0  # filled in by the node
        st.state_seq = -1 if self.state is None else self.state.seq
        st.mode = mode
        st.task = self.task.name if self.task is not None else ""
        st.segment = self.task.segments[self.segment_index].name if self.task is not None else ""
        st.segment_index = self.segment_index if self.task is not None else -1
        st.segment_progress = float(self.segment_progress) if self.task is not None else 0.0
        st.active_gain_seq = -1 if self.active is None else self.active.seq
        st.pending_gain_seq = -1 if self.pending is None else self.pending.seq
        st.gain_transition = self._in_transition
        st.stability_ok = stability_ok
        st.overrun_count = 0  # filled in by the node (it owns the clock)
        st.stale_count = self.stale_count
        st.rejected_count = self.rejected_count
        st.last_rejection_reason = self.last_rejection_reason
        st.last_rejection_utime = self.last_rejection_utime
        st.fault_reason = fault_reason
        st.fault_count = self.fault_count
        st.last_fault_reason = self.last_fault_reason
        st.kb_alpha = self.cfg.alpha
        st.state_msgs_rx, st.gain_msgs_rx, st.task_msgs_rx = self.state_rx, self.gain_rx, self.task_rx
        st.arms = arms or []
        st.num_arms = len(st.arms)
        return st
