"""Test-session set-up shared by every test.

* Each pytest run uses its own LCM port (``LCM_DEFAULT_URL``), so a demo or a second test run
  on the same machine never hears this run's traffic. Child processes inherit it.
* Offline model hubs and headless EGL rendering, as in production.
"""

from __future__ import annotations

import os
import random

import pytest

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
_PORT = random.SystemRandom().randint(20000, 60000)
os.environ["LCM_DEFAULT_URL"] = f"udpm://239.255.76.67:{_PORT}?ttl=0"


@pytest.fixture
def lcm_url() -> str:
    """The udpm:// URL of this test run's private bus."""
    return os.environ["LCM_DEFAULT_URL"]
