"""See a run: an ``lcm-logger`` log of the stack as a Rerun recording.

    python -m launcher.view LOG.lcmlog [--out RUN.rrd]

Reads the log with ``lcm.EventLog`` (every event in file order, its lcm-logger receive time as
the ``lcm_log_time`` timeline) and writes a recording of the head-camera frames, the question
trace and label, the gain sets and switches, the controller's mode / segment / rejection events,
the hand reference, command and measurement as 3D points and paths over the table and objects, and
e, de, F_virt (F_ext where the status carries it), K, D and the true contact force as time series
(entity tree: :mod:`launcher.rerun_entities`). Without ``--out`` it opens the Rerun viewer when a
display exists; otherwise it writes ``LOG.rrd`` next to the log and says how to open it.

Open a recording with ``.venv/bin/rerun RUN.rrd`` (native viewer) or ``.venv/bin/rerun
--web-viewer RUN.rrd`` (in a browser; the viewer is inside the rerun-sdk wheel, nothing is
downloaded).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import lcm

from launcher.recorder import RunRecorder, open_recording

__all__ = ["ConversionSummary", "convert_log", "has_display"]


@dataclass(frozen=True)
class ConversionSummary:
    """What a conversion read and wrote.

    Attributes:
        events: log events read.
        per_channel: events per channel.
        rejected: events that failed to decode, per channel.
        ticks: controller statuses logged (start markers excluded).
        out: the ``.rrd`` written (None when streamed to a viewer).
        wall_s: [s] conversion time.
    """

    events: int
    per_channel: dict[str, int]
    rejected: dict[str, int]
    ticks: int
    out: Path | None
    wall_s: float


def has_display() -> bool:
    """Whether a native viewer window can open here (X11 or Wayland)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def convert_log(log_path: Path, out: Path | None, *, spawn: bool = False) -> ConversionSummary:
    """Convert the lcm-logger log ``log_path`` into the recording ``out`` (or a spawned viewer).

    Raises:
        OSError: the log cannot be read.
    """
    t0 = time.monotonic()
    rec = open_recording(out, name=log_path.name, spawn=spawn)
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
    return ConversionSummary(events, dict(recorder.received), dict(recorder.rejected), recorder.ticks,
                             None if spawn else out, time.monotonic() - t0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.view", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("log", type=Path, help="lcm-logger log of the stack's channels")
    parser.add_argument("--out", type=Path, help="write this .rrd instead of opening the viewer")
    args = parser.parse_args(argv)
    if not args.log.is_file():
        print(f"view: no such log: {args.log}", file=sys.stderr)
        return 2
    spawn = args.out is None and has_display()
    out = args.out if args.out is not None else (None if spawn else args.log.with_suffix(".rrd"))
    try:
        summary = convert_log(args.log, out, spawn=spawn)
    except OSError as exc:
        print(f"view: cannot read {args.log}: {exc}", file=sys.stderr)
        return 2
    channels = ", ".join(f"{k} {v}" for k, v in sorted(summary.per_channel.items()))
    print(f"view: {summary.events} events ({channels}); {summary.ticks} controller ticks; {summary.wall_s:.1f} s")
    if summary.rejected:
        print(f"view: undecodable messages skipped: {summary.rejected}")
    if spawn:
        print("view: streamed to the Rerun viewer")
    else:
        assert out is not None
        size_kb = out.stat().st_size / 1024
        print(f"view: wrote {out} ({size_kb:.0f} kB)")
        if args.out is None:
            print("view: no display here; open it where there is one with `.venv/bin/rerun "
                  f"{out}`, or in a browser with `.venv/bin/rerun --web-viewer {out}`")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
