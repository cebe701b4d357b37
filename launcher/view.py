"""See a run: an ``lcm-logger`` log of the stack as a Rerun recording.

    python -m launcher.view LOG.lcmlog [--out RUN.rrd]

Reads the log with ``lcm.EventLog`` (every event in file order, its lcm-logger receive time as
the ``lcm_log_time`` timeline) and writes a recording of the head-camera frames, the question
trace and label, the gain sets and switches, the controller's mode / segment / rejection events,
the hand reference, command and measurement as 3D points and paths over the table and objects, and
e, de, F_virt (F_ext where the status carries it), K, D and the true contact force as time series
(entity tree: :mod:`launcher.rerun_entities`). Without ``--out`` it writes ``LOG.rrd`` next to the
log and opens it in the Rerun viewer when a display exists, or says how to open it otherwise.

Open a recording with ``.venv/bin/rerun RUN.rrd`` (native viewer) or ``.venv/bin/rerun
--web-viewer --bind 127.0.0.1 RUN.rrd`` (in a browser; the viewer is inside the rerun-sdk wheel,
nothing is downloaded).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import lcm

from launcher.recorder import RunRecorder, open_recording

__all__ = ["ConversionSummary", "convert_log", "has_display", "viewer_executable"]


@dataclass(frozen=True)
class ConversionSummary:
    """What a conversion read and wrote.

    Attributes:
        events: log events read.
        per_channel: events per channel.
        rejected: events that failed to decode, per channel.
        ticks: controller statuses logged (start markers excluded).
        out: the ``.rrd`` written.
        wall_s: [s] conversion time.
    """

    events: int
    per_channel: dict[str, int]
    rejected: dict[str, int]
    ticks: int
    out: Path
    wall_s: float


def has_display() -> bool:
    """Whether a native viewer window can open here (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_executable() -> str | None:
    """The Rerun viewer that ships in the rerun-sdk wheel (next to this interpreter), else one on PATH."""
    beside = Path(sys.executable).parent / "rerun"
    return str(beside) if beside.is_file() else shutil.which("rerun")


def convert_log(log_path: Path, out: Path) -> ConversionSummary:
    """Convert the lcm-logger log ``log_path`` into the recording ``out`` (.rrd).

    Raises:
        OSError: the log cannot be read.
    """
    t0 = time.monotonic()
    rec = open_recording(out, name=log_path.name)
    recorder = RunRecorder(rec)
    events = 0
    log = lcm.EventLog(str(log_path), "r")
    try:
        for event in log:
            recorder.add(event.channel, event.data, event.timestamp * 1e-6)
            events += 1
    finally:
        log.close()
    recorder.close()
    return ConversionSummary(events, dict(recorder.received), dict(recorder.rejected), recorder.ticks, out,
                             time.monotonic() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.view", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log", type=Path, help="lcm-logger log of the stack's channels")
    parser.add_argument("--out", type=Path, help="write this .rrd instead of opening the viewer")
    args = parser.parse_args(argv)
    if not args.log.is_file():
        print(f"view: no such log: {args.log}", file=sys.stderr)
        return 2
    out = args.out if args.out is not None else args.log.with_suffix(".rrd")
    try:
        summary = convert_log(args.log, out)
    except OSError as exc:
        print(f"view: cannot read {args.log}: {exc}", file=sys.stderr)
        return 2
    channels = ", ".join(f"{k} {v}" for k, v in sorted(summary.per_channel.items()))
    print(f"view: {summary.events} events ({channels}); {summary.ticks} controller ticks; {summary.wall_s:.1f} s")
    if summary.rejected:
        print(f"view: undecodable messages skipped: {summary.rejected}")
    print(f"view: wrote {out} ({out.stat().st_size / 1024:.0f} kB)")
    if args.out is not None:
        return 0
    viewer = viewer_executable()
    if has_display() and viewer is not None:
        proc = subprocess.Popen([viewer, str(out)], start_new_session=True, stdin=subprocess.DEVNULL,  # outlives this command
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        print(f"view: opened it in the Rerun viewer ({viewer}, pid {proc.pid})")
    else:
        why = "no display here" if viewer is not None else "no Rerun viewer found (pip install rerun-sdk)"
        print(f"view: {why}; open it where there is a display with `.venv/bin/rerun {out}`, or in a browser "
              f"with `.venv/bin/rerun --web-viewer --bind 127.0.0.1 {out}` (http://127.0.0.1:9090)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
