"""Screenshot of the Rerun viewer on a recording, without a screen (how docs/images/rerun_viewer.png was made).

    .venv/bin/python scripts/rerun_screenshot.py RUN.rrd OUT.png [--tick 400]

Spawns the viewer headless (``rerun.Viewer.spawn(headless=True)``; it needs a Vulkan driver:
Mesa's software ``lavapipe`` from Debian ``mesa-vulkan-drivers`` works), opens the recording,
puts the time cursor on ``--tick`` of the ``tick`` timeline, waits for it to draw and saves the
viewer's own screenshot.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rerun as rr


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rrd", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--tick", type=int, default=400, help="controller tick to show")
    parser.add_argument("--port", type=int, default=9893, help="gRPC port of the spawned viewer")
    parser.add_argument("--settle", type=float, default=20.0, help="[s] wait for the software renderer to draw")
    args = parser.parse_args(argv)
    viewer = rr.Viewer.spawn(headless=True, port=args.port, hide_welcome_screen=True, detach_process=False,
                             executable_path=str(Path(sys.executable).parent / "rerun"))
    try:
        viewer.open(str(args.rrd.resolve()))
        time.sleep(args.settle / 2)
        viewer.set_time("tick", sequence=args.tick, play_state="paused")
        time.sleep(args.settle / 2)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_bytes(viewer.take_screenshot())
    finally:
        viewer.quit()
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
