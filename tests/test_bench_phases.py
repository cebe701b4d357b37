"""`make bench`'s per-phase tick figure (``controller_tick.phase_medians``): a pure function of the
timed blocks, checked on constructed times (no speed is measured or asserted)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

from bench_controller import SEQUENCE_PERIOD, WARMUP_TICKS, phase_medians


def _block(n: int, base: float = 100.0) -> np.ndarray:
    """``n`` timed ticks (tick WARMUP_TICKS + i) whose every phase-1 tick costs 500 and phase 60 costs 300."""
    phases = (WARMUP_TICKS + np.arange(n)) % SEQUENCE_PERIOD
    t = np.full(n, base)
    t[phases == 1] = 500.0
    t[phases == 60] = 300.0
    return t


def test_a_phase_median_keeps_the_work_of_each_phase_and_drops_a_one_off_slow_tick() -> None:
    a, b = _block(1000), _block(1000)
    a[(WARMUP_TICKS + np.arange(1000)) % SEQUENCE_PERIOD == 200] = [9000.0, 100.0]  # one slow tick of phase 200
    medians, counts = phase_medians([a, b])
    assert len(medians) == SEQUENCE_PERIOD and set(counts.tolist()) == {4}  # 1000 ticks = two repeats of each phase
    assert medians[1] == 500.0 and medians[60] == 300.0
    assert medians[200] == 100.0  # the one-off stall is not the code's cost at that phase
    assert np.count_nonzero(medians != 100.0) == 2


def test_phases_are_counted_from_the_first_timed_tick_and_unsampled_phases_left_out() -> None:
    medians, counts = phase_medians([_block(SEQUENCE_PERIOD - WARMUP_TICKS + 2)])  # ticks 50..501: phases 50..499, 0, 1
    assert len(medians) == SEQUENCE_PERIOD - WARMUP_TICKS + 2 and set(counts.tolist()) == {1}
    # phase order: 0, 1, then 50.. 499
    assert medians[0] == 100.0 and medians[1] == 500.0 and medians[2 + 60 - WARMUP_TICKS] == 300.0 \
        and medians[2] == 100.0
    assert phase_medians([_block(20)])[0].tolist() == [100.0] * 10 + [300.0] + [100.0] * 9  # phases 50..69
