"""Test-session set-up shared by every test.

* Each pytest run uses its own LCM port (``LCM_DEFAULT_URL``), so a demo or a second test run
  on the same machine never hears this run's traffic. Child processes inherit it.
* Offline model hubs and headless EGL rendering, as in production.
* The committed databases are read-only for the whole run: ``HVLM_DB_READONLY=1`` makes
  ``retrieval db accept`` refuse to write them (tests accept into copies), and the session fails
  if their bytes changed anyway.
"""

from __future__ import annotations

import hashlib
import os
import platform
import random
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
_PORT = random.SystemRandom().randint(20000, 60000)
os.environ["LCM_DEFAULT_URL"] = f"udpm://239.255.76.67:{_PORT}?ttl=0"
os.environ["HVLM_DB_READONLY"] = "1"
_DATA = Path(__file__).resolve().parent.parent / "retrieval" / "data"


def _data_hashes() -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(_DATA.glob("*.json*"))}


@pytest.fixture(scope="session", autouse=True)
def _committed_databases_unchanged() -> Iterator[None]:
    before = _data_hashes()
    yield
    changed = sorted(k for k, v in _data_hashes().items() if before.get(k) != v)
    assert not changed, f"the test run modified committed database files: {changed}"


@pytest.fixture
def lcm_url() -> str:
    """The udpm:// URL of this test run's private bus."""
    return os.environ["LCM_DEFAULT_URL"]


# ------------------------------------------------------------------ fault-injection table (make faults)
# Every test marked ``@pytest.mark.fault_class("<class>")`` (here or in any other test file) is one
# fault-injection case; ``--fault-table`` prints, per class, how many cases ran, how many were handled
# (the test passed: the stack survived and did the right thing) and how many were not (crashes).
_FAULT_ROWS: dict[str, dict[str, int]] = {}
_FAULT_CLASS_OF: dict[str, str] = {}


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--fault-table", action="store_true", help="print the fault-injection table (make faults)")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        mark = item.get_closest_marker("fault_class")
        if mark is not None:
            _FAULT_CLASS_OF[item.nodeid] = str(mark.args[0]) if mark.args else "unnamed"


# ------------------------------------------------------------------ the machine a run had (printed at the end)
# A failure that depends on load or on real-time scheduling is only diagnosable when the output says what the
# machine was: CPU, cores, 1-minute load (at start, highest seen after a test, at the end), SCHED_FIFO allowed.
def _load1() -> float:
    try:
        return float(Path("/proc/loadavg").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return float("nan")


_LOAD = dict.fromkeys(("start", "max"), _load1())


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _sched_fifo_allowed() -> str:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    try:
        done = subprocess.run([sys.executable, "-c", probe], check=False, capture_output=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"unknown ({exc})"
    return "yes" if done.returncode == 0 else "no (the real-time nodes ran as SCHED_OTHER)"


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    if report.when == "call":
        _LOAD["max"] = max(_LOAD["max"], _load1())
    cls = _FAULT_CLASS_OF.get(report.nodeid)
    if cls is None or report.skipped or not (report.when == "call" or (report.when == "setup" and report.failed)):
        return  # one count per case: its call, or a set-up error (a crash of that case)
    row = _FAULT_ROWS.setdefault(cls, {"cases": 0, "handled": 0, "crashes": 0})
    row["cases"] += 1
    row["handled" if report.passed else "crashes"] += 1


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    tr = terminalreporter
    tr.write_line(f"machine: {_cpu_model()}, {os.cpu_count()} cores; load (1 min) {_LOAD['start']:.1f} at start, "
                  f"{_LOAD['max']:.1f} highest after a test, {_load1():.1f} at the end; SCHED_FIFO allowed: "
                  f"{_sched_fifo_allowed()}")
    if not config.getoption("--fault-table"):
        return
    tr.write_sep("=", "fault-injection table")
    tr.write_line(f"{'class':<28}{'cases':>7}{'handled':>9}{'crashes':>9}")
    total = {"cases": 0, "handled": 0, "crashes": 0}
    for cls in sorted(_FAULT_ROWS):
        row = _FAULT_ROWS[cls]
        tr.write_line(f"{cls:<28}{row['cases']:>7}{row['handled']:>9}{row['crashes']:>9}")
        for k in total:
            total[k] += row[k]
    tr.write_line(f"{'total':<28}{total['cases']:>7}{total['handled']:>9}{total['crashes']:>9}")
