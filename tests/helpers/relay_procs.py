"""Start relay ends as real processes and read their output (shared by the relay tests)."""

from __future__ import annotations

import contextlib
import os
import queue
import random
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent.parent


def free_urls(n: int, *, ttl: int = 0, group: str = "239.255.76.67") -> list[str]:
    """``n`` distinct udpm URLs on random ports (each test gets private buses)."""
    ports = random.SystemRandom().sample(range(20000, 60000), n)
    return [f"udpm://{group}:{p}?ttl={ttl}" for p in ports]


@dataclass
class Proc:
    """A child process whose merged output lines are collected by a thread."""

    popen: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    _q: queue.Queue[str] = field(default_factory=queue.Queue)

    def __post_init__(self) -> None:
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            self.lines.append(line.rstrip("\n"))
            self._q.put(line)

    def wait_for(self, needle: str, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(needle in line for line in self.lines):
                return True
            with contextlib.suppress(queue.Empty):
                self._q.get(timeout=0.1)
        return any(needle in line for line in self.lines)

    def stop(self, timeout_s: float = 10.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
        try:
            rc = self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            rc = self.popen.wait()
        time.sleep(0.1)  # the reader thread takes the last lines
        return rc

    def last_counters(self) -> dict[str, int]:
        """The drop counters of the last ``relay <end>: ... dropped a=1 b=2 ...`` line."""
        for line in reversed(self.lines):
            if " dropped " in line:
                return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", line)}
        return {}


def start(argv: Sequence[str], *, prefix: Sequence[str] = (), env: dict[str, str] | None = None) -> Proc:
    """Start ``python ARGV`` (behind ``prefix``, e.g. ``ip netns exec NS``) with merged output."""
    full_env = dict(os.environ, PYTHONUNBUFFERED="1", **(env or {}))
    p = subprocess.Popen([*prefix, sys.executable, *argv], cwd=ROOT, env=full_env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    return Proc(p)


def relay_argv(end: str, *, local: str, lan: str, key: Path, extra: Sequence[str] = ()) -> list[str]:
    return ["-m", "relay", "run", "--end", end, "--local", local, "--lan", lan, "--key", str(key), "--status-every", "1",
            *extra]
