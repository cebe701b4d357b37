"""LAN fault injection for tests (``tc netem`` is not available here): a seeded link emulator.

Every frame the relay sends goes through :meth:`LinkEmulator.submit`; :meth:`due` hands back the
copies whose time has come. Per frame, independently, from one ``random.Random(seed)``:

* **loss** with probability ``loss``: no copy is sent;
* **delay** ``delay_ms`` plus a uniform **jitter** in [0, ``jitter_ms``]; copies leave in FIFO order
  (a link queue: jitter alone does not reorder, as on a switched LAN);
* **duplication** with probability ``dup``: a second copy with its own delay;
* **reordering** with probability ``reorder``: the copy skips the FIFO and is held ``reorder_ms``
  more, so frames sent after it overtake it.

Pure apart from the clock value the caller passes: the same seed and submit times give the same
schedule.
"""

from __future__ import annotations

import heapq
import random
from dataclasses import dataclass, field
from typing import Any

from relay.errors import RelayError

__all__ = ["FaultModel", "LinkEmulator"]


@dataclass(frozen=True, kw_only=True)
class FaultModel:
    """What the emulated link does to frames (all off by default)."""

    loss: float = 0.0  # probability per frame
    delay_ms: float = 0.0  # [ms] fixed one-way delay
    jitter_ms: float = 0.0  # [ms] uniform extra delay in [0, jitter_ms]
    dup: float = 0.0  # probability per frame of a second copy
    reorder: float = 0.0  # probability per frame of leaving out of order
    reorder_ms: float = 30.0  # [ms] extra hold of a reordered frame
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("loss", "dup", "reorder"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise RelayError(f"fault model: {name} = {v} is not a probability")
        for name in ("delay_ms", "jitter_ms", "reorder_ms"):
            v = getattr(self, name)
            if not 0.0 <= v <= 60_000.0:
                raise RelayError(f"fault model: {name} = {v} ms out of [0, 60000]")

    @property
    def active(self) -> bool:
        return any((self.loss, self.delay_ms, self.jitter_ms, self.dup, self.reorder))


@dataclass
class LinkEmulator:
    """Schedules frames through a :class:`FaultModel` (times in seconds, the caller's clock)."""

    model: FaultModel
    counts: dict[str, int] = field(default_factory=lambda: {"submitted": 0, "lost": 0, "duplicated": 0, "reordered": 0})
    _rng: random.Random = field(init=False)
    _heap: list[tuple[float, int, Any]] = field(default_factory=list)
    _fifo_tail: float = 0.0
    _n: int = 0

    def __post_init__(self) -> None:
        self._rng = random.Random(self.model.seed)

    def submit(self, now: float, item: Any) -> None:
        """Put one frame on the link at time ``now`` [s]."""
        m, rng = self.model, self._rng
        self.counts["submitted"] += 1
        lost = rng.random() < m.loss
        copies = 2 if rng.random() < m.dup else 1
        if lost:
            self.counts["lost"] += 1
            return
        if copies == 2:
            self.counts["duplicated"] += 1
        for _ in range(copies):
            t = now + (m.delay_ms + rng.uniform(0.0, m.jitter_ms)) / 1e3
            if rng.random() < m.reorder:
                self.counts["reordered"] += 1
                t += m.reorder_ms / 1e3
            else:
                t = max(t, self._fifo_tail)
                self._fifo_tail = t
            self._n += 1
            heapq.heappush(self._heap, (t, self._n, item))

    def due(self, now: float) -> list[Any]:
        """The copies whose release time is <= ``now``, in release order."""
        out = []
        while self._heap and self._heap[0][0] <= now:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_release(self) -> float | None:
        """[s] when the next copy is due, or ``None`` when the link is empty."""
        return self._heap[0][0] if self._heap else None
