"""make hil-sim reruns a task whose attempt was not real time (the emulated G1 fell behind: load, not the
stack), up to three attempts in all; the last attempt must pass every check; other failures are final."""

from __future__ import annotations

from pathlib import Path

import pytest

from hw_bridge import hil_sim


def _run(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, results: list[list[str]]) -> tuple[int, list[Path]]:
    calls: list[Path] = []

    def fake_rehearse(_task: object, out: Path, *_args: object) -> list[str]:
        calls.append(out)
        return results[len(calls) - 1]

    monkeypatch.setattr(hil_sim, "_rehearse", fake_rehearse)
    rc = hil_sim.main(["--tasks", "follow_surface", "--out", str(tmp_path)])
    return rc, calls


def _lag_fail() -> str:
    fails = hil_sim._emulator_fails({"task_max_realtime_lag_s": hil_sim.MAX_REALTIME_LAG_S + 0.5}, "none")
    assert len(fails) == 1
    return fails[0]


def test_an_attempt_that_was_not_real_time_is_rerun_and_a_later_one_decides(monkeypatch: pytest.MonkeyPatch,
                                                                           tmp_path: Path) -> None:
    rc, calls = _run(monkeypatch, tmp_path, [[_lag_fail()], []])
    assert rc == 0 and [c.name for c in calls] == ["follow_surface", "follow_surface_rerun1"]
    rc, calls = _run(monkeypatch, tmp_path, [[_lag_fail()], [_lag_fail()], []])
    assert rc == 0 and len(calls) == 3
    rc, calls = _run(monkeypatch, tmp_path, [[_lag_fail()], [_lag_fail()], [_lag_fail()], []])
    assert rc == 1 and len(calls) == hil_sim.MAX_ATTEMPTS == 3  # three attempts at most


def test_a_late_attempts_other_failures_are_not_evidence_but_the_last_attempt_must_pass_all(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    limit = hil_sim._emulator_fails({"task_max_realtime_lag_s": 0.1, "max_joint_limit_violation_rad": 0.01}, "none")
    assert len(limit) == 1
    rc, calls = _run(monkeypatch, tmp_path, [[_lag_fail(), "cup not lifted"], []])
    assert rc == 0 and len(calls) == 2
    rc, calls = _run(monkeypatch, tmp_path, [[_lag_fail()], limit, []])
    assert rc == 1 and len(calls) == 2  # a real-time attempt's failure is final


def test_any_other_failure_is_not_rerun(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    limit = hil_sim._emulator_fails({"task_max_realtime_lag_s": 0.1, "max_joint_limit_violation_rad": 0.01}, "none")
    rc, calls = _run(monkeypatch, tmp_path, [limit, []])
    assert rc == 1 and len(calls) == 1
