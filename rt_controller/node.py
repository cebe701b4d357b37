"""The controller process: LCM I/O and the loop clock around the pure :class:`Controller`.

The node is the only place that touches a clock or the bus. Each loop iteration is exactly
read → update → write (ros2_control): the LCM callbacks only buffer raw bytes per input channel;
a tick hands the buffers to :meth:`Controller.step` and publishes the command (when there is one)
and the status. Two schedules:

* **real-time** (default, ``--rate`` Hz): ticks on absolute deadlines ``t0 + k / rate``
  (no drift from wake-up jitter); a tick that finishes after the next deadline counts as an
  overrun (``controller_status_t.overrun_count``); when more than one period behind, the
  schedule skips ahead instead of bursting ticks. Staleness (no state for 100 ms) is detected
  by the controller in ticks.
* Before the first tick the node publishes a start marker (a status with tick = -1 and its
  ``run_id``) and drops the inputs that arrived before the marker came back, so an lcm-logger log
  can be replayed exactly (:mod:`rt_controller.replay`).
* **lockstep** (``--lockstep``): one tick per received ``robot_state_t`` (the sim bridge waits
  for the command before stepping). Messages of another type on the state channel do not trigger
  a tick; they are handed to the next tick and rejected there with a reason.
"""

from __future__ import annotations

import logging
import secrets
import signal
import threading
import time
from dataclasses import dataclass, field

import lcm

from lcm_types import channels, controller_status_t, robot_state_t
from lcm_types.codec import decode, encode, type_for_fingerprint
from lcm_types.errors import ContractError
from rt_controller.controller import Controller, TickInputs, TickOutput

__all__ = ["ControllerNode", "NodeStats"]

log = logging.getLogger("rt_controller")


@dataclass
class NodeStats:
    """Loop counters.

    Attributes:
        ticks: ticks run.
        overruns: ticks that finished after the next deadline (real-time mode).
        receive_errors: LCM receive calls that failed (logged, then the loop goes on).
        compute_s: [s] per-tick compute times of the last ticks (bounded list).
    """

    ticks: int = 0
    overruns: int = 0
    receive_errors: int = 0
    compute_s: list[float] = field(default_factory=list)


class ControllerNode:
    """Runs a :class:`Controller` on an LCM bus.

    Args:
        controller: the pure controller.
        lc: an open LCM instance.
        lockstep: tick once per received state instead of on the clock.
        rate_hz: [Hz] tick rate in real-time mode (should equal 1 / dt_nominal).
    """

    def __init__(self, controller: Controller, lc: lcm.LCM, *, lockstep: bool = False, rate_hz: float = 50.0) -> None:
        self.controller, self.lc, self.lockstep, self.period = controller, lc, lockstep, 1.0 / rate_hz
        self.stats = NodeStats()
        self._states: list[bytes] = []
        self._gains: list[bytes] = []
        self._tasks: list[bytes] = []
        self._state_ready = False
        self.stop_event = threading.Event()
        self.run_id = secrets.randbits(62)
        lc.subscribe(channels.ROBOT_STATE, self._on_state)
        lc.subscribe(channels.GAIN_SET, lambda _c, data: self._gains.append(bytes(data)))
        lc.subscribe(channels.TASK_COMMAND, lambda _c, data: self._tasks.append(bytes(data)))

    def _on_state(self, _channel: str, data: bytes) -> None:
        self._states.append(bytes(data))
        if type_for_fingerprint(data) is robot_state_t:
            self._state_ready = True

    def _tick(self, tick: int) -> TickOutput:
        inputs = TickInputs(states=self._states, gain_sets=self._gains, task_commands=self._tasks)
        self._states, self._gains, self._tasks, self._state_ready = [], [], [], False
        t0 = time.perf_counter()
        out = self.controller.step(tick, inputs)
        self.stats.compute_s.append(time.perf_counter() - t0)
        del self.stats.compute_s[:-1000]
        if out.command is not None:
            self.lc.publish(channels.JOINT_COMMAND, encode(channels.JOINT_COMMAND, out.command))
        out.status.overrun_count = self.stats.overruns
        out.status.run_id = self.run_id
        self.lc.publish(channels.CONTROLLER_STATUS, encode(channels.CONTROLLER_STATUS, out.status))
        if out.status.fault_reason and tick % 50 == 0:
            log.warning("tick %d holding: %s", tick, out.status.fault_reason)
        self.stats.ticks += 1
        return out

    def _start_marker(self, timeout_s: float = 1.0) -> None:
        """Publish the start marker and drop every input that arrived before it came back.

        Loopback multicast delivers each packet to every socket in send order, so the inputs the
        node keeps are exactly those an lcm-logger logged after the marker (see replay).
        """
        seen = threading.Event()

        def on_status(_channel: str, data: bytes) -> None:
            try:
                st = decode(channels.CONTROLLER_STATUS, data)
            except ContractError:
                return
            if st.tick == -1 and st.run_id == self.run_id:
                seen.set()
                self._states, self._gains, self._tasks, self._state_ready = [], [], [], False

        sub = self.lc.subscribe(channels.CONTROLLER_STATUS, on_status)
        marker = controller_status_t()
        marker.tick, marker.run_id, marker.state_seq = -1, self.run_id, -1
        marker.mode, marker.active_gain_seq, marker.pending_gain_seq = controller_status_t.MODE_WAIT_STATE, -1, -1
        marker.last_rejection_utime, marker.num_arms, marker.arms = -1, 0, []
        self.lc.publish(channels.CONTROLLER_STATUS, encode(channels.CONTROLLER_STATUS, marker))
        end = time.monotonic() + timeout_s
        while not seen.is_set() and time.monotonic() < end:
            self._handle(20)
        self.lc.unsubscribe(sub)
        if not seen.is_set():
            log.warning("start marker did not come back within %.1f s (no loopback?): a log replay may misalign",
                        timeout_s)
            self._states, self._gains, self._tasks, self._state_ready = [], [], [], False

    def _handle(self, timeout_ms: int) -> int:
        """One LCM receive; a receive error is logged and counted, never fatal to the loop."""
        try:
            return int(self.lc.handle_timeout(timeout_ms))
        except OSError as exc:
            self.stats.receive_errors += 1
            if self.stats.receive_errors <= 10 or self.stats.receive_errors % 1000 == 0:
                log.warning("LCM receive error #%d: %s", self.stats.receive_errors, exc)
            return 0

    def run(self, max_ticks: int | None = None) -> NodeStats:
        """Publish the start marker, then loop until :attr:`stop_event` is set or ``max_ticks`` ticks ran."""
        self._start_marker()
        tick = 0
        next_deadline = time.monotonic()
        while not self.stop_event.is_set() and (max_ticks is None or tick < max_ticks):
            if self.lockstep:
                self._handle(100)
                while self._handle(0) > 0:  # drain whatever else is queued
                    pass
                if not self._state_ready:
                    continue
                self._tick(tick)
            else:
                # Read until the absolute deadline, then update and write.
                while (remaining := next_deadline - time.monotonic()) > 0:
                    self._handle(max(1, int(remaining * 1000)))
                while self._handle(0) > 0:
                    pass
                self._tick(tick)
                next_deadline += self.period
                now = time.monotonic()
                if now > next_deadline:
                    self.stats.overruns += 1
                    if now > next_deadline + self.period:  # far behind: skip ahead, never burst
                        next_deadline = now
            tick += 1
        return self.stats

    def install_signal_handlers(self) -> None:
        """Stop the loop cleanly on SIGINT / SIGTERM."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: self.stop_event.set())
