"""The controller's update: a pure discrete step x_{k+1} = f(k, x_k, u_k), no clock, no I/O.

:meth:`Controller.step` takes the tick index and the raw LCM bytes received since the previous
tick (per input channel) and returns the joint command and the status to publish. It reads as a
recipe (franka ``update()`` style), each step done by one part with one job:

    1. inputs, in a fixed order (state, then gain sets, then task commands: a replay that feeds
       the same bytes to the same ticks reproduces the same commands bit for bit)
       — :class:`~rt_controller.input_stage.InputStage` (decode + validate into typed inputs)
    2. safety gate (no state yet / second publisher / non-finite / robot fault / stale → hold the
       last safe command); seed from the measured pose after start or a hold (no jump)
       — :class:`~rt_controller.task_runner.TaskRunner` holds the mode (:class:`~rt_controller.task_runner.RunMode`)
    3. gain transition toward the target (Kronander–Billard rate limit, checked every tick)
       — :class:`~rt_controller.gain_switching.GainScheduler`
    4. external force from ``tau_est``; the force limit — :class:`~rt_controller.force_monitor.ForceMonitor`
    5. reference x_ref from the task plan (a START's connecting move, then the task; segment ends =
       task boundaries: pending gains apply) → compliant hand pose target x_cmd = x_ref − e_c
       (+ back-off) → workspace clip
       — :meth:`TaskRunner.sample` (pure) / :meth:`TaskRunner.advance`, :class:`~rt_controller.compliance.Compliance`
    6. IK → joint limits − margin → slew → gravity feed-forward — :class:`~rt_controller.joint_targets.JointTargets`
    7. telemetry and the joint command — :mod:`rt_controller.telemetry`
    8. advance the impedance model one tick — :class:`~rt_controller.compliance.Compliance`

External force (:mod:`rt_controller.wrench`, :mod:`rt_controller.force_feedback`): every tick with a
valid state the momentum observer turns ``tau_est`` into F_ext per hand (published as
``arm_status_t.F_ext``). During a task, F = F_ext − F_ext at the task start (the tare: a held
object's weight and the estimator's bias at rest) drives the model in ``impedance_mode = "force"``
(after a dead band) and is checked against the arm's force limit in both modes: over the limit the
command backs off along F (``force_limited``); over it for ``force_hold_s`` → hold.

Behaviour before the first valid state: ``MODE_WAIT_STATE``, no joint command is published (the
robot side keeps its own safe posture), status only. On the first valid state the reference, the
impedance model and the IK seed are latched from the measured pose (franka ``starting()``), and so
is the **task anchor** (:mod:`rt_controller.connect`): the hand pose the tasks were tuned from. A
robot-side restart latches it again; a hold's re-seed, a STOP or a task's end never move it.

Tasks start from wherever the hands are: a START away from the anchor (more than
``connect_tolerance``: after a STOP, a hold or a task that ends elsewhere) plans once a connecting
move from the held pose to the anchor (rise when below it, across, descend when above it; never
lower than the lower of its two ends; minimum-jerk legs within ``connect_speed_max`` /
``connect_accel_max``), run as the plan's first segments (named ``"connect"``: boundaries and
pending gain sets work as in the task), and the task is laid out from the anchor after it. During
the connecting move the force does not drive the impedance models (its limit still acts); at the
task's first segment the force is tared again (at rest at the anchor, as a START there would). A
START whose connecting move would leave the workspace box, is longer than ``connect_distance_max``
or that the IK cannot follow from the last command (``connect_reach_residual``) is refused with its
reason. At the anchor (the tuned start) the task is laid out from the held pose as before, bit for bit.

Hold rules (always on): a second ``G1_STATE`` publisher (two seq streams interleave, at any time:
:class:`runtime.publisher_watch.PublisherWatch`; a state that is neither of the adopted robot
side's stream nor an exact re-send is refused), a non-finite state, a robot-side fault flag, no valid state for
``stale_timeout_s`` (real-time mode), an IK failure or any non-finite computed value → the
command is the last safe joint target (``MODE_HOLD``, zero velocity), the running task is
aborted, ``fault_reason`` says why. When the cause clears, the controller re-seeds from the
measured pose (as at start) and goes idle. When the robot is still within the re-seed tolerance
(0.1 rad) of the held target, the first command after the hold moves at most one slew step from
that target. When it is not (it did not hold it: it went limp under a fault, or restarted), the
command is re-seeded at the measured pose instead: the command jumps by more than 0.1 rad to
where the arm already is (the arm itself does not move), then moves at most one slew step a tick
from there. The gripper target and effort limit are kept through every hold
(a hold keeps the grasp). After a stale period, state ``seq`` may restart (bridge restart); a
restart is also noticed without a gap (a confirmed re-based seq stream, :mod:`rt_controller.input_gate`)
and then command and gripper target are re-seeded from the new measured state (no jump from the old pose).

Freshness before content, on every input: seq (and, for gain sets / task commands, utime) must lie
in a bounded window after the last *accepted* message (:class:`~rt_controller.input_gate.SeqGate`);
a message out of it is rejected before its content is looked at, and only accepted messages advance
the window (a refused START does not). The operator's STOP is honoured even out of the window.

Gain sets (see :mod:`rt_controller.gain_validation` for validation): an accepted set becomes *pending*; it is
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
from typing import Any

import numpy as np

from g1_description.robot import JOINTS_PER_ARM, NUM_ARM_JOINTS
from lcm_types import arm_status_t, controller_status_t, joint_command_t, robot_state_t
from lcm_types.joints import Arm
from rt_controller.compliance import Compliance
from rt_controller.config import ControllerConfig
from rt_controller.connect import ConnectPlan, connect_refusal, path_unreachable, plan_connect
from rt_controller.force_monitor import ForceMonitor
from rt_controller.gain_switching import GainScheduler
from rt_controller.ik import DlsIk
from rt_controller.impedance import virtual_force
from rt_controller.input_stage import InputStage, OutOfDistribution, StateVerdict
from rt_controller.joint_targets import JointTargets, clip_gripper
from rt_controller.model import ArmModel
from rt_controller.object_layout import object_anchor, task_legs, waypoint_outside
from rt_controller.rotational import RotationalImpedance
from rt_controller.safety import first_non_finite
from rt_controller.task_runner import RunMode, TaskRunner, start_refusal
from rt_controller.telemetry import ArmTelemetry, EventLog, StatusFields, arm_statuses, build_command, build_status
from rt_controller.trajectories import TRAJECTORIES, RefSample, TaskTrajectory
from runtime.text_limits import clip_text

__all__ = ["Controller", "TickInputs", "TickOutput"]

_MODE = controller_status_t

# The ufunc reductions behind ndarray.sum / .any (the same computation, without the method wrappers'
# per-call cost; axis=None where the whole array is reduced).
_sum, _any = np.add.reduce, np.logical_or.reduce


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
        self.log = EventLog(cfg.dt_nominal)  # counters and last reasons
        self.inputs = InputStage(cfg, self.log)  # decode + validate the three input streams
        self.gains = GainScheduler(cfg, self.log)  # gain sets, applied (K, D) and their transition
        self.runner = TaskRunner(cfg)  # mode, task, references
        self.force = ForceMonitor(cfg, self.model)  # F_ext per hand, tare, force limit
        self.compliance = Compliance(cfg)  # impedance model error e_c, compliant target x_cmd
        self.joints = JointTargets(cfg, self.model)  # IK, limits, slew, last safe command
        self.rot = RotationalImpedance(cfg)  # optional K_rot / D_rot: the hand orientation's compliance
        self._no_drive = np.zeros((2, 3))  # the model's force input during a connecting move (read-only)
        self._no_drive.flags.writeable = False

    # ----------------------------------------------------------------------------- read-outs
    @property
    def state(self) -> robot_state_t | None:
        """The last valid robot state (``None`` before the first)."""
        return self.inputs.state

    @property
    def task(self) -> TaskTrajectory | None:
        """The running task (``None`` when none runs)."""
        return self.runner.task

    @property
    def mode(self) -> RunMode:
        """What the controller is doing."""
        return self.runner.mode

    @property
    def x_anchor_world(self) -> np.ndarray:
        """[m] The task anchor, shape (2, 3) (:mod:`rt_controller.connect`): tasks are laid out from it."""
        return self.runner.x_anchor_world

    @property
    def robot_restarts(self) -> int:
        """Robot-side restarts seen (a re-based state stream)."""
        return self.inputs.robot_restarts

    @property
    def rejected_count(self) -> int:
        """Inputs refused so far."""
        return self.log.rejected_count

    @property
    def fault_count(self) -> int:
        """Holds entered so far."""
        return self.log.fault_count

    @property
    def last_gain_seq(self) -> int:
        """Seq of the last accepted gain set (-1 before the first)."""
        last = self.inputs.gain_gate.last_seq
        return -1 if last is None else last

    @property
    def last_task_seq(self) -> int:
        """Seq of the last accepted task command (-1 before the first)."""
        last = self.inputs.task_gate.last_seq
        return -1 if last is None else last

    @property
    def ik(self) -> DlsIk:
        """The IK solver."""
        return self.joints.ik

    @property
    def q_lo(self) -> np.ndarray:
        """[rad] lowest joint target sent, shape (14,) (limits + margin)."""
        return self.joints.q_lo

    @property
    def q_hi(self) -> np.ndarray:
        """[rad] highest joint target sent, shape (14,)."""
        return self.joints.q_hi

    @property
    def slew_step(self) -> float:
        """[rad] largest change of a joint target per tick."""
        return self.joints.slew_step

    def _measured(self) -> robot_state_t:
        """The last valid state (only called once one arrived)."""
        if self.inputs.state is None:  # pragma: no cover - guarded by step()
            raise RuntimeError("no robot state yet")
        return self.inputs.state

    # ------------------------------------------------------------------------------------ step
    def step(self, tick: int, inputs: TickInputs) -> TickOutput:
        """Run one controller tick.

        Args:
            tick: tick index (increasing by one per call; time = tick × dt_nominal).
            inputs: payloads received since the previous tick.

        Returns:
            The command (``None`` before the first valid state) and the status.
        """
        # 1. Inputs, in a fixed order: state, gain sets, task commands.
        verdict = self.inputs.receive_states(tick, inputs.states)
        # 2. Safety gate (no state yet / second publisher / non-finite / robot fault / stale -> hold).
        if self.inputs.state is None:
            self._consume_commands(tick, inputs)
            return TickOutput(None, self._status(tick, _MODE.MODE_WAIT_STATE, "", None))
        fault = self._input_fault(tick, verdict)
        if fault is not None:
            self._consume_commands(tick, inputs)
            return self._hold(tick, *fault)
        if self.runner.needs_seed or self.inputs.robot_restarted:
            self._seed()
        self._consume_commands(tick, inputs)
        # 3. Gains: one rate-limited transition step, Kronander-Billard checked on the change.
        stability = self.gains.step()
        # 4. External force from tau_est; force limit (back off along F, hold when persistent).
        st = self._measured()
        q_meas, dq_meas = np.asarray(st.q, dtype=np.float64), np.asarray(st.dq, dtype=np.float64)
        x_meas, _, jac = self.model.jacobians(q_meas)
        self.force.update(q_meas, dq_meas, np.asarray(st.tau_est, dtype=np.float64), jac,
                          task_running=self.runner.task is not None)
        arm = self.force.persistent_arm()
        if arm is not None:
            return self._hold(tick, _MODE.MODE_HOLD_FAULT,
                              f"force limit: {Arm(arm).name} |F_ext| {np.linalg.norm(self.force.drive()[arm]):.1f} N > "
                              f"F_max {self.force.F_max[arm]:.1f} N for {self.cfg.force_hold_s:g} s")
        # 5. Reference (task boundaries act here) and the compliant hand pose target.
        ref = self._advance_reference(tick)
        x_cmd, R_cmd, clipped = self._hand_target(ref)
        # 6. IK -> joint limits - margin -> slew -> gravity feed-forward; every value finite.
        ik = self.joints.solve(x_cmd, R_cmd)
        if not ik.ok or _any(ik.pos_residual > self.cfg.ik_fail_residual):
            return self._hold(tick, _MODE.MODE_HOLD_FAULT, f"IK failure: residual {np.round(ik.pos_residual, 4).tolist()} m")
        q_last = self.joints.last()
        q_des = self.joints.slew(ik.q)
        tau_ff = self.model.gravity(q_des)
        gripper = clip_gripper(ref.gripper)
        bad = self._non_finite(q_des, tau_ff, gripper)
        if bad is not None:
            return self._hold(tick, _MODE.MODE_HOLD_FAULT, f"non-finite computed value: {bad}")
        dq_des = (q_des - q_last) / self.cfg.dt_nominal
        self.joints.q_cmd, self.joints.gripper_cmd = q_des, gripper
        # 7. Telemetry: e = x_ref - x, de = v_ref - v on the measured pose (the paper's definition);
        #    F_virt = K e_c + D ė_c of the impedance model's state (its virtual spring-damper force).
        v_meas = np.einsum("aij,aj->ai", jac[:, :3, :], dq_meas.reshape(2, JOINTS_PER_ARM))
        arms = self._arm_statuses(ref, x_cmd=x_cmd, x=x_meas, v=v_meas, margin=stability.margin,
                                  clipped=_any(clipped, axis=1), residual=ik.pos_residual)
        mode = _MODE.MODE_RUNNING if self.runner.task is not None else _MODE.MODE_IDLE
        status = self._status(tick, mode, "", arms, stability.ok)
        command = self._command(tick, q_des, dq_des, tau_ff, joint_command_t.MODE_TRACK)
        # 8. Advance the impedance models to the next tick (exact ZOH of the input held over the tick: paper:
        #    ẍ_ref; force: w ẍ_ref − F / (s M)); then the rotational one (moment from the joint residual).
        #    A connecting move is followed as it is planned (the force does not drive the models; its limit acts).
        connecting = self.runner.connecting
        F_drive = (self._no_drive if connecting else self.force.drive()) if self.compliance.force_driven else None
        self.compliance.advance(ref.a, F_drive, self.gains.K, self.gains.D)
        self.rot.advance(jac, self.force.tau_ext, self.force.F_ext,
                         drive=self.compliance.force_driven and self.runner.task is not None and not connecting)
        return TickOutput(command, status)

    def _input_fault(self, tick: int, verdict: StateVerdict) -> tuple[int, str] | None:
        """The hold a tick's inputs force (mode, reason), or ``None``."""
        state = self._measured()
        if verdict.second_publisher:
            return _MODE.MODE_HOLD_FAULT, verdict.second_publisher
        if verdict.non_finite is not None:
            return _MODE.MODE_HOLD_FAULT, verdict.non_finite
        if state.fault:
            return _MODE.MODE_HOLD_FAULT, f"robot side fault: {state.fault_reason or 'unspecified'}"
        if tick - self.inputs.state_tick >= self.cfg.stale_ticks:
            age_ms = (tick - self.inputs.state_tick) * self.cfg.dt_nominal * 1e3
            return _MODE.MODE_HOLD_STALE, f"stale robot state: none valid for {age_ms:.0f} ms"
        return None

    def _non_finite(self, q_des: np.ndarray, tau_ff: np.ndarray, gripper: np.ndarray) -> str | None:
        """Where the tick's computed values are not finite (``None`` when all are)."""
        e, de = self.compliance.e, self.compliance.de
        if math.isfinite(float(_sum(q_des) + _sum(tau_ff) + _sum(gripper) + _sum(e, axis=None) + _sum(de, axis=None))):
            return None
        return first_non_finite(q_des=q_des, tau_ff=tau_ff, gripper=gripper, e=e, de=de) or "overflow"

    def _seed(self) -> None:
        """Latch reference, impedance model and IK seed from the measured pose (no jump).

        After a hold the joint command stays the held target, so the first command after it moves at
        most one slew step (the tick's own); the gripper target and effort stay what they were (a
        hold keeps the grasp). On the first state, after a robot-side restart, or when the robot is
        no longer near the held target (``reseed_tolerance``: it did not track it, e.g. it went limp
        under a fault), command and gripper target are re-seeded from the measured state instead:
        the slew limit then applies from where the robot really is.

        The task anchor (:mod:`rt_controller.connect`) is latched here on the first state and after a
        robot-side restart only: after a hold the hands are not where a task was tuned from.
        """
        st = self._measured()
        q = np.asarray(st.q, dtype=np.float64)
        restarted = self.inputs.take_restart()
        self.joints.seed(q, np.asarray(st.gripper_q, dtype=np.float64), restarted=restarted)
        pos, rot = self.model.fk(q)
        self.runner.seed(pos, rot, restarted=restarted)  # the first seeding and a restart latch the task anchor
        self.compliance.reset()
        self.force.reset()
        self.rot.reset()

    # ------------------------------------------------------------------------------ commands
    def _consume_commands(self, tick: int, inputs: TickInputs) -> None:
        """Gain sets, then task commands (a fixed order: a replay reproduces the same decisions)."""
        gains = self.gains
        for item in self.inputs.gain_sets(tick, inputs.gain_sets):
            if isinstance(item, OutOfDistribution):
                gains.latch_out_of_distribution()
            else:
                gains.offer(tick, item)
        gains.expire(tick)
        if gains.pending is not None and self.runner.task is None:
            gains.apply_pending()  # idle counts as a task boundary
        for request in self.inputs.task_commands(tick, inputs.task_commands):
            if request.stop:
                if self.runner.task is not None:
                    self._end_task(tick)
                continue
            msg = request.msg
            reason = start_refusal(msg, task=self.runner.task, holding=self.runner.holding,
                                   have_state=self.inputs.state is not None, ood_latched=gains.ood_latched,
                                   candidate=gains.candidate, allow_default=self.cfg.allow_default_gains_start)
            connect: ConnectPlan | None = None
            if reason is None:
                connect, reason = self._connect(TRAJECTORIES[msg.trajectory], msg.objects[:max(0, int(msg.num_objects))])
            if reason is not None or connect is None:  # refused: the stored seq does not advance
                self.log.reject(tick, f"task command {msg.seq} START {clip_text(repr(msg.trajectory), 80)} "
                                      f"refused: {reason}")
            else:
                self.inputs.accept_task(request)
                self._start_task(tick, TRAJECTORIES[msg.trajectory], connect)

    def _connect(self, traj: TaskTrajectory, objects: Sequence[Any] = ()) -> tuple[ConnectPlan, str | None]:
        """The START's connecting move from the held hands to the task's anchor, and why it may not run
        (``None``: it may). Planned once per START (:mod:`rt_controller.connect`): the anchor is the
        latched one, or laid out from the START's object estimates (:mod:`rt_controller.object_layout`);
        no move within ``connect_tolerance`` of it; else the move must stay in the workspace box, within
        ``connect_distance_max``, and the IK must follow it from the last command. A task laid out from
        its objects must, besides, keep every waypoint in the box and within the IK's reach."""
        cfg, runner, joints = self.cfg, self.runner, self.joints
        arms = [int(arm) for arm in traj.arms]
        anchor, reason = object_anchor(traj, objects, runner.x_anchor_world, uncertainty_max_m=cfg.object_uncertainty_max,
                                       shift_max_m=cfg.object_shift_max, region_lo=cfg.object_region_lo,
                                       region_hi=cfg.object_region_hi)
        plan = plan_connect(runner.x_hold, anchor, arms, speed_max_mps=cfg.connect_speed_max,
                            accel_max_mps2=cfg.connect_accel_max, tolerance_m=cfg.connect_tolerance,
                            dt_s=cfg.dt_nominal)
        if reason is not None:
            return plan, reason
        if plan.legs:
            reason = connect_refusal(plan, workspace_lo=self.compliance.ws_lo, workspace_hi=self.compliance.ws_hi,
                                     distance_max_m=cfg.connect_distance_max)
        if reason is None and objects:
            legs = task_legs(traj, plan.x_task_start_world)
            reason = waypoint_outside(legs, arms, self.compliance.ws_lo, self.compliance.ws_hi)
            if reason is None:  # the connecting move and the whole task, as the IK will follow them
                reason = path_unreachable(joints.ik, ConnectPlan((*plan.legs, *legs), plan.x_task_start_world,
                                                                 plan.distance_m), arms, q_seed=joints.last(),
                                          R_world=runner.R_ref, q_rest=joints.q_rest,
                                          residual_max_m=cfg.connect_reach_residual,
                                          what="the task laid out from its object")
        elif reason is None and plan.legs:
            reason = path_unreachable(joints.ik, plan, arms, q_seed=joints.last(), R_world=runner.R_ref,
                                      q_rest=joints.q_rest, residual_max_m=cfg.connect_reach_residual)
        return plan, reason

    # ------------------------------------------------------------------------------ references
    def _advance_reference(self, tick: int) -> RefSample:
        """The references at ``tick``, taken as the current ones: a segment end applies pending gains (a
        task boundary), a finished task idles at its end pose. Sampling itself is pure (:meth:`TaskRunner.sample`)."""
        ref = self.runner.sample(tick, self.joints.gripper_cmd)
        boundary = self.runner.advance(ref)
        if boundary.segment_ended:  # a task boundary
            self.gains.apply_pending()
            # the connecting move is over (at rest at the anchor, as at a START), or the hand rests in free
            # space just before a contact (a pose near the contact's: the estimate's posture bias cancels there)
            if boundary.task_began or boundary.tare:
                self.force.retare(keep_in_contact=boundary.task_began and not boundary.tare)
                self.rot.retare()
        if boundary.finished:
            self.joints.gripper_cmd = ref.gripper.copy()
        return ref

    def _hand_target(self, ref: RefSample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compliant hand pose target: position x_cmd = x_ref − e_c + force back-off (in the
        workspace box) and orientation R_cmd (the latched reference, turned by the rotational impedance where the task has
        K_rot / D_rot), with the box's clip mask."""
        x_cmd, clipped = self.compliance.target(ref.x, ref.v, self.force.offset)
        return x_cmd, self.rot.command(self.runner.R_ref), clipped

    def _start_task(self, tick: int, traj: TaskTrajectory, connect: ConnectPlan) -> None:
        old = self._advance_reference(tick)
        self.gains.apply_pending()  # a task start is a boundary
        self.force.start_task(self.gains.active)
        self.rot.start(self.gains.active.arms if self.gains.active is not None else {})  # rotational gains + moment tare
        # Laid out from where the hands are held (the idle reference: the pose latched at seeding, or the
        # end / STOP pose of the last task), not from a measurement taken at this tick: a START that
        # arrives while the arms still move (e.g. the ~3 cm sag and recovery when the hardware bridge's
        # weight ramp ends) would shift the whole task by that transient. The reference is then
        # continuous at START and the rebase below changes nothing; it stays the one reference-switch
        # path (STOP uses it too). Away from the task anchor the task is laid out from the anchor and
        # the connecting move (from the held pose, so still continuous) runs first.
        self.runner.start(tick, traj, hand_start=connect.x_task_start_world, gripper_start=self.joints.gripper_cmd.copy(),
                          active=self.gains.active, connect=connect.legs)
        new = self._advance_reference(tick)
        self.compliance.rebase(old.x, old.v, new.x, new.v)

    def _end_task(self, tick: int) -> None:
        """The operator's STOP: the hands rest where the reference is now."""
        ref = self._advance_reference(tick)
        if self.runner.task is None:  # it ended on its own this tick
            return
        self.runner.stop(ref.x.copy())
        self.joints.gripper_cmd = ref.gripper.copy()
        self.gains.apply_pending()
        self.compliance.rebase(ref.x, ref.v, self.runner.x_hold, np.zeros((2, 3)))

    # ---------------------------------------------------------------------------------- outputs
    def _hold(self, tick: int, mode: int, reason: str) -> TickOutput:
        log = self.log
        if not self.runner.holding:
            log.fault_count += 1
        self.runner.hold()
        if mode == _MODE.MODE_HOLD_STALE:
            log.stale_count += 1
        log.last_fault_reason = reason
        st = self._measured()
        q_hold = self.joints.held(np.asarray(st.q, dtype=np.float64), np.asarray(st.gripper_q, dtype=np.float64))
        command = self._command(tick, q_hold, np.zeros(NUM_ARM_JOINTS), self.model.gravity(q_hold),
                                joint_command_t.MODE_HOLD)
        return TickOutput(command, self._status(tick, mode, reason, None))

    def _command(self, tick: int, q_des: np.ndarray, dq_des: np.ndarray, tau_ff: np.ndarray,
                 mode: int) -> joint_command_t:
        j = self.joints
        return build_command(tick, self.cfg.dt_nominal, state_seq=self._measured().seq, q_des=q_des, dq_des=dq_des,
                             tau_ff=tau_ff, kp=j.kp, kd=j.kd, gripper=j.gripper_cmd,
                             effort=self.runner.grip_effort, mode=mode)

    def _arm_statuses(self, ref: RefSample, *, x_cmd: np.ndarray, x: np.ndarray, v: np.ndarray,
                      margin: np.ndarray, clipped: np.ndarray, residual: np.ndarray) -> list[arm_status_t]:
        e, de = ref.x - x, ref.v - v
        g, f, c = self.gains, self.force, self.compliance
        # F_virt: the model's spring-damper force K e_c + D ė_c (e_c = x_ref − x_cmd, the model state
        # this tick), in both modes; e / de stay the measured tracking error.
        return arm_statuses(ArmTelemetry(
            x_ref=ref.x, x_cmd=x_cmd, x=x, e=e, de=de, F_virt=virtual_force(g.K, g.D, c.e, c.de), K=g.K, D=g.D,
            margin=margin, gripper=self.joints.gripper_cmd, clipped=clipped, residual=residual, F_ext=f.F_ext,
            F_max=f.F_max, force_limited=f.limited))

    def _status(self, tick: int, mode: int, fault_reason: str, arms: list[arm_status_t] | None,
                stability_ok: bool = True) -> controller_status_t:
        r, g = self.runner, self.gains
        task = r.task
        fields = StatusFields(
            task=task.name if task is not None else "",
            segment=r.segment_name,
            segment_index=r.segment_index if task is not None else -1,
            segment_progress=float(r.segment_progress) if task is not None else 0.0,
            active_gain_seq=-1 if g.active is None else g.active.seq,
            pending_gain_seq=-1 if g.pending is None else g.pending.seq,
            gain_transition=g.in_transition)
        state = self.inputs.state
        return build_status(tick, self.log, state_seq=-1 if state is None else state.seq, mode=mode,
                            fault_reason=fault_reason, fields=fields, arms=arms, stability_ok=stability_ok,
                            kb_alpha=self.cfg.alpha)
