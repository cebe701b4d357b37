"""Replay window on counter + time (pure: the caller passes the receiver's clock).

Per sender session (a relay process start), IPsec-style: the highest counter seen and a bitmap of
the ``width`` counters below it. A counter already seen, or older than the window, is ``replayed``
(a LAN duplicate is one too); a frame whose ``time_us`` is more than ``max_skew_us`` away from the
receiver's clock is ``stale``, which bounds the replay of a captured frame from a session the
window no longer remembers (or from before the receiver started) to ``max_skew_us``. Reordered
frames inside the window are accepted once. Only frames whose MAC held reach the window, so
forged bytes cannot evict sessions or advance counters.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

from relay.framing import Drop

__all__ = ["ReplayWindow"]


@dataclass
class _Session:
    highest: int
    seen: int  # bit i set: counter (highest - i) was accepted


@dataclass
class ReplayWindow:
    """Accept each (sender, counter) once, within ``max_skew_us`` of the receiver's clock.

    Args:
        width: counters remembered below the highest one per session.
        max_skew_us: [us] largest |time_us - now_us| accepted.
        max_sessions: sessions remembered (least recently used ones are forgotten).
    """

    width: int = 1024
    max_skew_us: int = 2_000_000
    max_sessions: int = 16
    _sessions: OrderedDict[int, _Session] = field(default_factory=OrderedDict)

    def check(self, sender: int, counter: int, time_us: int, now_us: int) -> Drop | None:
        """``None`` and remember the frame when it is fresh, else why it is dropped."""
        if abs(time_us - now_us) > self.max_skew_us:
            return Drop.STALE
        s = self._sessions.get(sender)
        if s is None:
            self._sessions[sender] = _Session(highest=counter, seen=1)
            while len(self._sessions) > self.max_sessions:
                self._sessions.popitem(last=False)
            return None
        self._sessions.move_to_end(sender)
        if counter > s.highest:
            shift = counter - s.highest
            s.seen = ((s.seen << shift) | 1) & ((1 << self.width) - 1) if shift < self.width else 1
            s.highest = counter
            return None
        back = s.highest - counter
        if back >= self.width or (s.seen >> back) & 1:
            return Drop.REPLAYED
        s.seen |= 1 << back
        return None
