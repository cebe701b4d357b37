"""One task episode in process: the real :class:`rt_controller.controller.Controller` and a
:class:`sim_bridge.sim.G1Sim` stepped in lockstep, with the database gain set of the scene's task.

Used by the tests (``tests/test_sim_tasks.py``) and by ``python -m launcher.tune`` (one trial =
one such episode): both the controller and the simulator are pure step functions, so this is the
process pipeline of ``make demo`` without the bus. What differs from the process pipeline: no LCM
transport (messages are encoded/decoded in process, so the contract is still exercised), no
perception/retrieval (the gain set is given), and the controller sees exactly one state per tick
(lockstep, as the sim bridge's lockstep mode feeds it).

No bus, no clock, no retrieval model: the gain set is built straight from the impedance and
gripper database files (the entry whose id is the scene's task id, and for each arm with
``gripper: "retrieve"`` the gripper entry of the object that arm holds, else of the scene's
target), i.e. what a correct retrieval would publish. The START carries the task's object positions
from the simulator's ground truth (:func:`ground_truth_objects`, flagged as the oracle's) unless the
caller gives others (perception's, :mod:`launcher.placement`) or none (the tuned anchor). The loop
is the sim bridge's lockstep loop:

    state_k, ground truth_k = sim.read_state(), sim.truth.message()     (same instant, seq k)
    out_k = controller.step(k, state_k [+ gain set at k = 0] [+ START at k = start_tick])
    sim.write_command(out_k.command); sim.advance()

and every tick's controller status is paired with the ground truth of the state it was computed
from (as ``launcher.episode`` pairs them by ``state_seq``). :func:`run_task_episode` returns an
:class:`EpisodeRecord` whose ``samples`` (the RUNNING ticks of the task) feed
``launcher.success.judge``, as the launcher's episode does.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from g1_description.joint_command import JointCommand
from launcher.success import Outcome, Sample, judge
from lcm_types import arm_gains_t, controller_status_t, gain_set_t, object_estimate_t, sim_ground_truth_t
from lcm_types.joints import Arm
from retrieval.database import load_gripper_db, load_impedance_db
from rt_controller.config import ControllerConfig
from rt_controller.controller import Controller, TickInputs
from rt_controller.model import ArmModel
from rt_controller.testing import task_command
from sim_bridge.sim import G1Sim
from sim_bridge.torque_sensing import TorqueSensing

__all__ = ["EpisodeRecord", "TickRecord", "database_gain_set", "ground_truth_objects", "run_task_episode"]

_RUNNING = controller_status_t.MODE_RUNNING
_HOLDS = (controller_status_t.MODE_HOLD_FAULT, controller_status_t.MODE_HOLD_STALE)
_MODEL: ArmModel | None = None


def _model() -> ArmModel:
    global _MODEL
    if _MODEL is None:
        _MODEL = ArmModel()
    return _MODEL


def database_gain_set(scene: str, sim: G1Sim, *, seq: int = 1, utime: int = 1000) -> gain_set_t:
    """The ``gain_set_t`` a correct retrieval publishes for ``scene``'s variation in ``sim``.

    Task entry = the impedance database entry whose id is ``scene``; an arm with ``gripper:
    "retrieve"`` gets the gripper entry of the object it holds at the start, else of the target.
    """
    imp = {e.id: e for e in load_impedance_db().entries}[scene]
    grip = {g.id: g for g in load_gripper_db().entries}
    msg = gain_set_t()
    msg.utime, msg.seq, msg.label_seq = utime, seq, -1
    msg.query, msg.task_id, msg.scenario_id, msg.trajectory = scene, imp.id, imp.scenario_id, imp.trajectory
    msg.task_score = 1.0
    msg.out_of_distribution = msg.is_default = False
    msg.database_version = "database files (run_task_episode)"
    msg.arms = []
    for spec in imp.arms:
        a = arm_gains_t()
        a.arm = int(spec.arm)
        a.K, a.D = [float(v) for v in spec.K], [float(v) for v in spec.D]
        a.gripper_id, a.gripper_score, a.gripper_open_rad, a.gripper_close_rad = "", -1.0, 0.0, 0.0
        a.F_max_N = float(spec.force_limit())
        a.K_rot = [float(v) for v in spec.K_rot] if spec.K_rot is not None else [0.0, 0.0, 0.0]
        a.D_rot = [float(v) for v in spec.D_rot] if spec.D_rot is not None else [0.0, 0.0, 0.0]
        if spec.gripper == "retrieve":
            held = sim.variation.held_by(Arm(spec.arm))
            entry = grip[held.kind if held is not None else sim.variation.target]
            a.gripper_id, a.gripper_score = entry.id, 1.0
            a.gripper_open_rad, a.gripper_close_rad = float(entry.open_rad), float(entry.close_rad)
            a.gripper_effort_max_nm = float(entry.effort_max_nm)
        msg.arms.append(a)
    msg.num_arms = len(msg.arms)
    return msg


@dataclass(frozen=True)
class TickRecord:
    """One controller tick: its status and the ground truth of the state it was computed from."""

    status: controller_status_t
    gt: sim_ground_truth_t


@dataclass
class EpisodeRecord:
    """What one in-process episode produced.

    Attributes:
        scene, seed: the scene variation.
        gain_set: the gain set the task ran with.
        ticks: every tick from the first one to the end (idle ticks before and after included).
        samples: the RUNNING ticks of the task, as ``launcher.success.Sample`` (segment, gt).
        outcome: ``launcher.success.judge(scene, samples)``.
        ran: the controller ran the task (started it and did not end in a hold).
        faults: fault reasons seen (holds), in order, deduplicated.
        rejections: rejection reasons seen, in order, deduplicated.
        max_abs_e_z_m: per arm the task moves ("left"/"right"): max |e_z| [m] over the RUNNING ticks.
        mean_abs_e_z_m: per moving arm: mean |e_z| [m].
        peak_hand_force_n: per arm: peak ``hand_contact_force`` [N] over the RUNNING ticks.
        egg_peak_force_n: the simulator's peak egg squeeze [N] (0 without an egg).
        sim_time_s: [s] simulated time of the whole episode.
        wall_s: [s] wall time it took.
    """

    scene: str
    seed: int
    gain_set: gain_set_t
    ticks: list[TickRecord] = field(default_factory=list)
    samples: list[Sample] = field(default_factory=list)
    outcome: Outcome = field(default_factory=lambda: Outcome(False, "not run"))
    ran: bool = False
    faults: list[str] = field(default_factory=list)
    rejections: list[str] = field(default_factory=list)
    max_abs_e_z_m: dict[str, float] = field(default_factory=dict)
    mean_abs_e_z_m: dict[str, float] = field(default_factory=dict)
    peak_hand_force_n: dict[str, float] = field(default_factory=dict)
    egg_peak_force_n: float = 0.0
    sim_time_s: float = 0.0
    wall_s: float = 0.0
    objects: list[object_estimate_t] = field(default_factory=list)

    def peak_pair_force(self, a: str, b: str) -> float:
        """[N] Peak summed normal force between entities ``a`` and ``b`` (prefix on ``b``) while running."""
        peak = 0.0
        for s in self.samples:
            f = sum(c.normal_force for c in s.gt.contacts
                    if (c.body_a == a and c.body_b.startswith(b)) or (c.body_b == a and c.body_a.startswith(b)))
            peak = max(peak, f)
        return peak


def ground_truth_objects(sim: G1Sim) -> list[object_estimate_t]:
    """The object estimates of ``sim``'s task from the simulator's ground truth (the scene oracle's
    :meth:`~perception.backends.oracle.SceneOracleBackend.locate`, flagged ``is_oracle``): what the START
    of an in-process episode carries by default, so a task is laid out from where its objects are
    without perception in the loop (perception's own positions: :mod:`launcher.placement`)."""
    from perception.backends.base import Observation
    from perception.simcnn.labels import oracle_leaf
    from perception.tree import load_question_tree
    from runtime.scene_description import SceneDescription

    desc = SceneDescription.from_json(sim.truth.message().scene_description)
    leaf = oracle_leaf(load_question_tree(), desc)
    if leaf is None:
        return []
    return [e.to_message() for e in _oracle().locate(Observation(None, desc), leaf).estimates]


@functools.cache
def _oracle() -> Any:
    from perception.backends.oracle import SceneOracleBackend

    return SceneOracleBackend()


def run_task_episode(scene: str, seed: int, gain_set: gain_set_t | None = None, *,
                     cfg: ControllerConfig | None = None, settle_ticks: int = 10, tail_ticks: int = 10,
                     max_ticks: int = 2000, adjust: Callable[[gain_set_t], None] | None = None,
                     sensing: TorqueSensing | None = None,
                     objects: Sequence[object_estimate_t] | Callable[[G1Sim], Sequence[object_estimate_t]] | None = None,
                     ) -> EpisodeRecord:
    """Run the task of ``scene`` (seed ``seed``) with the controller in the loop and judge it.

    Args:
        scene: scene name (= task id of the impedance database).
        seed: variation seed.
        gain_set: the gain set to run with; ``None`` = :func:`database_gain_set` of the scene.
        cfg: controller configuration (defaults: ``ControllerConfig()``).
        settle_ticks: idle ticks between the gain set (tick 0) and the START command.
        tail_ticks: idle ticks recorded after the task ended.
        max_ticks: hard bound on the episode length.
        adjust: called on the gain set (after it is built for the scene's variation) to change it in
            place, e.g. a tuning trial's gains.
        sensing: the simulator's joint friction and tau_est noise (default: on, TorqueSensing()).
        objects: the object estimates the START carries (the task is laid out from them), or a
            function of the simulator (called at the START) that returns them; None (the default):
            :func:`ground_truth_objects`; empty: laid out from the task anchor, as tuned.

    Returns:
        The record (``outcome`` is the launcher's success rule over the RUNNING ticks).
    """
    wall0 = time.perf_counter()
    sim = G1Sim(scene, seed, sensing=sensing)
    ctrl = Controller(cfg or ControllerConfig(), _model())
    gs = gain_set if gain_set is not None else database_gain_set(scene, sim)
    if adjust is not None:
        adjust(gs)
    rec = EpisodeRecord(scene, seed, gs)
    start_tick = settle_ticks
    started = False
    end_tick: int | None = None
    estimates: Sequence[object_estimate_t] = ()
    for k in range(max_ticks):
        if k == start_tick:
            source = ground_truth_objects if objects is None else objects
            estimates = source(sim) if callable(source) else source
            rec.objects = list(estimates)
        state = sim.read_state()
        state.seq = k
        gt = sim.truth.message()
        gt.state_seq = k
        inputs = TickInputs(states=[state.encode()], gain_sets=[gs.encode()] if k == 0 else [],
                            task_commands=[task_command(1, gs.trajectory, gain_set_seq=gs.seq, objects=estimates).encode()]
                            if k == start_tick else [])
        out = ctrl.step(k, inputs)
        st = out.status
        rec.ticks.append(TickRecord(st, gt))
        if st.last_rejection_reason and st.last_rejection_reason not in rec.rejections:
            rec.rejections.append(st.last_rejection_reason)
        if st.mode in _HOLDS and st.fault_reason not in rec.faults:
            rec.faults.append(st.fault_reason)
        running = st.mode == _RUNNING and st.task == gs.trajectory
        if running:
            started = True
            rec.samples.append(Sample(st.segment, gt))
        elif k >= start_tick and end_tick is None:
            end_tick = k  # the task ended (or never started) this tick
        if end_tick is not None and k - end_tick >= tail_ticks:
            break
        if out.command is not None:
            sim.write_command(JointCommand.from_lcm(out.command))
        sim.advance()
    rec.ran = started and not rec.faults
    rec.outcome = judge(scene, rec.samples) if rec.ran else Outcome(
        False, f"task did not run to its end: faults {rec.faults}, rejections {rec.rejections}")
    _measure(rec, sim, gs)
    rec.wall_s = time.perf_counter() - wall0
    return rec


def _measure(rec: EpisodeRecord, sim: G1Sim, gs: gain_set_t) -> None:
    """The record's per-arm |e_z|, peak hand forces, the egg's peak force and the sim time."""
    names = {Arm.LEFT: "left", Arm.RIGHT: "right"}
    running_ticks = [t for t in rec.ticks if t.status.mode == _RUNNING and t.status.task == gs.trajectory]
    moving = {Arm(a.arm) for a in gs.arms}
    for arm in moving:
        e_z = np.array([t.status.arms[arm].e[2] for t in running_ticks])
        rec.max_abs_e_z_m[names[arm]] = float(np.abs(e_z).max()) if e_z.size else float("nan")
        rec.mean_abs_e_z_m[names[arm]] = float(np.abs(e_z).mean()) if e_z.size else float("nan")
    for arm in Arm:
        rec.peak_hand_force_n[names[arm]] = max((float(t.gt.hand_contact_force[arm]) for t in running_ticks),
                                                default=0.0)
    rec.egg_peak_force_n = float(sim.truth.egg_peak_force)
    rec.sim_time_s = float(sim.data.time)
