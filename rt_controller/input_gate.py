"""Freshness gates: which (seq, utime) of one input stream are accepted, in a bounded window.

An input stream (robot states, gain sets, task commands) carries a publisher sequence number and
a publisher timestamp. Accepting "anything greater than the last accepted" lets a single message
at the top of its range (seq = 2**63 - 1) lock every later message out until restart. A
:class:`SeqGate` therefore accepts a message only inside a bounded window ahead of the last
accepted one:

* ``last_seq < seq <= last_seq + seq_window`` and, when the stream has timestamps,
  ``last_utime <= utime <= last_utime + utime_window`` (a timestamp never runs backwards and never
  jumps further than the window);
* the first message of a stream (nothing accepted yet) is accepted whatever its values (the
  publisher's clock is not the controller's, so there is nothing to compare it with);
* **explicit publisher restart**: ``restart_confirm`` consecutive out-of-window messages that are
  in-window *with respect to each other* (seq strictly increasing within ``seq_window``, utime
  non-decreasing within ``utime_window``) re-base the stream on the last of them. A restarted
  publisher (sequence reset to 0, or a clock-based seq far ahead) is back after
  ``restart_confirm`` messages; one forged message at the top of the range stops being a lock-out
  after ``restart_confirm - 1`` legitimate messages, however far it is from them. Up to
  ``max_tracks`` candidate restarts are followed at once (least recently extended dropped first),
  so interleaved garbage cannot starve a real restart.

:meth:`SeqGate.check` is pure (it says what would happen); only :meth:`SeqGate.commit` (the caller
accepted the message's content too) and :meth:`SeqGate.note_out_of_window` (the message was out of
window: it may extend a restart candidate) change the gate. A message whose content is rejected
after it passed the gate is simply not committed, so it advances nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["GATE_SEQ_WINDOW", "GATE_UTIME_WINDOW_US", "RESTART_CONFIRM", "STATE_SEQ_WINDOW", "GateVerdict", "SeqGate"]

# Publishers number their gain sets and task commands from their wall clock in microseconds
# (retrieval node, launcher), so a restarted publisher jumps ahead by the time it was down:
# 2**40 us ~ 12.7 days of down time stays inside the window; 2**63 - 1 does not.
GATE_SEQ_WINDOW = 1 << 40
GATE_UTIME_WINDOW_US = 1 << 40  # [us]
# Robot states come at 50 Hz with seq + 1 each; a longer gap is a stale hold anyway (and a stale
# gap lets the next state re-sync, see Controller), so 1000 (20 s of states) is generous.
STATE_SEQ_WINDOW = 1000
RESTART_CONFIRM = 3


@dataclass(frozen=True)
class GateVerdict:
    """Outcome of :meth:`SeqGate.check`.

    Attributes:
        ok: the message is inside the window (or re-bases the stream as a confirmed restart).
        restart: ``ok`` because it completes a confirmed publisher restart (or is the first message).
        reason: why it is not ok ("" when ok).
    """

    ok: bool
    restart: bool = False
    reason: str = ""


_ACCEPTED = GateVerdict(True)  # the common verdict, shared (immutable)
_FIRST = GateVerdict(True, restart=True)


@dataclass
class _Track:
    seq: int
    utime: int
    count: int
    used: int  # ordering for least-recently-extended eviction


@dataclass
class SeqGate:
    """Bounded acceptance window of one publisher stream (see the module docstring).

    Args:
        name: stream name for reasons ("gain set", "task command", "robot state").
        seq_window: how far ahead of the last accepted seq a message may be.
        utime_window: [us] how far ahead of the last accepted utime a message may be; ``None``:
            the stream's timestamps are not checked.
        restart_confirm: consecutive mutually consistent out-of-window messages that re-base it.
        max_tracks: restart candidates followed at once.
    """

    name: str
    seq_window: int = GATE_SEQ_WINDOW
    utime_window: int | None = GATE_UTIME_WINDOW_US
    restart_confirm: int = RESTART_CONFIRM
    max_tracks: int = 4
    last_seq: int | None = None
    last_utime: int | None = None
    restarts: int = 0
    _tracks: list[_Track] = field(default_factory=list)
    _clock: int = 0

    def __post_init__(self) -> None:
        if self.seq_window < 1 or self.restart_confirm < 1 or self.max_tracks < 1:
            raise ValueError("seq_window, restart_confirm and max_tracks must be >= 1")
        if self.utime_window is not None and self.utime_window < 0:
            raise ValueError("utime_window must be >= 0")

    def _follows(self, seq: int, utime: int, prev_seq: int, prev_utime: int | None) -> str:
        """"" when (seq, utime) is in the window after (prev_seq, prev_utime), else why not."""
        if seq <= prev_seq:
            return f"seq not increasing: {seq} after {prev_seq} (old or duplicate, or replayed)"
        if seq - prev_seq > self.seq_window:
            return f"seq {seq} more than {self.seq_window} ahead of {prev_seq}"
        if self.utime_window is not None and prev_utime is not None:
            if utime < prev_utime:
                return f"stale utime {utime} (before the last accepted {prev_utime})"
            if utime - prev_utime > self.utime_window:
                return f"utime {utime} more than {self.utime_window} us ahead of {prev_utime}"
        return ""

    def _track_for(self, seq: int, utime: int) -> _Track | None:
        for t in self._tracks:
            if not self._follows(seq, utime, t.seq, t.utime):
                return t
        return None

    def check(self, seq: int, utime: int = 0) -> GateVerdict:
        """Would ``(seq, utime)`` be accepted now? Changes nothing."""
        seq, utime = int(seq), int(utime)
        if self.last_seq is None:
            return _FIRST
        why = self._follows(seq, utime, self.last_seq, self.last_utime)
        if not why:
            return _ACCEPTED
        t = self._track_for(seq, utime)
        if t is not None and t.count + 1 >= self.restart_confirm:
            return GateVerdict(True, restart=True)
        return GateVerdict(False, reason=f"{self.name} {why}")

    def commit(self, seq: int, utime: int = 0, *, restart: bool = False) -> None:
        """Record an accepted message (its content passed too)."""
        if restart and self.last_seq is not None:
            self.restarts += 1
        self.last_seq, self.last_utime = int(seq), int(utime)
        if self._tracks:
            self._tracks.clear()

    def note_out_of_window(self, seq: int, utime: int = 0) -> None:
        """Record a message :meth:`check` found out of window: it starts or extends a restart candidate."""
        seq, utime = int(seq), int(utime)
        self._clock += 1
        t = self._track_for(seq, utime)
        if t is not None:
            t.seq, t.utime, t.count, t.used = seq, utime, t.count + 1, self._clock
            return
        if len(self._tracks) >= self.max_tracks:
            self._tracks.remove(min(self._tracks, key=lambda x: x.used))
        self._tracks.append(_Track(seq, utime, 1, self._clock))

    def reset(self) -> None:
        """Forget the stream (the next message is accepted as a first one)."""
        self.last_seq = self.last_utime = None
        self._tracks.clear()
