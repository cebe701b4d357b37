"""The bridge process: LCM <-> DDS (+ CAN) I/O around :class:`hw_bridge.bridge_core.BridgeCore`.

The loop is read -> update -> write on **absolute deadlines** of the bridge period (overruns are
counted, never caught up by bursts)::

    start-up window: listen for other writers/publishers (single-writer rule), wait for rt/lowstate
    then:        the gripper backend's first state (Dex1-1: both rt/dex1/*/state, else refuse to start)
    every tick:  newest rt/lowstate (SDK CRC checked) + newest G1_COMMAND + gripper state
                 -> BridgeCore.tick -> G1_STATE -> rt/arm_sdk LowCmd_ (SDK CRC) + gripper commands

G1_STATE leaves right after the reading is mapped (before the DDS writes), so the state-triggered
controller computes its answer while the bridge writes; that answer goes out on the next tick's
rt/arm_sdk write (one bridge period of command latency, the shortest a periodic writer allows).
Real-time scheduling (:mod:`lcm_types.realtime`, ``BridgeOptions.realtime``) is applied after the
start-up window, before the loop; the collector runs between ticks.

Gripper backends (:mod:`hw_bridge.gripper_backend`): Dex1-1 over DDS (a stock G1), our CAN frames,
or none.

SIGINT/SIGTERM: the first one ramps the arms down (2 s) and exits when released; a second one
switches to the emergency ramp (0.5 s). The process never just stops sending at weight > 0.
"""

from __future__ import annotations

import json
import logging
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from g1_description.joint_command import JointCommand
from g1_description.robot import CONTROL_PERIOD_S
from hw_bridge.bridge_core import BridgeCore, TickInputs
from hw_bridge.command_mapping import arm_sdk_lowcmd
from hw_bridge.config import BridgeConfig
from hw_bridge.dds_link import DdsLink
from hw_bridge.dex1_link import Dex1Config, Dex1Grippers
from hw_bridge.errors import HwBridgeError, NoLowStateError, SingleWriterError
from hw_bridge.g1_motors import ARM_SDK_TOPIC, DEX1_CMD_TOPICS, EMULATED_G1_MARK, LOWCMD_TOPIC
from hw_bridge.gripper_backend import GripperBackend
from hw_bridge.gripper_bus import GripperBus, GripperCanConfig
from hw_bridge.limits import arm_limits_from_model
from hw_bridge.sanitiser import GripperLimits
from hw_bridge.single_writer import StartupObservations
from hw_bridge.state_mapping import arm_reading, lowstate_crc_ok
from hw_bridge.weight_ramp import BringUpState
from lcm_types import channels, robot_state_t
from lcm_types.bus import open_lcm
from lcm_types.codec import decode, encode
from lcm_types.errors import ContractError
from lcm_types.publisher_watch import PublisherWatch, state_plausibility
from lcm_types.realtime import GcBetweenTicks, RealtimeConfig, apply_realtime, handle_until
from lcm_types.text_limits import RateLimitedLog

__all__ = ["BridgeOptions", "run_bridge"]

log = logging.getLogger("hw_bridge")
_rl = RateLimitedLog(log)  # bad input is logged at most once a second per kind, with a count
_WRITER_CHECK_EVERY_TICKS = 25
_MAX_CONSECUTIVE_ERRORS = 50  # then the loop cannot ramp anyway: stop with the error


@dataclass(frozen=True, kw_only=True)
class BridgeOptions:
    """Everything the process needs besides the safety config.

    Attributes:
        network_interface: interface the G1 is on (``lo`` for the emulated G1).
        domain_id: DDS domain (0 on a real G1).
        config: safety and timing settings.
        grippers: the gripper backend: Dex1-1 over DDS, our CAN frames, or ``None`` (no grippers).
        lowstate_wait_s: [s] how long to wait for the first ``rt/lowstate`` after the start-up window.
        max_ticks: stop (ramp down) after this many ticks; 0 = run until signalled.
        record_path: JSONL file with one line per command the bridge sent (or would send in a dry run).
        summary_path: JSON file written at exit: counters, final state, reasons.
        log_every_ticks: period of the one-line status log.
        realtime: real-time scheduling of the loop (off when built in process; the CLI turns it on).
    """

    network_interface: str
    domain_id: int = 0
    config: BridgeConfig = field(default_factory=BridgeConfig)
    grippers: Dex1Config | GripperCanConfig | None = None
    lowstate_wait_s: float = 3.0
    max_ticks: int = 0
    record_path: Path | None = None
    summary_path: Path | None = None
    log_every_ticks: int = 50
    realtime: RealtimeConfig = field(default_factory=lambda: RealtimeConfig(enabled=False))


class _Signals:
    def __init__(self) -> None:
        self.count = 0
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._on)

    def _on(self, signum: int, _frame: Any) -> None:
        self.count += 1
        log.warning("signal %d (%d): %s", signum, self.count, "ramping down" if self.count == 1 else "EMERGENCY ramp")


def _gripper_limits() -> GripperLimits:
    from g1_description import GRIPPER_EFFORT_MAX, GRIPPER_Q_MAX

    return GripperLimits(q_max=float(GRIPPER_Q_MAX), effort_max=float(GRIPPER_EFFORT_MAX))


def _describe(cmd: JointCommand, weight: float, state: str, crc: int) -> str:
    q = np.round(cmd.q_des, 3).tolist()
    return f"state={state} weight={weight:.3f} q_des L={q[:7]} R={q[7:]} kp0={cmd.kp[0]:g} crc=0x{crc:08x}"


def run_bridge(opts: BridgeOptions) -> int:
    """Run the bridge until stopped; return the exit code.

    Returns:
        0 after a normal stop and release; 1 when it ended released after an emergency.

    Raises:
        SingleWriterError: the single-writer check refused to start (nothing was sent).
        NoLowStateError: no ``rt/lowstate`` arrived (nothing was sent).
        NoGripperStateError: the Dex1-1 backend got no ``rt/dex1/*/state`` (nothing was sent).
        DdsUnavailableError: the DDS domain could not be opened.
    """
    cfg = opts.config
    summary: dict[str, Any] = {"dry_run": cfg.dry_run, "interface": opts.network_interface, "domain_id": opts.domain_id}
    lc = open_lcm()
    pending: dict[str, Any] = {"command": None}
    obs = StartupObservations()
    starting = True
    contract_errors = 0

    # A second publisher of G1_COMMAND (our input) or of G1_STATE (our output, which we hear back on
    # the bus) at any time, not only in the start-up window: the shared seq-stream watch.
    command_watch = PublisherWatch(channels.JOINT_COMMAND)
    state_watch = PublisherWatch(channels.ROBOT_STATE)

    def on_command(channel: str, data: bytes) -> None:
        nonlocal contract_errors
        try:
            msg = decode(channels.JOINT_COMMAND, data)
        except ContractError as exc:
            contract_errors += 1
            _rl.log(logging.ERROR, "command rejected", "G1_COMMAND rejected: %s", exc)
            return
        if starting:
            obs.note_command_seq(msg.seq)
        kind = state_plausibility(msg.q_des, msg.dq_des)
        if kind == "implausible":  # random bytes that decoded: not a publisher, never a command
            contract_errors += 1
            _rl.log(logging.ERROR, "command rejected", "G1_COMMAND rejected: a target beyond any G1 arm joint")
            return
        if kind == "finite":  # a non-finite one goes on to the sanitiser, which refuses it with the reason
            seen = command_watch.observe(msg.seq, bytes(data))
            if seen.duplicate:
                return
        if command_watch.second_publisher:
            return
        pending["command"] = JointCommand.from_lcm(msg)

    def on_state(channel: str, data: bytes) -> None:
        if starting:
            try:
                obs.note_robot_state(decode(channels.ROBOT_STATE, data).source)
            except ContractError:
                obs.note_robot_state(-1)
            return
        try:  # only a state that decodes is some publisher's: garbage cannot fake a second one
            msg = decode(channels.ROBOT_STATE, data)
        except ContractError as exc:
            _rl.log(logging.WARNING, "state rejected", "G1_STATE (not ours) rejected: %s", exc)
            return
        if state_plausibility(msg.q, msg.dq) == "finite":  # random bytes that decode are not a publisher
            state_watch.observe(msg.seq, bytes(data))

    lc.subscribe(channels.JOINT_COMMAND, on_command)
    state_sub = lc.subscribe(channels.ROBOT_STATE, on_state)
    dds = DdsLink(opts.domain_id, opts.network_interface)
    reader = dds.lowstate_reader(depth=4)
    grippers: GripperBackend | None = None
    if isinstance(opts.grippers, GripperCanConfig):
        grippers = GripperBus(opts.grippers)
    elif isinstance(opts.grippers, Dex1Config):
        grippers = Dex1Grippers(dds, opts.grippers, dry_run=cfg.dry_run)
    record = opts.record_path.open("w") if opts.record_path else None

    def drain_lcm(timeout_s: float) -> None:
        end = time.monotonic() + max(0.0, timeout_s)
        while handle_until(lc, end) or time.monotonic() < end:
            pass

    newest_low: list[Any] = [None]
    crc_bad = 0

    def take_lowstate() -> Any:
        nonlocal crc_bad
        got = None
        # The robot sends 500 Hz: only the newest sample with a valid CRC is used, so the CRC (about
        # 0.2 ms in Python) is checked from the newest backwards, usually once per tick.
        for sample in reversed(DdsLink.take_valid(reader)):
            if cfg.check_lowstate_crc and not lowstate_crc_ok(sample):
                crc_bad += 1
                continue
            got = sample
            break
        if got is not None:
            newest_low[0] = got
        return got

    # Start-up window: the single-writer rule (hw_bridge.single_writer) and the first lowstate.
    log.info("start-up: listening %.1f s on DDS domain %d via %s and on LCM for other writers", cfg.startup_window_s,
             opts.domain_id, opts.network_interface)
    t_end = time.monotonic() + cfg.startup_window_s
    while time.monotonic() < t_end:
        drain_lcm(CONTROL_PERIOD_S)
        take_lowstate()
    obs.arm_sdk_writers = dds.foreign_writers(ARM_SDK_TOPIC)
    obs.lowcmd_writers = dds.foreign_writers(LOWCMD_TOPIC)
    starting = False
    del state_sub  # kept: after the window our own states come back, a foreign publisher shows as a second stream
    for warning in obs.warnings():
        log.warning(warning)
    verdict = obs.verdict()
    if isinstance(grippers, Dex1Grippers) and not verdict:
        dex1_writers = [w for t in DEX1_CMD_TOPICS for w in dds.foreign_writers(t)]
        if dex1_writers:  # e.g. xr_teleoperate still running: two writers would fight over the grippers
            verdict = f"another writer of rt/dex1/*/cmd: {', '.join(sorted(set(dex1_writers)))}"
    if verdict:
        summary.update(exit="single_writer", reason=verdict)
        _write_summary(opts.summary_path, summary)
        raise SingleWriterError(f"refusing to start: {verdict}")
    t_end = time.monotonic() + opts.lowstate_wait_s
    while newest_low[0] is None and time.monotonic() < t_end:
        drain_lcm(CONTROL_PERIOD_S)
        take_lowstate()
    if newest_low[0] is None:
        reason = (f"no rt/lowstate on DDS domain {opts.domain_id} via {opts.network_interface!r} within "
                  f"{cfg.startup_window_s + opts.lowstate_wait_s:.1f} s: check the interface (ip addr: same subnet as "
                  "the robot, 192.168.123.x) and the cyclonedds version (a G1 needs 0.10.x)")
        summary.update(exit="no_lowstate", reason=reason)
        _write_summary(opts.summary_path, summary)
        raise NoLowStateError(reason)
    if isinstance(grippers, Dex1Grippers):
        try:
            grippers.wait_for_state()
        except HwBridgeError as exc:
            summary.update(exit="no_gripper_state", reason=str(exc))
            _write_summary(opts.summary_path, summary)
            raise
    emulated = int(newest_low[0].reserve[0]) == EMULATED_G1_MARK
    source = robot_state_t.SOURCE_EMULATED_G1 if emulated else robot_state_t.SOURCE_HARDWARE
    core = BridgeCore(config=cfg, limits=arm_limits_from_model(), gripper_limits=_gripper_limits(), source=source,
                      gripper_timeout_ticks=opts.grippers.state_timeout_ticks if grippers is not None and opts.grippers else 0,
                      gripper_state_label=grippers.state_label if grippers is not None else "")
    writer = None if cfg.dry_run else dds.arm_sdk_writer()
    log.info("%s; %s G1; speed scale %g; %s", "DRY RUN: rt/arm_sdk writer NOT created, nothing is sent" if cfg.dry_run
             else "rt/arm_sdk writer created", "emulated" if emulated else "real", cfg.speed_scale,
             grippers.description if grippers is not None else "no grippers (--gripper none)")
    signals = _Signals()
    period = cfg.period_s
    gc_idle = GcBetweenTicks(apply_realtime(opts.realtime, "hw_bridge").gc_frozen)
    t0 = time.monotonic()
    overruns = 0
    max_weight_step = 0.0
    last_weight = 0.0
    stop_sent = emergency_sent = False
    k = 0
    k_prev = -1
    loops = 0
    exit_code = 0
    internal_error = ""
    consecutive_errors = 0
    while True:
        try:
            reading_msg = take_lowstate()
            if reading_msg is None and k_prev < 0:
                reading_msg = newest_low[0]  # the start-up window's sample: activate on the first tick
            reading = arm_reading(reading_msg, cfg.fault_motorstate_mask) if reading_msg is not None else None
            command, pending["command"] = pending["command"], None
            gripper_states = _poll_grippers(grippers)
            emergency, internal_error = internal_error, ""
            emergency = emergency or command_watch.second_publisher or state_watch.second_publisher
            if writer is not None and loops % _WRITER_CHECK_EVERY_TICKS == 0:
                others = dds.foreign_writers(ARM_SDK_TOPIC)
                if others:
                    emergency = f"second rt/arm_sdk writer appeared: {', '.join(others)}"
            stop = (signals.count >= 1 or (opts.max_ticks > 0 and k >= opts.max_ticks)) and not stop_sent
            if signals.count >= 2 and not emergency_sent:
                emergency, emergency_sent = "operator: second stop signal", True
            stop_sent = stop_sent or bool(stop)
            out = core.tick(TickInputs(reading=reading, command=command, grippers=gripper_states,  # type: ignore[arg-type]
                                       activate=(k_prev < 0), stop=bool(stop), emergency=emergency,
                                       elapsed_ticks=k - k_prev))
            k_prev = k
            if out.state is not None:  # first: the controller answers while the DDS writes below run
                lc.publish(channels.ROBOT_STATE, encode(channels.ROBOT_STATE, out.state))
            for event in out.events:
                (log.error if "EMERGENCY" in event or "refused" in event else log.info)("tick %d: %s", k, event)
            if out.command is not None and out.weight is not None:
                msg = arm_sdk_lowcmd(out.command, out.weight, newest_low[0].mode_machine, out.waist)
                max_weight_step = max(max_weight_step, abs(out.weight - last_weight))
                last_weight = out.weight
                level = logging.INFO if loops % opts.log_every_ticks == 0 else logging.DEBUG
                if writer is not None:
                    writer.write(msg)
                    gripper_lines = _send_grippers(grippers, out.command)
                else:
                    log.log(level, "DRY RUN would send rt/arm_sdk: %s",
                            _describe(out.command, out.weight, core.ramp.state.value, msg.crc))
                    # Only the Dex1 backend describes itself without sending (its writers do not exist).
                    gripper_lines = _send_grippers(grippers, out.command) if isinstance(grippers, Dex1Grippers) else []
                    for line in gripper_lines:
                        log.log(level, "DRY RUN would send %s", line)
                if record is not None:
                    record.write(json.dumps({"tick": k, "state": core.ramp.state.value, "weight": out.weight, "crc": int(msg.crc),
                                             "seq": out.command.seq, "q_des": out.command.q_des.tolist(),
                                             "gripper_q_des": out.command.gripper_q_des.tolist(),
                                             "gripper_effort_max": out.command.gripper_effort_max.tolist(),
                                             "gripper": gripper_lines, "dry_run": cfg.dry_run}) + "\n")
            if loops % opts.log_every_ticks == 0:
                log.info("tick %d: %s weight %.3f, sent %d, refused %d, clamps %s", k, core.ramp.state.value,
                         core.ramp.weight, core.counters["sent"], core.counters["refused"],
                         {n: v for n, v in core.counters.items() if n.startswith("clamp_")})
            if core.ramp.state is BringUpState.RELEASED and (stop_sent or core.ramp.latched_reason):
                if core.ramp.latched_reason and not stop_sent and not opts.max_ticks:
                    pass  # stay up after an emergency: keep publishing the state until the operator stops us
                else:
                    exit_code = 1 if core.ramp.latched_reason else 0
                    break
            if core.ramp.state is BringUpState.INACTIVE and stop_sent:
                break
        except Exception as exc:  # never die at weight > 0: turn an unexpected error into the emergency ramp
            consecutive_errors += 1
            internal_error = f"internal error in the bridge loop: {exc!r}"
            log.exception("tick %d: %s", k, internal_error)
            if consecutive_errors > _MAX_CONSECUTIVE_ERRORS:
                raise
        else:
            consecutive_errors = 0
        k += 1
        loops += 1
        gc_idle.collect()
        deadline = t0 + k * period
        now = time.monotonic()
        if now > deadline:
            overruns += 1
            missed = int((now - deadline) // period)
            if missed:
                k += missed  # skip the missed ticks instead of bursting
                deadline = t0 + k * period
        drain_lcm(deadline - time.monotonic())
    if record is not None:
        record.close()
    if grippers is not None:
        grippers.close()
    summary.update(exit="released" if exit_code == 0 else "emergency", ticks=k, overruns=overruns,
                   final_state=core.ramp.state.value, latched_reason=core.ramp.latched_reason,
                   counters=dict(core.counters), last_refusal=core.last_refusal, lowstate_crc_bad=crc_bad,
                   contract_errors=contract_errors, max_weight_step=max_weight_step, source=source,
                   gripper=_gripper_kind(grippers),
                   gripper_samples=list(grippers.samples) if isinstance(grippers, Dex1Grippers) else None)
    _write_summary(opts.summary_path, summary)
    log.info("exit: %s", json.dumps(summary))
    return exit_code


def _poll_grippers(grippers: GripperBackend | None) -> tuple[Any, Any]:
    # A CAN/DDS error (adapter unplugged, bus-off) must not stop the arm loop: the grippers then go
    # stale and robot_state_t reports it.
    if grippers is None:
        return (None, None)
    try:
        return tuple(grippers.poll())  # type: ignore[return-value]
    except Exception as exc:  # python-can raises CanError/OSError subclasses per backend
        log.warning("gripper receive failed: %r", exc)
        return (None, None)


def _send_grippers(grippers: GripperBackend | None, cmd: JointCommand) -> list[str]:
    if grippers is None:
        return []
    try:
        return grippers.send_targets(cmd.gripper_q_des.tolist(), cmd.gripper_effort_max.tolist())
    except Exception as exc:
        log.warning("gripper send failed: %r", exc)
        return [f"send failed: {exc!r}"]


def _gripper_kind(grippers: GripperBackend | None) -> str:
    if isinstance(grippers, Dex1Grippers):
        return "dex1"
    return "can" if isinstance(grippers, GripperBus) else "none"


def _write_summary(path: Path | None, summary: dict[str, Any]) -> None:
    if path is not None:
        path.write_text(json.dumps(summary, indent=2) + "\n")
