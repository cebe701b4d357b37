"""Tick compute time of the controller for two arms (target: p99 <= 0.3 ms).

Runs the pure update in a closed loop with the kinematic fake robot through the bimanual task
(both arms move, IK for both every tick), with a softest -> stiffest gain switch at a task
boundary, and prints p50 / p99 / max of the per-tick compute time, plus the main parts::

    .venv/bin/python benchmarks/bench_controller.py [--ticks N] [--realtime]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lcm_types.joints import Arm
from rt_controller.config import ControllerConfig
from rt_controller.controller import Controller, TickInputs
from rt_controller.fake_robot import FakeRobot
from rt_controller.testing import arm_gains, gain_set, task_command

#: The sequence :func:`tick_times` runs repeats every this many ticks (a gain set at phase 1, START at 3,
#: a mid-segment gain set at 60), and its first ``WARMUP_TICKS`` ticks are not timed.
SEQUENCE_PERIOD = 500
WARMUP_TICKS = 50


def phase_medians(blocks: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The median time of each phase of the repeated sequence over the blocks' repeats, and the number
    of samples of each (phases with none are left out).

    Each block is one :func:`tick_times` run (its i-th time is tick ``WARMUP_TICKS + i``). A phase's
    ticks do the same work in every repeat, so the median over repeats keeps what the code costs at
    that phase (a gain-set tick, a transition tick) and drops a tick the host slowed down once.

    Returns:
        (medians, counts), one entry per phase that has samples, in phase order.
    """
    by_phase: list[list[float]] = [[] for _ in range(SEQUENCE_PERIOD)]
    for block in blocks:
        for i, t in enumerate(np.asarray(block, dtype=np.float64)):
            by_phase[(WARMUP_TICKS + i) % SEQUENCE_PERIOD].append(float(t))
    medians = [float(np.median(v)) for v in by_phase if v]
    counts = [len(v) for v in by_phase if v]
    return np.asarray(medians), np.asarray(counts)


def _percentiles(samples: list[float]) -> str:
    us = np.asarray(samples) * 1e6
    p50, p99 = np.percentile(us, [50, 99])
    return f"p50 {p50:7.1f} us   p99 {p99:7.1f} us   max {us.max():7.1f} us   (n={len(us)})"


def tick_times(ticks: int = 3000, realtime: bool = False) -> tuple[list[float], dict[str, list[float]]]:
    """Per-tick compute times [s] of ``ticks`` ticks (after 50 warm-up ticks), and of the main parts.

    Args:
        ticks: ticks timed.
        realtime: time them as ``python -m rt_controller`` runs them by default: this process at
            SCHED_FIFO 50 (where permitted), the collector frozen and disabled, a young-generation
            collection between ticks (outside the timed step). Restored afterwards.
    """
    with _realtime_section(realtime):
        return _tick_times(ticks, collect_between=realtime)


@contextlib.contextmanager
def _realtime_section(on: bool) -> Iterator[None]:
    if not on:
        yield
        return
    before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    fifo = False
    with contextlib.suppress(OSError):
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        fifo = True
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
        gc.unfreeze()
        if fifo:
            os.sched_setscheduler(0, before[0], os.sched_param(before[1]))


def _tick_times(ticks: int, collect_between: bool) -> tuple[list[float], dict[str, list[float]]]:
    controller = Controller(ControllerConfig())
    robot = FakeRobot()
    soft = [arm_gains(Arm.LEFT, (2, 2, 2), (1, 1, 1)), arm_gains(Arm.RIGHT, (2, 2, 2), (1, 1, 1))]
    stiff = [arm_gains(Arm.LEFT, (6, 6, 6), (3, 3, 3)), arm_gains(Arm.RIGHT, (6, 6, 6), (3, 3, 3))]
    seq = 0
    times: list[float] = []
    gc.collect()
    out = None
    for tick in range(ticks + WARMUP_TICKS):
        gains, tasks = [], []
        phase = tick % SEQUENCE_PERIOD
        if phase == 1:
            seq += 1
            gains = [gain_set(seq, soft if seq % 2 else stiff, trajectory="dual_placement")]
        elif phase == 3:
            tasks = [task_command(seq, "dual_placement")]
        elif phase == 60:  # arrives mid-segment: applied (and ramped) at the next boundary
            seq += 1
            gains = [gain_set(seq, stiff if seq % 2 == 0 else soft, trajectory="dual_placement")]
        inputs = TickInputs(states=[robot.state().encode()], gain_sets=[g.encode() for g in gains],
                            task_commands=[t.encode() for t in tasks])
        t0 = time.perf_counter()
        out = controller.step(tick, inputs)
        dt = time.perf_counter() - t0
        if tick >= WARMUP_TICKS:  # skip warm-up
            times.append(dt)
        if out.command is not None:
            robot.apply(out.command)
        if collect_between:
            gc.collect(0)
    assert out is not None
    last_command, last_status = out.command, out.status
    assert last_command is not None
    model, ik = controller.model, controller.ik
    # Two joint vectors in turn: the model computes kinematics once per joint vector (a repeat is a
    # cache hit), so each part is timed on a vector it has not just seen.
    qs = [robot.q.copy(), robot.q + 1e-6]
    pos, rot = model.fk(qs[0])
    parts = {
        "IK solve (both arms)": lambda q: ik.solve(q, pos + 1e-3, rot, q_rest=q),
        "FK + Jacobians": model.jacobians,
        "gravity RNEA": model.gravity,
        "encode command+status": lambda q: (last_command.encode(), last_status.encode()),
    }
    part_times: dict[str, list[float]] = {}
    for name, fn in parts.items():
        samples = []
        for i in range(1000):
            q = qs[i % 2]
            t0 = time.perf_counter()
            fn(q)
            samples.append(time.perf_counter() - t0)
        part_times[name] = samples
    return times, part_times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--ticks", type=int, default=3000, help="ticks to time (repeats the task)")
    parser.add_argument("--realtime", action="store_true", help="SCHED_FIFO + frozen gc, as the process runs")
    args = parser.parse_args(argv)
    times, part_times = tick_times(args.ticks, realtime=args.realtime)
    load = os.getloadavg()
    print(f"rt_controller tick compute, two arms, {args.ticks} ticks (dual_placement + gain switches), "
          f"{'SCHED_FIFO + frozen gc' if args.realtime else 'default scheduling'}, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}:")
    print(f"  tick                   {_percentiles(times)}")
    for name, samples in part_times.items():
        print(f"  {name:22s} {_percentiles(samples)}")
    p99 = float(np.percentile(np.asarray(times) * 1e6, 99))
    print(f"target p99 <= 300 us: {'met' if p99 <= 300 else 'NOT met'} (p99 = {p99:.1f} us)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
