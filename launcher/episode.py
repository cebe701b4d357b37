"""The operator of one episode: wait for the label and the gains, run the task, report.

``python -m launcher.episode --scene NAME`` is the ``main`` process of ``make demo``: it listens to
the stack (TASK_LABEL, GAIN_SET, CONTROLLER_STATUS, SIM_GROUND_TRUTH), starts the task the
retrieved gain set names with a TASK_COMMAND, records the controller's per-arm telemetry and the
simulator's ground truth while the task runs, and prints (or writes as JSON) what happened.

Exit codes: 0 the task ran and succeeded; 1 it ran and failed (or timed out); 3 no task was run
(out-of-distribution / default gain set, or an "unknown" label): the controller holds, by design.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from launcher.metrics import ARM_NAMES, EpisodeRecorder, arm_metrics
from launcher.success import Sample, judge
from lcm_types import channels, controller_status_t, qa_step_t, task_command_t
from lcm_types.codec import decode, encode
from lcm_types.errors import ContractError
from lcm_types.joints import Arm
from runtime.bus import open_lcm
from runtime.cli_args import positive_float
from runtime.ready import announce_ready
from runtime.stop_flag import StopFlag

__all__ = ["EpisodeResult", "run_episode"]

_ANSWER = {qa_step_t.ANSWER_NO: "NO", qa_step_t.ANSWER_YES: "YES", qa_step_t.ANSWER_UNKNOWN: "UNKNOWN"}
# LCM keeps at most a subscription's queue capacity of messages (default 30) while the process is
# not in handle(): an episode descheduled for a second on a busy machine (or importing a module)
# would lose the statuses and ground truth its success rule is judged on. 50 Hz each, so this
# covers a stall of 100 s; the label and the gain set are one-shot.
_QUEUE_CAPACITY = 5000

_MODE = {controller_status_t.MODE_WAIT_STATE: "WAIT_STATE", controller_status_t.MODE_IDLE: "IDLE",
         controller_status_t.MODE_RUNNING: "RUNNING", controller_status_t.MODE_HOLD_STALE: "HOLD_STALE",
         controller_status_t.MODE_HOLD_FAULT: "HOLD_FAULT"}


@dataclass
class EpisodeResult:
    """What one episode produced (also the JSON that ``--json-out`` writes)."""

    scene: str
    label: str = ""
    backend: str = ""
    is_oracle: bool = False
    trace: list[dict[str, Any]] = field(default_factory=list)
    objects: dict[str, dict[str, Any]] = field(default_factory=dict)
    task_id: str = ""
    task_score: float = float("nan")
    trajectory: str = ""
    out_of_distribution: bool = False
    grippers: dict[str, dict[str, Any]] = field(default_factory=dict)
    ran: bool = False
    success: bool = False
    success_reason: str = ""
    arms: dict[str, dict[str, float]] = field(default_factory=dict)
    rejections: list[str] = field(default_factory=list)
    faults: list[str] = field(default_factory=list)
    series: dict[str, dict[str, list[list[float]]]] = field(default_factory=dict)


class _Listener:
    """Collects the latest message of each channel, and every status/ground truth while recording."""

    def __init__(self, lc: Any) -> None:
        self.label: Any = None
        self.gains: Any = None
        self.status: Any = None
        self.gt: Any = None
        self.recording = False
        self._statuses: list[Any] = []  # every status while recording
        self._gt_by_state: dict[int, Any] = {}  # ground truth by the state it describes
        self.contract_errors: list[str] = []
        for ch in (channels.TASK_LABEL, channels.GAIN_SET, channels.CONTROLLER_STATUS, channels.SIM_GROUND_TRUTH):
            lc.subscribe(ch, self._on).set_queue_capacity(_QUEUE_CAPACITY)

    def _on(self, channel: str, data: bytes) -> None:
        try:
            msg: Any = decode(channel, data)  # one of four types, told apart by channel below
        except ContractError as exc:
            self.contract_errors.append(str(exc))
            return
        if channel == channels.TASK_LABEL:
            self.label = msg
        elif channel == channels.GAIN_SET:
            self.gains = msg
        elif channel == channels.SIM_GROUND_TRUTH:
            self.gt = msg
            self._gt_by_state[msg.state_seq] = msg
            if not self.recording and len(self._gt_by_state) > 200:
                for k in sorted(self._gt_by_state)[:100]:
                    del self._gt_by_state[k]
        else:
            self.status = msg
            if self.recording and msg.tick >= 0:
                self._statuses.append(msg)

    @property
    def samples(self) -> list[tuple[Any, Any]]:
        """(status, ground truth of the same state or None) for every recorded status.

        Paired by ``state_seq`` when asked, not when the status arrives: on a loaded machine a
        status can reach this process before the ground truth of the state it answered.
        """
        return [(st, self._gt_by_state.get(st.state_seq)) for st in self._statuses]


_STOP = StopFlag()  # set by the signal handlers: no lock


def _handle(lc: Any, timeout_ms: int) -> None:
    """One LCM receive. A signal interrupts the wait with OSError: turn that into a clean stop."""
    try:
        lc.handle_timeout(timeout_ms)
    except OSError:
        if _STOP.is_set():
            raise KeyboardInterrupt from None
        raise
    if _STOP.is_set():
        raise KeyboardInterrupt


def _wait(lc: Any, cond: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout_s:.0f} s waiting for {what}")
        _handle(lc, 50)


def _print_label(label: Any, out: Any) -> None:
    flag = "  [ORACLE: answers from simulator ground truth, NOT a VLM]" if label.is_oracle else ""
    print(f"perception backend: {label.backend}{flag}", file=out)
    for i, s in enumerate(label.trace, 1):
        p = f"{s.probability:.2f}" if s.probability >= 0 else "-"
        print(f"  {i:2d}. {s.question:<70} -> {_ANSWER.get(s.answer, '?'):<7} p(yes)={p:<5} "
              f"{s.elapsed_ms:7.2f} ms  raw={s.raw_answer!r}", file=out)
    print(f"task label: {label.label!r}  ({label.inference_ms:.1f} ms)", file=out)
    for o in label.objects[:max(0, int(label.num_objects))]:
        print(f"  {ARM_NAMES[Arm(o.arm)] if o.arm in (0, 1) else o.arm:>5} arm's {o.object or 'object'}: "
              f"{[round(v, 3) for v in o.position]} m (pixel {[round(v, 1) for v in o.pixel]}, "
              f"±{o.uncertainty * 100:.1f} cm, {o.method})", file=out)
    if label.localisation_reason:
        print(f"  localisation: {label.localisation_reason}", file=out)


def _print_gains(g: Any, out: Any) -> None:
    print(f"retrieval: task {g.task_id or '-'!r} (score {g.task_score:.3f}), trajectory {g.trajectory or '-'!r}, "
          f"scenario {g.scenario_id or '-'!r}, db {g.database_version}", file=out)
    if g.out_of_distribution or g.is_default:
        print("  OUT OF DISTRIBUTION: conservative default gains; the controller will not start a task", file=out)
    for a in g.arms:
        print(f"  {ARM_NAMES[Arm(a.arm)]:>5} arm: K = {list(a.K)}  D = {list(a.D)}  gripper {a.gripper_id or '-'!r} "
              f"(score {a.gripper_score:.3f}) open {a.gripper_open_rad:.3f} / close {a.gripper_close_rad:.3f} rad, "
              f"effort {a.gripper_effort_max_nm:.2f} N m", file=out)


def _start_task(lc: Any, ls: _Listener, g: Any, timeout_s: float, objects: Any = ()) -> None:
    """Start the task with exactly this gain set, laid out from ``objects`` (the label's object
    estimates); repeat the command until the controller runs it."""
    _wait(lc, lambda: ls.status is not None and ls.status.mode == controller_status_t.MODE_IDLE, timeout_s,
          "the controller to be IDLE (CONTROLLER_STATUS)")
    cmd = task_command_t()
    cmd.command, cmd.trajectory, cmd.gain_set_seq = task_command_t.COMMAND_START, g.trajectory, g.seq
    cmd.objects = list(objects)[:2]
    cmd.num_objects = len(cmd.objects)
    cmd.seq = int(time.time() * 1e6)
    ls.recording = True
    started = time.monotonic()
    while not (ls.status.mode == controller_status_t.MODE_RUNNING and ls.status.task == g.trajectory):
        if time.monotonic() - started > 10.0:
            raise TimeoutError(f"the controller did not start {g.trajectory!r}: last rejection "
                               f"{ls.status.last_rejection_reason!r}, mode {_MODE.get(ls.status.mode)}")
        cmd.utime = int(time.time() * 1e6)
        lc.publish(channels.TASK_COMMAND, encode(channels.TASK_COMMAND, cmd))
        cmd.seq += 1
        for _ in range(5):
            _handle(lc, 20)


def run_episode(scene: str, timeout_s: float = 300.0, task_timeout_s: float = 120.0, *, out: Any = sys.stdout,
                progress: bool = True, url: str | None = None) -> EpisodeResult:
    """Run one episode against a running stack (sim bridge, controller, retrieval, perception).

    Raises:
        TimeoutError: a stage did not happen in time (the message says which).
    """
    lc = open_lcm(url)
    ls = _Listener(lc)
    res = EpisodeResult(scene=scene)
    print("episode: listening on TASK_LABEL, GAIN_SET, CONTROLLER_STATUS, SIM_GROUND_TRUTH", file=out, flush=True)
    announce_ready("listening")
    _wait(lc, lambda: ls.label is not None, timeout_s, "a task label from perception (TASK_LABEL)")
    label = ls.label
    _take_label(res, label)
    _print_label(label, out)
    _wait(lc, lambda: ls.gains is not None and ls.gains.label_seq == label.seq, timeout_s,
          f"the gain set answering label seq {label.seq} (GAIN_SET)")
    g = ls.gains
    _take_gains(res, g)
    _print_gains(g, out)
    if res.out_of_distribution or not g.trajectory:
        res.success_reason = "no task run: out-of-distribution / default gain set"
        return res
    n_segments = _n_segments(g.trajectory)  # before the task starts: nothing to import while it runs
    _start_task(lc, ls, g, timeout_s, objects=label.objects[:max(0, int(label.num_objects))])
    res.ran = True
    used = {a.arm for a in g.arms}
    _follow_task(lc, ls, res, g.trajectory, used, n_segments=n_segments, task_timeout_s=task_timeout_s, progress=progress,
                 out=out)
    ls.recording = False
    for _ in range(5):  # the ground truth of the last recorded states may still be on its way
        _handle(lc, 20)
    end_status = ls.status
    if end_status.mode in (controller_status_t.MODE_HOLD_FAULT, controller_status_t.MODE_HOLD_STALE):
        res.faults.append(end_status.fault_reason)
    if end_status.last_rejection_reason:
        res.rejections.append(end_status.last_rejection_reason)
    _summarise(res, ls, used, out)
    return res


def _take_label(res: EpisodeResult, label: Any) -> None:
    res.label, res.backend, res.is_oracle = label.label, label.backend, bool(label.is_oracle)
    res.objects = {ARM_NAMES[Arm(o.arm)]: {"object": o.object, "position": list(o.position), "pixel": list(o.pixel),
                                           "uncertainty_m": o.uncertainty, "method": o.method}
                   for o in label.objects[:max(0, int(label.num_objects))] if o.arm in (0, 1)}
    res.trace = [{"question": s.question, "raw_answer": s.raw_answer, "answer": _ANSWER.get(s.answer, "?"),
                  "probability": s.probability, "elapsed_ms": s.elapsed_ms} for s in label.trace]


def _take_gains(res: EpisodeResult, g: Any) -> None:
    res.task_id, res.task_score, res.trajectory = g.task_id, g.task_score, g.trajectory
    res.out_of_distribution = bool(g.out_of_distribution or g.is_default)
    res.grippers = {ARM_NAMES[Arm(a.arm)]: {"id": a.gripper_id, "score": a.gripper_score,
                                            "open_rad": a.gripper_open_rad, "close_rad": a.gripper_close_rad,
                                            "effort_max_nm": a.gripper_effort_max_nm}
                    for a in g.arms}


def _follow_task(lc: Any, ls: _Listener, res: EpisodeResult, trajectory: str, used: set[int], *, n_segments: int,
                 task_timeout_s: float, progress: bool, out: Any) -> None:
    """Handle messages while the task runs; progress: a bar on a terminal, one line per segment on a pipe."""
    bar = tqdm(total=100, desc=trajectory, unit="%", disable=not (progress and out.isatty()), file=out,
               leave=False, bar_format="{desc}: {percentage:3.0f}%|{bar}| {postfix}")
    last_segment = -1
    t_end = time.monotonic() + task_timeout_s
    while ls.status.mode == controller_status_t.MODE_RUNNING and ls.status.task == trajectory:
        if time.monotonic() > t_end:
            res.success_reason = f"task did not finish within {task_timeout_s:.0f} s"
            break
        _handle(lc, 50)
        st = ls.status
        pct = min(99, int(100 * (st.segment_index + st.segment_progress) / n_segments))
        if st.segment_index != last_segment and st.segment_index >= 0 and progress and not out.isatty():
            errs = "  ".join(f"{ARM_NAMES[Arm(a.arm)]} |e_z| {abs(a.e[2]) * 100:.1f} cm" for a in st.arms if a.arm in used)
            print(f"{trajectory}: {pct:3d}%  segment {st.segment_index + 1}/{n_segments} {st.segment!r}  {errs}",
                  file=out, flush=True)
            last_segment = st.segment_index
        bar.set_postfix_str(f"{st.segment} ({st.segment_index + 1}/{n_segments})")
        bar.n = pct
        bar.refresh()
    bar.close()


def _n_segments(trajectory: str) -> int:
    from rt_controller.trajectories import TRAJECTORIES

    traj = TRAJECTORIES.get(trajectory)
    return len(traj.segments) if traj is not None else 1


def _summarise(res: EpisodeResult, ls: _Listener, used: set[int], out: Any) -> None:
    running = [(s, gt) for s, gt in ls.samples if s.mode == controller_status_t.MODE_RUNNING and s.task == res.trajectory]
    recs: dict[str, EpisodeRecorder] = {}
    for st, gt in running:
        for a in st.arms:
            if a.arm not in used:
                continue  # an arm the task does not use holds still; its figures mean nothing
            name = ARM_NAMES[Arm(a.arm)]
            force = float(gt.hand_contact_force[a.arm]) if gt is not None else 0.0
            vec = list(gt.hand_external_force[3 * a.arm:3 * a.arm + 3]) if gt is not None else None
            recs.setdefault(name, EpisodeRecorder()).add(a, force, vec, known=gt is not None)
    outcome = judge(res.scene, [Sample(st.segment, gt) for st, gt in running if gt is not None])
    if not res.success_reason:
        res.success, res.success_reason = outcome.success, outcome.reason
    print(f"task {res.trajectory!r}: {'SUCCESS' if res.success else 'FAILED'} — {res.success_reason}", file=out)
    for name, rec in recs.items():
        m = arm_metrics(rec)
        res.arms[name] = asdict(m)
        res.series[name] = {"x_ref": rec.x_ref, "x": rec.x, "e": rec.e, "F_virt": rec.F_virt,
                            "contact_force": [[c] for c in rec.contact_force], "F_ext": rec.F_ext,
                            "F_true": rec.F_true}
        print(f"  {name:>5} arm: K_z {m.K_z:g}  D_z {m.D_z:g}  mean|e_z| {m.mean_abs_e_z_m * 100:.2f} cm  "
              f"max|e_z| {m.max_abs_e_z_m * 100:.2f} cm  max|F_virt,z| {m.max_abs_F_virt_z:.3f}  "
              f"peak contact {m.max_contact_force_N:.1f} N  corr(|F_virt|, contact) {m.f_virt_contact_corr:.2f}  "
              f"corr(|F_ext|, contact) {m.f_ext_contact_corr:.2f}  F_ext rms error {m.f_ext_rms_error_N:.1f} N  "
              f"{f'over its force limit on {m.force_limited_ticks} ticks  ' if m.force_limited_ticks else ''}"
              f"({m.ticks} ticks)", file=out)
    if res.faults:
        print(f"  controller faults: {res.faults}", file=out)
    if ls.contract_errors:
        print(f"  contract errors seen on the bus: {len(ls.contract_errors)} (first: {ls.contract_errors[0]})", file=out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.episode", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", required=True, help="scene the sim bridge runs (for the success rule)")
    parser.add_argument("--timeout", type=positive_float, default=300.0, help="[s] wall time for each waiting stage")
    parser.add_argument("--task-timeout", type=positive_float, default=180.0, help="[s] wall time for the task itself")
    parser.add_argument("--json-out", type=Path, help="write the result (with time series) as JSON")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--record", type=Path, metavar="RRD",
                        help="also record the run live as a Rerun recording (a launcher.record process)")
    args = parser.parse_args(argv)
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: _STOP.set())
    recorder = None
    if args.record is not None:
        from launcher.record import start_recorder

        recorder = start_recorder(args.record)
    try:
        res = run_episode(args.scene, args.timeout, args.task_timeout, progress=not args.no_progress)
    except TimeoutError as exc:
        print(f"episode: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("episode: stopped before the end", file=sys.stderr)
        return 130
    finally:
        if recorder is not None:
            from launcher.record import stop_recorder

            print(stop_recorder(recorder).strip(), file=sys.stderr)
    if args.json_out:
        args.json_out.parent.mkdir(parents=True, exist_ok=True)
        args.json_out.write_text(json.dumps(asdict(res), indent=1, default=float))
    if not res.ran:
        return 3
    return 0 if res.success else 1


if __name__ == "__main__":
    raise SystemExit(main())
