"""Peak memory per process of the demo stack: VmHWM from /proc/<pid>/status while the processes run.

Runs :func:`launcher.demo.demo_stack` (the processes ``make demo`` starts: sim bridge, oracle
perception, retrieval, controller, episode operator) under :class:`launcher.supervisor.Supervisor`
on a private LCM port, and samples ``VmHWM`` (the kernel's high-water mark of the resident set) of
every child every ``--sample-ms``. VmHWM only grows, so the last sample of a process is its peak up
to then; the one-shot perception process exits on its own after one label, so its figure is its
last sample (at most one sample period before it exited). The others are sampled until the episode
ends and the launcher stops them.

    .venv/bin/python benchmarks/bench_memory.py [--scene follow_surface] [--seed 0]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_loop import private_url, vm_kb  # noqa: E402

from launcher.demo import demo_stack  # noqa: E402
from launcher.supervisor import Supervisor  # noqa: E402

__all__ = ["PROCESS_KEYS", "demo_peak_rss"]

# Supervisor process name -> key in the output (named after the package each runs).
PROCESS_KEYS = {"sim": "sim_bridge", "controller": "rt_controller", "retrieval": "retrieval",
                "perception": "perception", "episode": "episode"}


def demo_peak_rss(scene: str = "follow_surface", seed: int = 0, sample_s: float = 0.05,
                  timeout_s: float = 300.0) -> dict[str, Any]:
    """Run one demo episode and return the peak RSS [MiB] per process (see the module docstring)."""
    os.environ["LCM_DEFAULT_URL"] = private_url()  # children inherit the environment
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    log = io.StringIO()
    sup = Supervisor(demo_stack(scene, seed, "oracle", progress=False), out=log)
    peaks_kb: dict[str, int] = {}
    samples: dict[str, int] = {}
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            for name, proc in list(sup._procs.items()):
                if proc.returncode is not None:  # reaped: its pid may belong to someone else now
                    continue
                hwm = vm_kb(proc.pid).get("VmHWM")
                if hwm is not None:
                    peaks_kb[name] = max(peaks_kb.get(name, 0), hwm)
                    samples[name] = samples.get(name, 0) + 1
            stop.wait(sample_s)

    sampler = threading.Thread(target=sample, daemon=True)
    timer = threading.Timer(timeout_s, sup.request_stop)
    t0 = time.monotonic()
    sampler.start()
    timer.start()
    try:
        sup.start()
        sup.wait_for_event()
    finally:
        stop.set()
        sampler.join()
        timer.cancel()
        sup.stop_all()
    wall = time.monotonic() - t0
    outcomes = {o.name: o.returncode for o in sup.outcomes()}
    episode_rc = outcomes.get("episode")
    if episode_rc != 0:
        tail = "\n".join(log.getvalue().splitlines()[-30:])
        print(f"bench_memory: demo episode exited with {episode_rc}; last log lines:\n{tail}", file=sys.stderr)
    return {
        "peak_rss_mb": {PROCESS_KEYS.get(n, n): kb / 1024 for n, kb in peaks_kb.items()},
        "samples": {PROCESS_KEYS.get(n, n): k for n, k in samples.items()},
        "sample_period_s": sample_s,
        "episode_exit": episode_rc,
        "exit_codes": {PROCESS_KEYS.get(n, n): rc for n, rc in outcomes.items()},
        "wall_s": wall,
        "stack": f"launcher.demo.demo_stack({scene!r}, {seed}, 'oracle')",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="follow_surface")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sample-ms", type=float, default=50.0)
    args = ap.parse_args(argv)
    r = demo_peak_rss(args.scene, args.seed, args.sample_ms / 1e3)
    for name, mb in r["peak_rss_mb"].items():
        print(f"  {name:14s} VmHWM {mb:8.1f} MiB  ({r['samples'][name]} samples)")
    print(json.dumps({k: v for k, v in r.items() if k != "peak_rss_mb"}))
    return 0 if r["episode_exit"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
