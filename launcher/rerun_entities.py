"""Stack messages -> Rerun entities (pure: no recording stream, no bus, no file).

Every function here turns decoded contract messages into plain descriptions of what to log:
:class:`Row` (one ``rr.log`` call) and :class:`Columns` (one ``rr.send_columns`` call, many ticks at
once). :class:`launcher.recorder.RunRecorder` sends them to a recording; the tests check them
directly. Entity tree (``ARM`` is ``left`` / ``right``, every vector in the world frame):

- ``camera/head``: head-camera frames (``EncodedImage``: JPEG/PNG)
- ``perception/trace``: one ``TextLog`` per question asked, then the label
- ``perception/label``: the label and its whole question trace (``TextDocument``)
- ``events/gains``: gain sets received, gain switches and transitions (``TextLog``)
- ``events/controller``: mode, task, segment, rejection, fault events (``TextLog``)
- ``events/task_command``: START / STOP commands (``TextLog``)
- ``events/recorder``: messages that failed to decode (``TextLog``, from :mod:`launcher.recorder`)
- ``world/table``: the sim's table top (``Boxes3D``, static; sim logs only)
- ``world/objects/NAME``: scene object positions from ``SIM_GROUND_TRUTH`` (``Points3D``)
- ``world/contacts``: contact forces at the contact points, 1 cm per N (``Arrows3D``)
- ``world/hands/ARM/{x_ref,x_cmd,x}``: reference / command / measured hand position (``Points3D``)
- ``world/paths/ARM/{x_ref,x_cmd,x}``: the same as paths so far (``LineStrips3D``)
- ``plots/ARM/{e,de,F_virt,K,D}``: impedance telemetry, 3 series each (``Scalars``)
- ``plots/ARM/F_ext``: estimated external force [N] (``arm_status_t.F_ext``; skipped for an older contract without it)
- ``plots/ARM/contact_force``: the simulator's true hand contact force [N]
- ``plots/controller/{segment_index,mode}``: as numbers, to line events up with the plots

Timelines: ``lcm_log_time`` (the time the message was logged: lcm-logger's receive time, or the
live recorder's) and ``tick`` (the controller tick; messages between ticks get the last tick seen,
0 before the first).
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from lcm_types import camera_image_t, controller_status_t, qa_step_t, task_command_t

__all__ = [
    "LOG_TIME",
    "TICK",
    "Columns",
    "Row",
    "StatusSample",
    "arm_name",
    "blueprint",
    "camera_row",
    "gain_set_rows",
    "ground_truth_columns",
    "label_rows",
    "path_columns",
    "series_style_rows",
    "status_columns",
    "status_events",
    "table_row",
    "task_command_row",
]

LOG_TIME = "lcm_log_time"
TICK = "tick"
HAND_KINDS = ("x_ref", "x_cmd", "x")
_HAND_COLORS = {"x_ref": (80, 160, 255), "x_cmd": (255, 170, 0), "x": (60, 200, 90)}  # [RGB]
_SERIES_3 = ("e", "de", "F_virt", "F_ext", "K", "D")
_MODE = {controller_status_t.MODE_WAIT_STATE: "WAIT_STATE", controller_status_t.MODE_IDLE: "IDLE",
         controller_status_t.MODE_RUNNING: "RUNNING", controller_status_t.MODE_HOLD_STALE: "HOLD_STALE",
         controller_status_t.MODE_HOLD_FAULT: "HOLD_FAULT"}
_ANSWER = {qa_step_t.ANSWER_NO: "NO", qa_step_t.ANSWER_YES: "YES", qa_step_t.ANSWER_UNKNOWN: "UNKNOWN"}
PATH_DECIMATION = 5  # a path keeps every 5th tick (10 Hz) plus the latest: enough to see, small on disk


@dataclass(frozen=True)
class Row:
    """One ``rr.log`` call.

    Attributes:
        entity: entity path.
        archetype: what to log (a rerun archetype).
        log_time_s: [s] since the epoch, on the ``lcm_log_time`` timeline; ignored when static.
        tick: controller tick on the ``tick`` timeline; ignored when static.
        static: log once for all times (styles, the table).
    """

    entity: str
    archetype: Any
    log_time_s: float = 0.0
    tick: int = 0
    static: bool = False


@dataclass(frozen=True)
class Columns:
    """One ``rr.send_columns`` call: ``len(ticks)`` rows of one entity.

    Attributes:
        entity: entity path.
        log_time_s: [s] since the epoch, shape (N,).
        ticks: controller ticks, shape (N,).
        columns: the component columns (``Archetype.columns(...)``), N rows.
    """

    entity: str
    log_time_s: np.ndarray
    ticks: np.ndarray
    columns: Any

    def __len__(self) -> int:
        return len(self.ticks)


@dataclass(frozen=True)
class StatusSample:
    """One controller status as logged, with the ground truth of the state it was computed from.

    Attributes:
        log_time_s: [s] since the epoch, when the status was logged.
        status: the ``controller_status_t`` (tick >= 0).
        gt: the ``sim_ground_truth_t`` with ``state_seq == status.state_seq``, or None (hardware,
            or the ground truth was not logged).
    """

    log_time_s: float
    status: Any
    gt: Any = None


def arm_name(arm: int) -> str:
    """``arm_gains_t.ARM_*`` -> ``"left"`` / ``"right"`` (entity path part)."""
    return "left" if arm == 0 else "right"


def _times(samples: Sequence[StatusSample]) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([s.log_time_s for s in samples], dtype=np.float64),
            np.array([s.status.tick for s in samples], dtype=np.int64))


def status_columns(samples: Sequence[StatusSample]) -> list[Columns]:
    """Per-tick telemetry of a batch of consecutive statuses: hand points and the time series.

    Each arm present in a status gets ``world/hands/ARM/{x_ref,x_cmd,x}`` (one point per tick) and
    ``plots/ARM/{e,de,F_virt,K,D}`` (3 series per tick); ``plots/ARM/F_ext`` only when the status
    type carries ``F_ext`` (a later contract version); ``plots/ARM/contact_force`` for the ticks
    whose ground truth is known. Statuses with another set of arms than the first are skipped for
    the per-arm columns (the controller always publishes the same arms).
    """
    if not samples:
        return []
    log_t, ticks = _times(samples)
    out = [
        Columns("plots/controller/segment_index", log_t, ticks,
                rr.Scalars.columns(scalars=np.array([s.status.segment_index for s in samples], dtype=np.float64))),
        Columns("plots/controller/mode", log_t, ticks,
                rr.Scalars.columns(scalars=np.array([s.status.mode for s in samples], dtype=np.float64))),
    ]
    arms = [a.arm for a in samples[0].status.arms]
    keep = [i for i, s in enumerate(samples) if [a.arm for a in s.status.arms] == arms]
    if not keep:
        return out
    kt, kk = log_t[keep], ticks[keep]
    for j, arm in enumerate(arms):
        name = arm_name(arm)
        per = [samples[i].status.arms[j] for i in keep]
        for kind in HAND_KINDS:
            pos = np.array([getattr(a, kind) for a in per], dtype=np.float64)
            n = len(per)
            points = rr.Points3D.columns(positions=pos, radii=[0.01] * n, colors=[_HAND_COLORS[kind]] * n).partition([1] * n)
            out.append(Columns(f"world/hands/{name}/{kind}", kt, kk, points))
        for field in _SERIES_3:
            if not hasattr(per[0], field):
                continue  # F_ext: only where the contract carries it
            values = np.array([getattr(a, field) for a in per], dtype=np.float64)
            out.append(Columns(f"plots/{name}/{field}", kt, kk, rr.Scalars.columns(scalars=values)))
        with_gt = [i for i in keep if samples[i].gt is not None]
        if with_gt:
            force = np.array([[float(samples[i].gt.hand_contact_force[arm])] for i in with_gt])
            out.append(Columns(f"plots/{name}/contact_force", log_t[with_gt], ticks[with_gt],
                               rr.Scalars.columns(scalars=force)))
    return out


def path_columns(history: dict[tuple[str, str], list[list[float]]], samples: Sequence[StatusSample]) -> list[Columns]:
    """Extend the hand paths with a batch of statuses and return each path so far, as one row.

    ``history`` maps (arm name, kind) to the decimated points so far and is updated in place (the
    caller keeps it between batches). Each path is logged at the batch's last tick, so scrubbing
    the timeline shows the path up to that point.
    """
    if not samples:
        return []
    last = samples[-1]
    out = []
    for arm_status in last.status.arms:
        name = arm_name(arm_status.arm)
        for kind in HAND_KINDS:
            pts = history.setdefault((name, kind), [])
            for s in samples:
                if s.status.tick % PATH_DECIMATION == 0:
                    a = next((x for x in s.status.arms if x.arm == arm_status.arm), None)
                    if a is not None:
                        pts.append([float(v) for v in getattr(a, kind)])
            strip = [*pts, [float(v) for v in getattr(arm_status, kind)]]
            cols = rr.LineStrips3D.columns(strips=[strip], colors=[_HAND_COLORS[kind]], radii=[0.003])
            out.append(Columns(f"world/paths/{name}/{kind}", np.array([last.log_time_s]), np.array([last.status.tick]), cols))
    return out


def ground_truth_columns(samples: Sequence[StatusSample]) -> list[Columns]:
    """Object positions and contact forces of the batch's ticks that carry ground truth."""
    with_gt = [s for s in samples if s.gt is not None]
    if not with_gt:
        return []
    log_t, ticks = _times(with_gt)
    out = []
    names = sorted({o.name for s in with_gt for o in s.gt.objects})
    for name in names:
        rows = [(i, next(o for o in s.gt.objects if o.name == name)) for i, s in enumerate(with_gt)
                if any(o.name == name for o in s.gt.objects)]
        idx = [i for i, _ in rows]
        pos = np.array([o.position for _, o in rows], dtype=np.float64)
        cols = rr.Points3D.columns(positions=pos, labels=[name] * len(rows), radii=[0.015] * len(rows)).partition([1] * len(rows))
        out.append(Columns(f"world/objects/{name}", log_t[idx], ticks[idx], cols))
    lengths = [len(s.gt.contacts) for s in with_gt]
    contacts = [c for s in with_gt for c in s.gt.contacts]
    if contacts:
        origins = np.array([c.position for c in contacts], dtype=np.float64)
        vectors = np.array([c.force for c in contacts], dtype=np.float64) * 0.01  # 1 cm per N
        cols = rr.Arrows3D.columns(origins=origins, vectors=vectors, colors=[(230, 40, 40)] * len(contacts)).partition(lengths)
        out.append(Columns("world/contacts", log_t, ticks, cols))
    return out


def status_events(prev: Any, cur: Any) -> list[tuple[str, str, str]]:
    """What changed from status ``prev`` (None for the first) to ``cur``.

    Returns:
        (entity, level, text) per event: mode / task / segment changes, faults and rejections on
        ``events/controller``; gain switches (active / pending gain set, transition start and end)
        on ``events/gains``.
    """
    ev: list[tuple[str, str, str]] = []
    ctl, gains = "events/controller", "events/gains"
    first = prev is None
    if first or cur.mode != prev.mode:
        level = "WARN" if cur.mode in (controller_status_t.MODE_HOLD_STALE, controller_status_t.MODE_HOLD_FAULT) else "INFO"
        reason = f": {cur.fault_reason}" if cur.fault_reason else ""
        ev.append((ctl, level, f"mode {_MODE.get(cur.mode, cur.mode)}{reason}"))
    if not first and cur.task != prev.task:
        ev.append((ctl, "INFO", f"task {cur.task!r} started" if cur.task else f"task {prev.task!r} ended"))
    if cur.segment_index >= 0 and (first or cur.segment_index != prev.segment_index or cur.task != prev.task):
        ev.append((ctl, "INFO", f"segment {cur.segment_index} {cur.segment!r} ({cur.task})"))
    if not first and cur.rejected_count > prev.rejected_count:
        ev.append((ctl, "WARN", f"rejected ({cur.rejected_count - prev.rejected_count}): {cur.last_rejection_reason}"))
    if not first and cur.fault_count > prev.fault_count:
        ev.append((ctl, "ERROR", f"fault: {cur.last_fault_reason}"))
    if not first and cur.overrun_count > prev.overrun_count:
        ev.append((ctl, "WARN", f"overrun (total {cur.overrun_count})"))
    if not first and bool(cur.stability_ok) != bool(prev.stability_ok):
        ev.append((gains, "INFO" if cur.stability_ok else "WARN",
                   "stability condition holds again" if cur.stability_ok else "stability condition violated"))
    if first or cur.active_gain_seq != prev.active_gain_seq:
        ks = "  ".join(f"{arm_name(a.arm)} K={_vec(a.K)} D={_vec(a.D)}" for a in cur.arms)
        which = "controller default" if cur.active_gain_seq < 0 else f"gain set {cur.active_gain_seq}"
        ev.append((gains, "INFO", f"active gains: {which}  {ks}"))
    if not first and cur.pending_gain_seq != prev.pending_gain_seq and cur.pending_gain_seq >= 0:
        ev.append((gains, "INFO", f"gain set {cur.pending_gain_seq} pending until the next task boundary"))
    if not first and bool(cur.gain_transition) != bool(prev.gain_transition):
        applied = "  ".join(f"{arm_name(a.arm)} K={_vec(a.K)} D={_vec(a.D)}" for a in cur.arms)
        ev.append((gains, "INFO", "rate-limited gain transition " + ("started" if cur.gain_transition else f"done: {applied}")))
    return ev


def _vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(f"{x:g}" for x in v) + "]"


def label_rows(label: Any, log_time_s: float, tick: int) -> list[Row]:
    """A ``task_label_t``: one trace line per question, the label line, and the whole trace as a document."""
    oracle = " [ORACLE: simulator ground truth, not a VLM]" if label.is_oracle else ""
    rows = []
    lines = [f"**backend** {label.backend}{oracle}", ""]
    for i, s in enumerate(label.trace, 1):
        answer = _ANSWER.get(s.answer, "?")
        p = f" p(yes)={s.probability:.2f}" if s.probability >= 0 else ""
        text = f"{i}. {s.question} -> {answer}{p} ({s.elapsed_ms:.1f} ms) raw={s.raw_answer!r}"
        rows.append(Row("perception/trace", rr.TextLog(text, level="DEBUG"), log_time_s, tick))
        lines.append(f"{i}. {s.question} → **{answer}**{p}  `{s.raw_answer}`")
    why = f" ({label.unknown_reason})" if label.unknown_reason else ""
    rows.append(Row("perception/trace", rr.TextLog(f"label: {label.label!r}{why}{oracle}", level="INFO"), log_time_s, tick))
    lines += ["", f"**label** {label.label}{why}", f"({label.inference_ms:.1f} ms, tree {label.question_tree_version})"]
    objects = list(label.objects[:max(0, int(label.num_objects))])
    for o in objects:
        lines.append(f"- {arm_name(o.arm)} arm's {o.object or 'object'}: {_vec(o.position)} m, pixel {_vec(o.pixel)}, "
                     f"±{o.uncertainty * 100:.1f} cm ({o.method})")
    if label.localisation_reason:
        lines.append(f"- localisation: {label.localisation_reason}")
    rows.append(Row("perception/label", rr.TextDocument("\n".join(lines), media_type="text/markdown"), log_time_s, tick))
    if objects:  # where perception put them, in the 3-D view beside the hands
        rows.append(Row("world/objects", rr.Points3D([list(o.position) for o in objects], radii=0.012,
                                                      colors=[(230, 60, 200)] * len(objects),
                                                      labels=[f"{arm_name(o.arm)}: {o.object}" for o in objects]),
                        log_time_s, tick))
    return rows


def gain_set_rows(g: Any, log_time_s: float, tick: int) -> list[Row]:
    """A ``gain_set_t`` as received (a proposal: the switch itself shows in :func:`status_events`)."""
    ood = "  OUT OF DISTRIBUTION (default gains)" if g.out_of_distribution or g.is_default else ""
    head = f"gain set {g.seq}: task {g.task_id or '-'!r} (score {g.task_score:.3f}) trajectory {g.trajectory or '-'!r}{ood}"
    arms = "  ".join(f"{arm_name(a.arm)} K={_vec(a.K)} D={_vec(a.D)} gripper {a.gripper_id or '-'!r}" for a in g.arms)
    level = "WARN" if ood else "INFO"
    return [Row("events/gains", rr.TextLog(f"{head}  {arms}", level=level), log_time_s, tick)]


def task_command_row(cmd: Any, log_time_s: float, tick: int) -> Row:
    """A ``task_command_t``."""
    what = {task_command_t.COMMAND_START: "START", task_command_t.COMMAND_STOP: "STOP"}.get(cmd.command, "?")
    text = f"{what} {cmd.trajectory!r} with gain set {cmd.gain_set_seq} (command seq {cmd.seq})" if what == "START" else what
    if what == "START" and cmd.num_objects > 0:
        text += " laid out from " + ", ".join(f"{arm_name(o.arm)} {o.object or 'object'} at {_vec(o.position)}"
                                              for o in cmd.objects[:max(0, int(cmd.num_objects))])
    return Row("events/task_command", rr.TextLog(text, level="INFO"), log_time_s, tick)


def camera_row(img: Any, log_time_s: float, tick: int, jpeg_quality: int = 85) -> Row | None:
    """A ``camera_image_t`` as an encoded image (raw RGB8 frames are JPEG-compressed: ~20x smaller).

    Returns None for a frame whose size does not match its header.
    """
    if img.pixel_format == camera_image_t.PIXEL_PNG:
        return Row("camera/head", rr.EncodedImage(contents=bytes(img.data), media_type="image/png"), log_time_s, tick)
    if img.pixel_format == camera_image_t.PIXEL_JPEG:
        return Row("camera/head", rr.EncodedImage(contents=bytes(img.data), media_type="image/jpeg"), log_time_s, tick)
    stride = img.row_stride or 3 * img.width
    if img.width <= 0 or img.height <= 0 or len(img.data) < stride * img.height:
        return None
    from PIL import Image

    rows = np.frombuffer(bytes(img.data), dtype=np.uint8)[: stride * img.height].reshape(img.height, stride)
    pixels = np.ascontiguousarray(rows[:, : 3 * img.width].reshape(img.height, img.width, 3))
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, format="JPEG", quality=jpeg_quality)
    return Row("camera/head", rr.EncodedImage(contents=buf.getvalue(), media_type="image/jpeg"), log_time_s, tick)


def table_row(gt: Any) -> Row | None:
    """The sim's table top as a static box, for a ground-truth message of a sim scene (None otherwise)."""
    if not gt.scene:
        return None
    from sim_bridge.scenes import TABLE_CENTER_XY, TABLE_HALF_SIZE, TABLE_TOP_Z

    box = rr.Boxes3D(centers=[[TABLE_CENTER_XY[0], TABLE_CENTER_XY[1], TABLE_TOP_Z - 0.02]],
                     half_sizes=[[TABLE_HALF_SIZE[0], TABLE_HALF_SIZE[1], 0.02]], colors=[(150, 110, 70)])
    return Row("world/table", box, static=True)


def series_style_rows(arms: Sequence[int], *, has_f_ext: bool = False) -> list[Row]:
    """Static series names and colours for the plots of ``arms`` (``F_ext`` only when the status carries it)."""
    rows = []
    fields = [f for f in _SERIES_3 if f != "F_ext" or has_f_ext]
    for arm in arms:
        name = arm_name(arm)
        # the right arm in strong colours, the left in pale ones
        colors = [(230, 60, 60), (60, 190, 60), (70, 110, 250)] if arm else [(250, 170, 170), (170, 230, 170), (170, 190, 250)]
        for field in fields:
            lines = rr.SeriesLines(names=[f"{name} {field} {axis}" for axis in "xyz"], colors=colors)
            rows.append(Row(f"plots/{name}/{field}", lines, static=True))
        contact_color = (255, 255, 255) if arm else (150, 150, 150)
        rows.append(Row(f"plots/{name}/contact_force", rr.SeriesLines(names=[f"{name} true contact [N]"],
                                                                       colors=[contact_color]), static=True))
    rows.append(Row("plots/controller/segment_index", rr.SeriesLines(names=["segment index"]), static=True))
    rows.append(Row("plots/controller/mode", rr.SeriesLines(names=["mode (0 wait, 1 idle, 2 run, 3/4 hold)"]), static=True))
    return rows


def _per_arm(*fields: str) -> list[str]:
    return [f"plots/{arm}/{field}" for arm in ("left", "right") for field in fields]


def blueprint() -> rrb.Blueprint:
    """The default layout: 3D world and camera on the left, plots in the middle, label and events on the right."""
    # Looking at the table from behind and above the robot's right shoulder (world: x forward, z up).
    eye = rrb.EyeControls3D(position=[0.1, -0.6, 1.15], look_target=[0.5, -0.15, 0.8], eye_up=[0.0, 0.0, 1.0])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="world: hand x_ref (blue) / x_cmd (orange) / x (green), objects, contacts",
                                  eye_controls=eye),
                rrb.Spatial2DView(origin="camera", name="head camera"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots", contents=_per_arm("e"), name="e = x_ref - x [m]"),
                rrb.TimeSeriesView(origin="plots", contents=_per_arm("F_virt", "F_ext", "contact_force"),
                                   name="F_virt [virtual N], F_ext, true contact [N]"),
                rrb.TimeSeriesView(origin="plots", contents=_per_arm("K", "D"), name="K, D applied"),
                rrb.TimeSeriesView(origin="plots", contents=[*_per_arm("de"), "plots/controller/**"],
                                   name="de [m/s], segment, mode"),
            ),
            rrb.Vertical(
                rrb.TextDocumentView(origin="perception/label", name="label + question trace"),
                rrb.TextLogView(origin="/", contents=["events/**", "perception/trace"], name="events"),
                row_shares=[2, 3],
            ),
            column_shares=[4, 4, 3],
        ),
        rrb.BlueprintPanel(state="hidden"),
        rrb.SelectionPanel(state="hidden"),
        rrb.TimePanel(state="collapsed", timeline=TICK),
    )
