"""``make soak MINUTES=N``: the process stack for minutes or hours, faults on a schedule, a table of what held.

    python -m launcher.soak --minutes 30 [--json results/soak.json] [--isolated] [--faults LIST]

The stack runs as a deployment runs it, every part its own process: on the robot bus the
real-time controller (``python -m rt_controller``) and the sim bridge in real time (one per
episode, on that episode's scene and seed); on the ground bus retrieval (``retrieval serve``)
and perception (``perception serve``: the committed ``simcnn`` reads the head camera); between
the two buses a relay pair whose LAN link loses ``--loss`` of the frames (default 10 %; one-shot
frames, the gain set and task commands, sent three times as ``make demo --relay`` does).

This process is the operator and the referee. As the operator (ground bus) it waits for a label
inferred from the episode's images and the gain set answering it, STARTs the task the gain set
names, and STOPs it where the schedule says. As the referee (robot bus, not through the lossy
link) it receives every controller status and every ground truth: a status tick or a ground-truth
state missing from a stream is counted as lost, and each episode is judged by the task's success
rule (:func:`launcher.success.judge`) on the ground truth of the ticks the task ran.

Episode ``i`` runs scene ``SCENES[i % 9]`` at seed ``--seed-start + i // 9`` with the fault
``faults[i % len(faults)]`` (default :data:`FAULT_CYCLE`, five long, so every scene meets every
fault within 45 episodes):

* ``none``;
* ``kill-perception`` / ``kill-retrieval``: that process is SIGKILLed as the episode begins; the
  watchdog restarts it and the episode must still get its label and gains;
* ``kill-sim``: the episode's sim bridge is SIGKILLed once its states flow and is started again on
  the same scene (the controller sees a robot-side restart) before the task;
* ``stop-start``: a STOP during the task's first segment, then a START again (the controller plans
  a connecting move back to the task anchor); the episode is judged on the second run.

Between episodes the sim bridge is stopped and the next one started: the controller holds on the
stale stream and re-seeds on the new robot side every episode. Every process that dies is
restarted by the watchdog; a death that was not injected is counted as unexpected.

The table: episodes, successes per task (with ``--isolated``: beside the same scenes and seeds run
in one process, lockstep, no faults, :class:`IsolatedRun`: the isolated rate counts a run that
succeeds with the database's gains and whose camera image the in-process pipeline, simcnn and
retrieval, maps onto those gains; the episode alone is shown too), holds and their reasons,
restarts survived, per process RSS when it started, once warm (it had served its first episode)
and at the end (growth warm → end, per hour), file descriptors and threads, the controller's
overruns, lost statuses and ground truth; then the acceptance checks (:func:`checks`). Exit 0 when
every episode was judged (the stack did its part: no timeout waiting for a label, a gain set or
the controller), no process died unexpectedly and nothing was lost; else 1. The other checks are
reported, not part of the exit code (a short run's memory figures are noise).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any, Final

from launcher.demo import RelayLink
from launcher.success import Sample, judge
from lcm_types import channels, controller_status_t, task_command_t
from lcm_types.codec import decode, encode
from lcm_types.errors import ContractError
from runtime.bus import bus_url, open_lcm
from runtime.cli_args import positive_float
from runtime.ready import ReadyPipe, is_ready_message
from runtime.stop_flag import StopFlag
from runtime.text_limits import clip_text

__all__ = ["FAULTS", "FAULT_CYCLE", "EpisodePlan", "IsolatedRun", "Looks", "ProcSample", "StreamGaps", "checks", "episode_plan",
           "growth_per_hour", "process_row", "read_proc", "report", "run_soak"]

FAULTS: Final = ("none", "kill-perception", "kill-retrieval", "kill-sim", "stop-start")
FAULT_CYCLE: Final = FAULTS  # five long: coprime with the nine task scenes
STOP_AT_PROGRESS: Final = 0.4  # a stop-start's STOP: this far into the task's first segment
GAP_S: Final = 0.5  # [s] between that STOP and the second START (the operator's pause)
_MODE = controller_status_t
_HOLDS = (_MODE.MODE_HOLD_FAULT, _MODE.MODE_HOLD_STALE)
_QUEUE: Final = 5000  # per subscription: a long stall of this process loses nothing (50 Hz streams)
_STOP = StopFlag()


# ------------------------------------------------------------------------------------ pure parts
@dataclass(frozen=True)
class EpisodePlan:
    """Which scene, seed and fault episode ``index`` runs."""

    index: int
    scene: str
    seed: int
    fault: str


def episode_plan(index: int, scenes: Sequence[str], seed_start: int, faults: Sequence[str] = FAULT_CYCLE) -> EpisodePlan:
    """Episode ``index`` of the soak: the scenes in turn, a new seed each round, the faults in turn."""
    return EpisodePlan(index, scenes[index % len(scenes)], seed_start + index // len(scenes), faults[index % len(faults)])


@dataclass(frozen=True)
class ProcSample:
    """One look at a process in /proc: resident memory [KiB], open file descriptors, threads."""

    t: float
    pid: int
    rss_kib: int
    fds: int
    threads: int


def read_proc(pid: int, t: float | None = None, proc: Path = Path("/proc")) -> ProcSample | None:
    """The process's RSS, fd and thread count, or ``None`` when it is gone."""
    try:
        status = (proc / str(pid) / "status").read_text()
        fds = len(os.listdir(proc / str(pid) / "fd"))
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
    rss = int(fields.get("VmRSS", "0 kB").split()[0])
    threads = int(fields.get("Threads", "0").strip())
    return ProcSample(time.monotonic() if t is None else t, pid, rss, fds, threads)


@dataclass
class Looks:
    """A process's first look, its look at the end of the first episode it served (warmed up: models
    loaded, every lazy import done, allocator pools grown) and its last look."""

    first: ProcSample
    warm: ProcSample | None = None
    last: ProcSample | None = None

    def add(self, sample: ProcSample, *, episode_end: bool = False) -> None:
        self.last = sample
        if episode_end and self.warm is None:
            self.warm = sample

    @property
    def steady(self) -> tuple[ProcSample, ProcSample] | None:
        """(warm, last): the span the growth criterion reads; ``None`` before a second look after warm-up."""
        if self.warm is None or self.last is None or self.last.t <= self.warm.t:
            return None
        return self.warm, self.last


def growth_per_hour(first: ProcSample, last: ProcSample) -> float:
    """[MiB/h] RSS growth between two samples of one process (0 when they are the same instant)."""
    dt = last.t - first.t
    return 0.0 if dt <= 0 else (last.rss_kib - first.rss_kib) / 1024.0 / dt * 3600.0


@dataclass
class StreamGaps:
    """Messages missing from counters that should increase by one (a status tick, a state seq).

    A counter that goes down (or jumps by more than ``restart_jump``) is a new stream (a restarted
    publisher), not a loss.
    """

    restart_jump: int = 1_000_000
    last: int | None = None
    lost: int = 0
    received: int = 0
    streams: int = 0

    def add(self, value: int) -> None:
        """Account one message carrying ``value``."""
        self.received += 1
        if self.last is None or value <= self.last - 1 or value - self.last > self.restart_jump:
            self.streams += 1
        elif value > self.last + 1:
            self.lost += value - self.last - 1
        if self.last is None or value != self.last:
            self.last = value


# ----------------------------------------------------------------------------------- processes
@dataclass
class _Child:
    """One process of the stack, restartable; its output appended to ``log``."""

    name: str
    argv: list[str]
    env: dict[str, str]
    log: IO[bytes]
    proc: subprocess.Popen[bytes] | None = None
    pipe: ReadyPipe | None = None
    ready: bool = False
    _ready_buf: bytes = b""
    starts: int = 0
    injected: int = 0  # SIGKILLs the schedule sent
    unexpected: list[str] = field(default_factory=list)  # deaths nobody asked for
    looks: dict[int, Looks] = field(default_factory=dict)  # by pid

    def start(self) -> None:
        from launcher.supervisor import die_with_parent

        self.pipe = ReadyPipe()
        self.proc = subprocess.Popen(self.argv, stdout=self.log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env=self.pipe.child_env({**os.environ, "PYTHONUNBUFFERED": "1", **self.env}),
                                     start_new_session=True, preexec_fn=die_with_parent,  # noqa: PLW1509
                                     pass_fds=self.pipe.pass_fds)
        self.pipe.spawned()
        self.ready, self._ready_buf, self.starts = False, b"", self.starts + 1

    def poll_ready(self) -> bool:
        """Whether the process announced ready (:mod:`runtime.ready`); never blocks."""
        pipe = self.pipe
        if self.ready or pipe is None or pipe.read_fd < 0:
            return self.ready
        while select.select([pipe.read_fd], [], [], 0.0)[0]:
            chunk = os.read(pipe.read_fd, 4096)
            self._ready_buf += chunk
            line, nl, _ = self._ready_buf.partition(b"\n")
            if nl and is_ready_message(line.decode("utf-8", errors="replace")):
                self.ready = True
            if self.ready or not chunk:  # announced, or the pipe closed silently (it is not coming)
                pipe.close()
                break
        return self.ready

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def kill(self) -> None:
        """SIGKILL (an injected fault)."""
        if self.alive:
            assert self.proc is not None
            self.injected += 1
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGINT, then SIGKILL after ``grace_s`` (a clean stop)."""
        if not self.alive:
            return
        assert self.proc is not None
        os.killpg(self.proc.pid, signal.SIGINT)
        try:
            self.proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()

    def sample(self, *, episode_end: bool = False) -> None:
        """Look at the running process; ``episode_end``: the look that ends an episode it served."""
        if self.alive:
            assert self.proc is not None
            s = read_proc(self.proc.pid)
            if s is not None:
                self.looks.setdefault(s.pid, Looks(s)).add(s, episode_end=episode_end)


# ------------------------------------------------------------------------------------- listening
class _Bus:
    """The two buses: the ground one (labels, gain sets; the operator's commands) and the robot one
    (statuses and ground truth, every one, for the referee)."""

    def __init__(self, robot_url: str, ground_url: str) -> None:
        self.robot, self.ground = open_lcm(robot_url), open_lcm(ground_url)
        self.labels: list[tuple[float, Any]] = []  # (received at [monotonic s], label) of the current episode
        self.gains: list[Any] = []
        self.status: Any = None
        self.gt: Any = None
        self.status_gaps: dict[int, StreamGaps] = {}  # by controller run_id
        self.gt_gaps = StreamGaps()
        self.overruns_first: int | None = None
        self.recording = False
        self.statuses: list[Any] = []
        self.gt_by_seq: dict[int, Any] = {}
        self.contract_errors = 0
        self.frames_seen: dict[int, float] = {}  # this episode's camera frames: seq -> when first seen (robot bus)
        for lc, names, handler in ((self.ground, (channels.TASK_LABEL, channels.GAIN_SET), self._on_ground),
                                   (self.robot, (channels.CONTROLLER_STATUS, channels.SIM_GROUND_TRUTH), self._on_robot)):
            for name in names:
                lc.subscribe(str(name), handler).set_queue_capacity(_QUEUE)
        self.robot.subscribe(channels.HEAD_CAMERA_RGB, self._on_frame).set_queue_capacity(4)

    def _decoded(self, channel: str, data: bytes) -> Any:
        """The message, or ``None`` (counted) when the bytes break the channel's contract."""
        try:
            return decode(channel, data)
        except ContractError:
            self.contract_errors += 1
            return None

    def _on_ground(self, channel: str, data: bytes) -> None:
        msg = self._decoded(channel, data)
        if msg is None:
            return
        if channel == channels.TASK_LABEL:
            self.labels.append((time.monotonic(), msg))
        else:
            self.gains.append(msg)

    def _on_frame(self, channel: str, data: bytes) -> None:
        msg = self._decoded(channel, data)
        if msg is None:
            return
        self.frames_seen.setdefault(int(msg.seq), time.monotonic())

    def episode_label(self) -> Any:
        """The first of :meth:`episode_labels`, or ``None``."""
        return next(iter(self.episode_labels()), None)

    def episode_labels(self) -> list[Any]:
        """The labels inferred from one of this episode's frames, in order of arrival.

        A label names its frame by ``image_seq``; every sim bridge numbers its frames from 0, so the
        label must also have arrived after this episode's frame of that number was seen (an inference
        of the previous bridge's frame still in flight names a higher number than the new bridge has
        reached by the time it arrives)."""
        out = []
        for received, label in self.labels:
            seen = self.frames_seen.get(int(label.image_seq))
            if seen is not None and received >= seen:
                out.append(label)
        return out

    def _on_robot(self, channel: str, data: bytes) -> None:
        msg = self._decoded(channel, data)
        if msg is None:
            return
        if channel == channels.SIM_GROUND_TRUTH:
            self.gt = msg
            self.gt_gaps.add(int(msg.state_seq))
            self.gt_by_seq[msg.state_seq] = msg
            if not self.recording and len(self.gt_by_seq) > 400:
                for k in sorted(self.gt_by_seq)[:200]:
                    del self.gt_by_seq[k]
            return
        if msg.tick < 0:  # a controller's start marker
            return
        self.status = msg
        self.status_gaps.setdefault(int(msg.run_id), StreamGaps()).add(int(msg.tick))
        if self.overruns_first is None:
            self.overruns_first = int(msg.overrun_count)
        if self.recording:
            self.statuses.append(msg)

    def pump(self, timeout_s: float) -> None:
        """Handle whatever arrives on either bus for up to ``timeout_s``."""
        if _STOP.is_set():
            raise KeyboardInterrupt
        fds = {self.robot.fileno(): self.robot, self.ground.fileno(): self.ground}
        try:
            ready, _, _ = select.select(list(fds), [], [], timeout_s)
        except InterruptedError:
            ready = []
        for fd in ready:
            fds[fd].handle_timeout(0)

    def publish_command(self, command: int, trajectory: str = "", gain_set_seq: int = -1, objects: Any = ()) -> None:
        cmd = task_command_t()
        cmd.utime = cmd.seq = int(time.time() * 1e6)
        cmd.command, cmd.trajectory, cmd.gain_set_seq = command, trajectory, gain_set_seq
        cmd.objects = list(objects)[:2]
        cmd.num_objects = len(cmd.objects)
        self.ground.publish(channels.TASK_COMMAND, encode(channels.TASK_COMMAND, cmd))

    @property
    def lost_statuses(self) -> int:
        return sum(g.lost for g in self.status_gaps.values())


# -------------------------------------------------------------------------------------- episodes
@dataclass
class EpisodeOutcome:
    """How one episode went (a row of the JSON)."""

    index: int
    scene: str
    seed: int
    fault: str
    label: str = ""
    trajectory: str = ""
    ran: bool = False
    success: bool = False
    reason: str = ""
    holds: list[str] = field(default_factory=list)
    rejections: list[str] = field(default_factory=list)
    stalled: bool = False  # the stack did not do its part in time (a timeout, a death): not a task outcome
    wall_s: float = 0.0


class _EpisodeError(Exception):
    """The stack did not do its part in time (the message says which): the episode fails and the soak too."""


class _NoTaskError(_EpisodeError):
    """Perception and retrieval answered, with no task to run (out of distribution): a failed episode only."""


class Soak:
    """The stack, the operator and the referee (see the module docstring)."""

    def __init__(self, link: RelayLink, log_dir: Path, *, loss: float, python: str = sys.executable) -> None:
        log_dir.mkdir(parents=True, exist_ok=True)
        self.log_dir = log_dir
        self.python = python
        self.link = link
        self.bus = _Bus(link.robot_url, link.ground_url)
        robot, ground = {"LCM_DEFAULT_URL": link.robot_url}, {"LCM_DEFAULT_URL": link.ground_url}
        relay_args = ["--sim", "--status-every", "60", "--repeat", "3", "--loss", str(loss)]
        self.children: dict[str, _Child] = {}
        for name, argv, env in (
            ("relay-robot", ["-m", "relay", "run", "--end", "robot", "--local", link.robot_url, "--lan", link.lan_url,
                             "--key", str(link.key), *relay_args, "--fault-seed", "1"], robot),
            ("relay-ground", ["-m", "relay", "run", "--end", "ground", "--local", link.ground_url, "--lan", link.lan_url,
                              "--key", str(link.key), *relay_args, "--fault-seed", "2"], ground),
            ("controller", ["-m", "rt_controller"], robot),
            ("retrieval", ["-m", "retrieval", "serve"], ground),
            ("perception", ["-m", "perception", "serve", "--backend", "simcnn", "--min-interval", "1.0"], ground),
        ):
            self.children[name] = _Child(name, [python, *argv], env, (log_dir / f"{name}.log").open("ab"))
        self.sim: _Child | None = None
        self.sim_expected = False  # the episode's sim bridge should be running
        self.sim_log = (log_dir / "sim.log").open("ab")

    # -- processes
    def start_all(self, timeout_s: float = 300.0) -> None:
        for child in self.children.values():
            child.start()
            self._wait(child.poll_ready, timeout_s, f"{child.name} to announce ready")

    def watchdog(self) -> None:
        """Restart every long-lived process that is not running (an unexpected death is recorded)."""
        for child in self.children.values():
            if not child.alive:
                assert child.proc is not None
                child.unexpected.append(f"exit {child.proc.returncode}")
                print(f"soak: {child.name} died unexpectedly (exit {child.proc.returncode}); restarting", flush=True)
                child.start()
        if self.sim is not None and self.sim_expected and not self.sim.alive and self.sim.proc is not None:
            self.sim.unexpected.append(f"exit {self.sim.proc.returncode}")
            print(f"soak: the sim bridge died unexpectedly (exit {self.sim.proc.returncode})", flush=True)
            raise _EpisodeError("the sim bridge died")

    def _start_sim(self, plan: EpisodePlan) -> None:
        argv = [self.python, "-m", "sim_bridge", "--scene", plan.scene, "--seed", str(plan.seed), "--camera-hz", "1"]
        if self.sim is None:
            self.sim = _Child("sim", argv, {"LCM_DEFAULT_URL": self.link.robot_url}, self.sim_log)
        self.sim.argv = argv
        self.sim.start()
        self.sim_expected = True
        self._wait(self.sim.poll_ready, 120.0, "the sim bridge to announce ready")

    def sample_all(self, *, episode_end: bool = False) -> None:
        for child in (*self.children.values(), *(() if self.sim is None else (self.sim,))):
            child.sample(episode_end=episode_end)

    def stop_all(self) -> None:
        for child in reversed([*self.children.values(), *(() if self.sim is None else (self.sim,))]):
            child.stop()
        for child in self.children.values():
            child.log.close()
        self.sim_log.close()

    # -- waiting
    def _wait(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            if time.monotonic() > end:
                raise _EpisodeError(f"timed out after {timeout_s:.0f} s waiting for {what}")
            self.bus.pump(0.05)

    def _settle(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.bus.pump(0.05)

    # -- one episode
    def episode(self, plan: EpisodePlan) -> EpisodeOutcome:
        out = EpisodeOutcome(plan.index, plan.scene, plan.seed, plan.fault)
        t0 = time.monotonic()
        try:
            self._episode(plan, out)
        except _EpisodeError as exc:
            out.reason = out.reason or str(exc)
            out.stalled = not isinstance(exc, _NoTaskError)
        finally:
            self.bus.recording = False
            self.sim_expected = False
            if self.sim is not None:
                self.sim.stop()
            out.wall_s = time.monotonic() - t0
        return out

    def _episode(self, plan: EpisodePlan, out: EpisodeOutcome) -> None:
        bus = self.bus
        if plan.fault in ("kill-perception", "kill-retrieval"):
            victim = self.children[plan.fault.removeprefix("kill-")]
            victim.kill()
            victim.start()  # the watchdog's restart, at once
        first = bus.gt_gaps.streams  # before the start: its first states may come before its ready
        bus.frames_seen.clear()
        bus.labels.clear()
        bus.gains.clear()
        self._start_sim(plan)
        if plan.fault == "kill-sim":
            self._wait(lambda: bus.gt_gaps.streams > first and bus.gt is not None and bus.gt.state_seq > 50, 60.0,
                       "the sim bridge's states")
            assert self.sim is not None
            self.sim_expected = False
            self.sim.kill()
            bus.frames_seen.clear()
            bus.labels.clear()
            self._start_sim(plan)
        self._wait(lambda: bus.episode_label() is not None, 180.0, "a task label inferred from this episode's images")
        label = bus.episode_label()
        out.label = label.label
        self._wait(lambda: any(g.label_seq == label.seq for g in bus.gains), 120.0, "the gain set answering the label")
        gains = next(g for g in bus.gains if g.label_seq == label.seq)
        out.trajectory = gains.trajectory
        if gains.out_of_distribution or gains.is_default or not gains.trajectory:
            raise _NoTaskError(f"no task run: label {label.label!r} gave an out-of-distribution / default gain set")
        self._wait(lambda: bus.status is not None and bus.status.mode == _MODE.MODE_IDLE and bus.gt is not None
                   and bus.gt_gaps.last is not None, 60.0, "the controller to be IDLE on this sim bridge")
        self._start_task(gains.trajectory, out)
        if plan.fault == "stop-start":
            self._wait(lambda: bus.status.segment_index > 0 or bus.status.segment_progress >= STOP_AT_PROGRESS
                       or bus.status.mode != _MODE.MODE_RUNNING, 60.0, "the first segment")
            self._stop_task(out)
            self._settle(GAP_S)
            self._start_task(gains.trajectory, out)
        self._follow(gains.trajectory, out)

    def _newest_gain_seq(self, trajectory: str) -> int:
        """The newest gain set answering one of this episode's labels for ``trajectory`` (perception keeps
        labelling: each label is answered by a new gain set, and a START names the newest the controller
        accepted; one answering a label of the previous episode's images is never named)."""
        mine = {int(lb.seq) for lb in self.bus.episode_labels()}
        return max(g.seq for g in self.bus.gains if g.trajectory == trajectory and int(g.label_seq) in mine)

    def _objects_for(self, gain_seq: int) -> list[Any]:
        """The object estimates of the label the gain set ``gain_seq`` answers (the START lays the task
        out from them); none when that label is not at hand."""
        label_seq = next((int(g.label_seq) for g in self.bus.gains if g.seq == gain_seq), None)
        label = next((lb for lb in self.bus.episode_labels() if int(lb.seq) == label_seq), None)
        return [] if label is None else list(label.objects[:max(0, int(label.num_objects))])

    def _start_task(self, trajectory: str, out: EpisodeOutcome) -> None:
        bus = self.bus
        bus.statuses.clear()
        bus.recording = True
        end = time.monotonic() + 30.0
        while not (bus.status.mode == _MODE.MODE_RUNNING and bus.status.task == trajectory):
            if time.monotonic() > end:
                raise _EpisodeError(f"the controller did not start {trajectory!r}: last rejection "
                                     f"{bus.status.last_rejection_reason!r}")
            seq = self._newest_gain_seq(trajectory)
            bus.publish_command(task_command_t.COMMAND_START, trajectory, seq, self._objects_for(seq))
            self._settle(0.2)
        out.ran = True
        self.sample_all()

    def _stop_task(self, out: EpisodeOutcome) -> None:
        bus = self.bus
        end = time.monotonic() + 10.0
        while bus.status.mode == _MODE.MODE_RUNNING:
            if time.monotonic() > end:
                raise _EpisodeError("the controller did not stop the task")
            bus.publish_command(task_command_t.COMMAND_STOP)
            self._settle(0.2)

    def _follow(self, trajectory: str, out: EpisodeOutcome) -> None:
        from rt_controller.trajectories import TRAJECTORIES

        bus = self.bus
        end = time.monotonic() + 3.0 * TRAJECTORIES[trajectory].duration() + 60.0
        while bus.status.mode == _MODE.MODE_RUNNING and bus.status.task == trajectory:
            if time.monotonic() > end:
                raise _EpisodeError("the task did not finish in time")
            self.bus.pump(0.05)
            self.watchdog()
        self._settle(0.2)  # the ground truth of the last states
        self.sample_all(episode_end=True)
        running = [s for s in bus.statuses if s.mode == _MODE.MODE_RUNNING and s.task == trajectory]
        holds = [s.fault_reason for s in bus.statuses if s.mode in _HOLDS]
        out.holds = list(dict.fromkeys(clip_text(h, 160) for h in holds))
        out.rejections = list(dict.fromkeys(clip_text(s.last_rejection_reason, 160) for s in bus.statuses
                                            if s.last_rejection_reason))[-3:]
        samples = [Sample(s.segment, bus.gt_by_seq[s.state_seq]) for s in running if s.state_seq in bus.gt_by_seq]
        verdict = judge(out.scene, samples)
        out.success, out.reason = verdict.success and not out.holds, verdict.reason
        if out.holds:
            out.reason = f"held: {out.holds[0]}; {verdict.reason}"


# --------------------------------------------------------------------------------------- report
def process_row(name: str, looks: dict[int, Looks], *, per_episode: bool = False) -> dict[str, Any]:
    """A process's memory, descriptors and threads over the soak.

    A long-lived process (restarted only by a fault): its longest-lived pid, looked at when it
    started, when it had served its first episode (warm) and at the end; the growth is warm → end.
    A per-episode process (the sim bridge): the look at the end of each episode's process, first
    episode → last episode (the same moment of each one's life).
    """
    row: dict[str, Any] = {"process": name}
    if per_episode:
        ends = [lk.warm for _, lk in sorted(looks.items(), key=lambda kv: kv[1].first.t) if lk.warm is not None]
        if len(ends) < 2:
            return row
        start, warm, end = ends[0], ends[0], ends[-1]
    else:
        spans = [(lk.steady, lk) for lk in looks.values() if lk.steady is not None]
        if not spans:
            return row
        (warm, end), lk = max(spans, key=lambda p: p[0][1].t - p[0][0].t)  # type: ignore[index]
        start = lk.first
    row.update(pid=end.pid, span_s=round(end.t - warm.t, 1), rss_start_mib=round(start.rss_kib / 1024, 1),
               rss_warm_mib=round(warm.rss_kib / 1024, 1), rss_end_mib=round(end.rss_kib / 1024, 1),
               rss_growth_mib=round((end.rss_kib - warm.rss_kib) / 1024, 2),
               rss_growth_mib_per_h=round(growth_per_hour(warm, end), 2), fds_warm=warm.fds, fds_end=end.fds,
               threads_warm=warm.threads, threads_end=end.threads)
    return row


def _process_rows(soak: Soak) -> list[dict[str, Any]]:
    rows = []
    for child in (*soak.children.values(), *(() if soak.sim is None else (soak.sim,))):
        row = process_row(child.name, child.looks, per_episode=child is soak.sim)
        row.update(starts=child.starts, injected_kills=child.injected, unexpected_deaths=len(child.unexpected))
        rows.append(row)
    return rows


@dataclass(frozen=True)
class IsolatedRun:
    """One scene and seed in one process, lockstep, no faults: the task with the database's gains, and
    whether the pipeline from the camera image (simcnn, the question tree, retrieval) picks exactly the
    task and grippers of those gains. :attr:`success` is what the soak's stack is compared with."""

    episode: bool
    perceived: bool
    label: str = ""

    @property
    def success(self) -> bool:
        return self.episode and self.perceived


def _isolated(plans: Sequence[EpisodePlan]) -> dict[tuple[str, int], IsolatedRun]:
    """The isolated run of every scene and seed of ``plans`` (the image: the one of the sim bridge's first
    frame, the state at t = 0, which the soak's operator takes the first label of)."""
    import io

    from launcher.evaluate import run_retrieval_eval
    from launcher.sim_episode import run_task_episode

    pairs = list(dict.fromkeys((p.scene, p.seed) for p in plans))
    scenes, seeds = list(dict.fromkeys(s for s, _ in pairs)), sorted({k for _, k in pairs})
    perceived = {(c["scene"], c["seed"]): (bool(c["correct"]), str(c["label"]))
                 for c in run_retrieval_eval(scenes, seeds, "simcnn", io.StringIO(), settle_periods=0)["cases"]}
    return {(s, k): IsolatedRun(bool(run_task_episode(s, k).outcome.success), *perceived[(s, k)]) for s, k in pairs}


def report(episodes: Sequence[EpisodeOutcome], processes: Sequence[dict[str, Any]], *, minutes: float,
           lost_statuses: int, lost_gt: int, overruns: int, isolated: dict[tuple[str, int], bool] | None,
           machine: str = "", isolated_db: dict[tuple[str, int], bool] | None = None) -> str:
    """The soak's markdown table (``machine``: a line saying where it ran; ``isolated``: the isolated
    success per scene and seed, :attr:`IsolatedRun.success`; ``isolated_db``: its episode alone)."""
    lines = [f"# Soak: {len(episodes)} episodes in {minutes:.1f} min", *([machine] if machine else []), "",
             "| task scene | episodes | successes | rate | isolated rate | isolated, database gains |",
             "|---|---|---|---|---|---|"]

    def rate(runs: list[bool]) -> str:
        return f"{sum(runs) / len(runs):.0%} ({sum(runs)}/{len(runs)})"

    for scene in dict.fromkeys(e.scene for e in episodes):
        mine = [e for e in episodes if e.scene == scene]
        ok = sum(e.success for e in mine)
        iso = "-" if isolated is None else rate([isolated[(e.scene, e.seed)] for e in mine])
        iso_db = "-" if isolated_db is None else rate([isolated_db[(e.scene, e.seed)] for e in mine])
        lines.append(f"| {scene} | {len(mine)} | {ok} | {ok / len(mine):.0%} | {iso} | {iso_db} |")
    by_fault = Counter(e.fault for e in episodes)
    ok_fault = Counter(e.fault for e in episodes if e.success)
    lines += ["", "| fault | episodes | successes |", "|---|---|---|"]
    lines += [f"| {f} | {n} | {ok_fault[f]} |" for f, n in by_fault.items()]
    holds = Counter(h for e in episodes for h in e.holds)
    lines += ["", f"holds in a task: {sum(holds.values())}" + "".join(f"\n- {n} x {h}" for h, n in holds.items())]
    failures = [e for e in episodes if not e.success]
    lines += ["", f"failed episodes: {len(failures)} (the stack stalled in {sum(e.stalled for e in episodes)})"]
    lines += [f"- #{e.index} {e.scene} seed {e.seed} ({e.fault}, label {e.label!r}): "
              f"{'STALLED: ' if e.stalled else ''}{e.reason}" for e in failures]
    lines += ["", "| process | starts | injected kills | unexpected deaths | RSS start / warm / end [MiB] "
                  "| growth warm → end [MiB] (per hour) | fds warm → end | threads warm → end |",
              "|---|---|---|---|---|---|---|---|"]
    for r in processes:
        head = f"| {r['process']} | {r['starts']} | {r['injected_kills']} | {r['unexpected_deaths']} |"
        if "pid" not in r:
            lines.append(f"{head} - | - | - | - |")
            continue
        lines.append(f"{head} {r['rss_start_mib']} / {r['rss_warm_mib']} / {r['rss_end_mib']} | "
                     f"{r['rss_growth_mib']:+.2f} over {r['span_s']:.0f} s ({r['rss_growth_mib_per_h']:+.1f}/h) | "
                     f"{r['fds_warm']} → {r['fds_end']} | {r['threads_warm']} → {r['threads_end']} |")
    lines += ["", "warm: a process's look once it had served its first episode (the sim bridge, one per episode: "
                  "the look at the end of each one's episode, first episode → last)."]
    lines += ["", f"lost controller statuses: {lost_statuses}; lost ground truth: {lost_gt}; controller overruns: {overruns}"]
    lines += ["", "| check | held | detail |", "|---|---|---|"]
    lines += [f"| {name} | {'yes' if held else 'NO'} | {detail} |"
              for name, held, detail in checks(episodes, processes, isolated)]
    return "\n".join(lines)


RSS_GROWTH_LIMIT_MIB: Final = 5.0
RATE_MARGIN: Final = 0.05  # a task's soak success rate within this of its isolated rate


def checks(episodes: Sequence[EpisodeOutcome], processes: Sequence[dict[str, Any]],
           isolated: dict[tuple[str, int], bool] | None) -> list[tuple[str, bool, str]]:
    """The soak's acceptance checks, each (name, held, detail): every episode judged, no unrestarted
    death, RSS growth warm → end under :data:`RSS_GROWTH_LIMIT_MIB`, no descriptor or thread growth, and
    (with the isolated runs) every task's success rate within :data:`RATE_MARGIN` of its isolated rate."""
    out: list[tuple[str, bool, str]] = []
    stalled = [e.index for e in episodes if e.stalled]
    out.append(("every episode judged", bool(episodes) and not stalled,
                f"stalled: {stalled}" if stalled else f"{len(episodes)} judged"))
    deaths = {r["process"]: r["unexpected_deaths"] for r in processes if r.get("unexpected_deaths")}
    out.append(("no unexpected death", not deaths, str(deaths) if deaths else "none"))
    measured = [r for r in processes if "pid" in r]
    big = {r["process"]: r["rss_growth_mib"] for r in measured if r["rss_growth_mib"] >= RSS_GROWTH_LIMIT_MIB}
    worst = max(measured, key=lambda r: r["rss_growth_mib"], default=None)
    out.append((f"RSS growth < {RSS_GROWTH_LIMIT_MIB:g} MiB per process", bool(measured) and not big,
                str(big) if big else ("no process measured" if worst is None
                                      else f"largest {worst['rss_growth_mib']:+.2f} MiB ({worst['process']})")))
    grew = {r["process"]: f"fds {r['fds_warm']}→{r['fds_end']}, threads {r['threads_warm']}→{r['threads_end']}"
            for r in measured if r["fds_end"] > r["fds_warm"] or r["threads_end"] > r["threads_warm"]}
    out.append(("no fd or thread growth", bool(measured) and not grew, str(grew) if grew else "none"))
    if isolated is not None:
        off = []
        for scene in dict.fromkeys(e.scene for e in episodes):
            mine = [e for e in episodes if e.scene == scene]
            rate = sum(e.success for e in mine) / len(mine)
            iso = sum(isolated[(e.scene, e.seed)] for e in mine) / len(mine)
            if abs(rate - iso) > RATE_MARGIN + 1e-9:
                off.append(f"{scene} {rate:.0%} vs {iso:.0%}")
        out.append((f"success within {RATE_MARGIN:.0%} of isolated, per task", not off, "; ".join(off) or "every task"))
    return out


def run_soak(minutes: float, *, seed_start: int, faults: Sequence[str], loss: float, log_dir: Path,
             isolated: bool, url: str | None = None, out: IO[str] = sys.stdout) -> tuple[int, dict[str, Any]]:
    """Run the soak (module docstring); (exit code, the JSON summary)."""
    from relay.keys import default_key_path
    from sim_bridge.scenes import scene_names

    link = RelayLink.on_one_host(bus_url(url), default_key_path())
    soak = Soak(link, log_dir, loss=loss)
    scenes = scene_names()
    episodes: list[EpisodeOutcome] = []
    plans: list[EpisodePlan] = []
    started = time.monotonic()
    load_start = os.getloadavg()[0]
    try:
        print(f"soak: starting the stack (logs in {log_dir})", file=out, flush=True)
        soak.start_all()
        started = time.monotonic()
        while not episodes or time.monotonic() - started < minutes * 60.0:
            plan = episode_plan(len(episodes), scenes, seed_start, faults)
            plans.append(plan)
            result = soak.episode(plan)
            episodes.append(result)
            soak.watchdog()
            soak.sample_all()
            print(f"soak: #{plan.index} {plan.scene} seed {plan.seed} [{plan.fault}] "
                  f"{'SUCCESS' if result.success else 'FAILED'} ({result.wall_s:.0f} s): {result.reason}",
                  file=out, flush=True)
    except KeyboardInterrupt:
        print("soak: interrupted; reporting what ran", file=out, flush=True)
    finally:
        soak.sample_all()
        elapsed = (time.monotonic() - started) / 60.0
        lost_statuses, lost_gt = soak.bus.lost_statuses, soak.bus.gt_gaps.lost
        status = soak.bus.status
        overruns = 0 if status is None or soak.bus.overruns_first is None else int(status.overrun_count) - soak.bus.overruns_first
        soak.stop_all()
    processes = _process_rows(soak)
    runs = _isolated(plans) if isolated and plans else None
    iso = None if runs is None else {k: r.success for k, r in runs.items()}
    iso_db = None if runs is None else {k: r.episode for k, r in runs.items()}
    table = report(episodes, processes, minutes=elapsed, lost_statuses=lost_statuses, lost_gt=lost_gt, overruns=overruns,
                   isolated=iso, isolated_db=iso_db,
                   machine=f"{os.cpu_count()} cores; load (1 min) {load_start:.1f} at the start, "
                           f"{os.getloadavg()[0]:.1f} at the end")
    print(table, file=out, flush=True)
    stalled = [e.index for e in episodes if e.stalled]
    deaths = sum(r["unexpected_deaths"] for r in processes)
    summary = {"minutes": elapsed, "episodes": [asdict(e) for e in episodes], "processes": processes,
               "lost_statuses": lost_statuses, "lost_ground_truth": lost_gt, "controller_overruns": overruns,
               "unexpected_deaths": deaths, "stalled": stalled,
               "isolated": None if runs is None else [{"scene": s, "seed": k, "success": r.success, "episode": r.episode,
                                                       "perceived": r.perceived, "label": r.label}
                                                      for (s, k), r in runs.items()],
               "checks": [{"check": n, "held": h, "detail": d} for n, h, d in checks(episodes, processes, iso)],
               "report": table}
    ok = episodes and not stalled and deaths == 0 and lost_statuses == 0 and lost_gt == 0
    return (0 if ok else 1), summary


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.soak", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--minutes", type=positive_float, default=30.0,
                        help="[min] start episodes for this long (the last one runs to its end)")
    parser.add_argument("--seed-start", type=int, default=300, help="the first round's scene seed (+1 per round)")
    parser.add_argument("--faults", default=",".join(FAULT_CYCLE),
                        help=f"the fault cycle, comma-separated, from {', '.join(FAULTS)}")
    parser.add_argument("--loss", type=float, default=0.1, help="relay LAN loss probability [0, 0.5]")
    parser.add_argument("--isolated", action="store_true",
                        help="afterwards, run the same scenes and seeds in process for the isolated success rates")
    parser.add_argument("--json", type=Path, help="write the summary (every episode, every process) as JSON")
    parser.add_argument("--md", type=Path, help="write the table (what it prints at the end) as markdown")
    parser.add_argument("--logs", type=Path, default=Path("results/.tmp/soak"), help="folder for the processes' logs")
    args = parser.parse_args(argv)
    faults = [f.strip() for f in args.faults.split(",") if f.strip()]
    unknown = sorted(set(faults) - set(FAULTS))
    if unknown or not faults:
        parser.error(f"--faults: unknown {unknown or 'empty'}; choose from {', '.join(FAULTS)}")
    if not 0.0 <= args.loss <= 0.5:
        parser.error("--loss must be within [0, 0.5]")
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: _STOP.set())
    code, summary = run_soak(args.minutes, seed_start=args.seed_start, faults=faults, loss=args.loss, log_dir=args.logs,
                             isolated=args.isolated)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=1, default=float))
    if args.md is not None:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(summary["report"] + "\n")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
