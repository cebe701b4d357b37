"""The arm_sdk weight state machine: ramps take their tick counts, never jump, latch after emergencies."""

from __future__ import annotations

import numpy as np
import pytest

from hw_bridge.config import BridgeConfig
from hw_bridge.weight_ramp import BringUpState, WeightRamp


def _ramp() -> WeightRamp:
    c = BridgeConfig()
    return WeightRamp(c.ramp_up_ticks, c.ramp_down_ticks, c.emergency_ramp_ticks)


def _run(r: WeightRamp, n: int) -> list[float | None]:
    return [r.step() for _ in range(n)]


def test_default_ticks_are_the_stated_times_at_50_hz() -> None:
    c = BridgeConfig()
    assert (c.ramp_up_ticks, c.ramp_down_ticks, c.emergency_ramp_ticks) == (100, 100, 25)
    assert (c.lowstate_timeout_ticks, c.command_hold_ticks, c.command_release_ticks) == (5, 5, 50)


def test_inactive_sends_nothing_until_activated() -> None:
    r = _ramp()
    assert _run(r, 10) == [None] * 10
    assert r.state is BringUpState.INACTIVE


def test_ramp_up_takes_100_ticks_monotonic_and_bounded() -> None:
    r = _ramp()
    assert r.activate()
    w = np.array(_run(r, 100), dtype=float)
    assert r.state is BringUpState.ACTIVE
    assert w[-1] == 1.0 and np.all(w[:-1] < 1.0)
    steps = np.diff(np.concatenate([[0.0], w]))
    assert np.all(steps > 0) and np.max(steps) <= 1 / 100 + 1e-12


def test_stop_ramps_down_in_100_ticks_and_last_command_has_weight_zero() -> None:
    r = _ramp()
    r.activate()
    _run(r, 100)
    r.stop()
    w = _run(r, 100)
    assert r.state is BringUpState.RELEASED
    assert w[-1] == 0.0 and all(x is not None and x > 0 for x in w[:-1])
    assert np.all(np.diff(np.array(w, dtype=float)) < 0)
    assert r.step() is None  # released: nothing more is sent


def test_stop_during_ramp_up_turns_around_without_a_jump() -> None:
    r = _ramp()
    r.activate()
    up = _run(r, 30)
    r.stop()
    down = _run(r, 30)
    w = np.array(up + down, dtype=float)
    assert np.max(np.abs(np.diff(w))) <= 0.01 + 1e-12
    assert r.state is BringUpState.RELEASED and down[-1] == 0.0


def test_emergency_ramp_takes_25_ticks_and_latches() -> None:
    r = _ramp()
    r.activate()
    _run(r, 100)
    r.emergency("rt/lowstate stale")
    w = np.array(_run(r, 25), dtype=float)
    assert r.state is BringUpState.RELEASED and w[-1] == 0.0
    assert np.max(np.abs(np.diff(np.concatenate([[1.0], w])))) <= 1 / 25 + 1e-12
    assert not r.activate() and r.latched_reason == "rt/lowstate stale"


def test_emergency_during_normal_ramp_down_goes_faster_from_the_current_weight() -> None:
    r = _ramp()
    r.activate()
    _run(r, 100)
    r.stop()
    _run(r, 50)  # weight 0.5
    r.emergency("fault")
    w = _run(r, 13)
    assert w[-1] == 0.0 and r.state is BringUpState.RELEASED


def test_reactivation_after_a_normal_release_is_allowed() -> None:
    r = _ramp()
    r.activate()
    _run(r, 100)
    r.stop()
    _run(r, 100)
    assert r.activate() and r.state is BringUpState.RAMP_UP


@pytest.mark.parametrize("bad", [0, -1])
def test_rejects_zero_tick_ramps(bad: int) -> None:
    with pytest.raises(ValueError):
        WeightRamp(bad, 10, 10)


def test_max_weight_caps_active() -> None:
    r = WeightRamp(10, 10, 5, max_weight=0.5)
    r.activate()
    assert max(x for x in _run(r, 20) if x is not None) == 0.5


def test_initial_weight_resumes_without_a_downward_jump() -> None:
    r = WeightRamp(100, 100, 25, initial_weight=1.0)
    r.activate()
    assert r.step() == 1.0 and r.state is BringUpState.ACTIVE
    r = WeightRamp(100, 100, 25, initial_weight=0.505)
    r.activate()
    assert r.step() == 0.51
    with pytest.raises(ValueError):
        WeightRamp(100, 100, 25, max_weight=0.5, initial_weight=0.8)
