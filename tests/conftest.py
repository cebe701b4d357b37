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
import random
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
