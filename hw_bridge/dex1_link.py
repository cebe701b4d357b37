"""A stock G1's Dex1-1 grippers over DDS (thin I/O around :mod:`hw_bridge.dex1_mapping`).

Per gripper (left, right): ``rt/dex1/<side>/cmd`` (``unitree_go`` ``MotorCmds_``, one motor) written
by the bridge once per tick, ``rt/dex1/<side>/state`` (``MotorStates_``) read. Same participant as
the arms (:class:`hw_bridge.dds_link.DdsLink`), so same interface and domain. In a dry run the
command writers are never created; :meth:`Dex1Grippers.send_targets` then only describes what it
would send.

Rules (the arm path's, applied to the gripper):

* start-up: :meth:`Dex1Grippers.wait_for_state` raises :class:`NoGripperStateError` when either state
  topic stays silent (the Dex1 service is not running, or the robot has no Dex1-1 grippers);
* limits / slew / effort: :func:`hw_bridge.dex1_mapping.dex1_command` (position within +-step of the
  measured position, kp from the effort limit) on targets the sanitiser already clipped;
* stale state (no sample for ``state_timeout_ticks`` polls): the gripper's last command is sent
  again unchanged (the window is not moved on an old measurement), and the bridge core reports the
  gripper as stale in ``robot_state_t.fault_reason``;
* ramp: commands only go out while the bridge sends arm commands (seeded from the measured gripper
  position at activation, held on a stale controller, nothing after release: the Dex1 service then
  keeps its last command, as the G1 keeps the last arm_sdk one).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

from hw_bridge.can_frames import GripperState
from hw_bridge.dds_link import DdsLink
from hw_bridge.dex1_mapping import Dex1Command, Dex1Mapping, dex1_command, gripper_state_from_dex1
from hw_bridge.errors import ConfigError, NoGripperStateError
from hw_bridge.g1_motors import DEX1_CMD_TOPICS, DEX1_STATE_TOPICS
from hw_bridge.sdk import MotorCmds_, MotorStates_, new_dex1_cmd

__all__ = ["Dex1Config", "Dex1Grippers", "fill_dex1_cmd"]


@dataclass(frozen=True, kw_only=True)
class Dex1Config:
    """Settings of the Dex1-1 backend.

    Attributes:
        mapping: geometry and gains (:class:`hw_bridge.dex1_mapping.Dex1Mapping`).
        state_timeout_ticks: bridge ticks without a state sample after which a gripper is stale.
        startup_timeout_s: [s] how long :meth:`Dex1Grippers.wait_for_state` waits for both state topics.
    """

    mapping: Dex1Mapping = field(default_factory=Dex1Mapping)
    state_timeout_ticks: int = 10
    startup_timeout_s: float = 2.0

    def __post_init__(self) -> None:
        if self.state_timeout_ticks < 1:
            raise ConfigError("Dex1Config.state_timeout_ticks must be >= 1")
        if not self.startup_timeout_s > 0.0:
            raise ConfigError("Dex1Config.startup_timeout_s must be > 0")


def fill_dex1_cmd(msg: Any, cmd: Dex1Command) -> Any:
    """Write ``cmd`` into ``msg.cmds[0]`` of a ``unitree_go`` MotorCmds_ and return ``msg``."""
    m = msg.cmds[0]
    m.mode, m.q, m.dq, m.tau = int(cmd.mode), float(cmd.q), float(cmd.dq), float(cmd.tau)
    m.kp, m.kd = float(cmd.kp), float(cmd.kd)
    return msg


def _describe(side: str, cmd: Dex1Command) -> str:
    return f"rt/dex1/{side}/cmd q={cmd.q:.3f} kp={cmd.kp:.3f} kd={cmd.kd:.4f} dq={cmd.dq:g} tau={cmd.tau:g} mode={cmd.mode}"


class Dex1Grippers:
    """The two Dex1-1 grippers (a :class:`hw_bridge.gripper_backend.GripperBackend`).

    Args:
        dds: the bridge's DDS participant.
        config: mapping and timeouts.
        dry_run: never create the command writers; only describe what would be sent.
    """

    def __init__(self, dds: DdsLink, config: Dex1Config, dry_run: bool = False) -> None:
        self.config = config
        self._dds = dds
        self._readers = [dds.reader(t, MotorStates_, depth=4) for t in DEX1_STATE_TOPICS]
        self._writers = None if dry_run else [dds.writer(t, MotorCmds_) for t in DEX1_CMD_TOPICS]
        self._msgs = [new_dex1_cmd(), new_dex1_cmd()]
        self._motor_q: list[float | None] = [None, None]
        self._age = [10**9, 10**9]
        self._last: list[Dex1Command | None] = [None, None]
        self._pending: list[GripperState | None] = [None, None]
        self.samples = [0, 0]

    @property
    def description(self) -> str:
        """Backend and topics, for the log."""
        return ("Dex1-1 grippers over DDS (rt/dex1/left|right/cmd + state)"
                + (", DRY RUN: command writers NOT created" if self._writers is None else ""))

    @property
    def state_label(self) -> str:
        """What a missing state sample is called in a fault reason."""
        return "rt/dex1/*/state sample"

    def _take(self) -> None:
        for i, reader in enumerate(self._readers):
            samples = DdsLink.take_valid(reader)
            if not samples or not samples[-1].states:
                continue
            s = samples[-1].states[0]
            self.samples[i] += 1
            self._motor_q[i] = float(s.q)
            self._age[i] = 0
            self._pending[i] = gripper_state_from_dex1(self.config.mapping, float(s.q), float(s.dq), float(s.tau_est))

    def wait_for_state(self) -> None:
        """Block until both grippers reported once.

        Raises:
            NoGripperStateError: a state topic stayed silent for ``startup_timeout_s``; the message
                names the topics, the domain and the interface, and what to do.
        """
        end = time.monotonic() + self.config.startup_timeout_s
        while time.monotonic() < end:
            self._take()
            if all(q is not None for q in self._motor_q):
                return
            time.sleep(0.01)
        missing = [t for t, q in zip(DEX1_STATE_TOPICS, self._motor_q, strict=True) if q is None]
        raise NoGripperStateError(
            f"--gripper dex1: no {' / '.join(missing)} (unitree_go MotorStates_) on DDS domain {self._dds.domain_id} via "
            f"{self._dds.interface!r} within {self.config.startup_timeout_s:g} s. Is the Dex1-1 service running on the "
            "robot (README: 'Dex1-1 grippers')? A G1 without Dex1-1 grippers: --gripper none (or --gripper can)")

    def poll(self) -> list[GripperState | None]:
        """Newest state per gripper since the last poll, in contract units (``None`` where none came)."""
        for i in range(2):
            self._age[i] += 1
        self._take()
        out, self._pending = self._pending, [None, None]
        return out

    def commands(self, q_des: list[float], effort_max: list[float]) -> list[Dex1Command | None]:
        """The Dex1 commands for these targets (the last one again where the state is stale; ``None`` if never measured)."""
        out: list[Dex1Command | None] = []
        for i in range(2):
            q_meas = self._motor_q[i]
            if q_meas is None:
                out.append(None)
            elif self._age[i] > self.config.state_timeout_ticks and self._last[i] is not None:
                out.append(self._last[i])
            else:
                out.append(dex1_command(self.config.mapping, q_des[i], effort_max[i], q_meas))
        return out

    def send_targets(self, q_des: list[float], effort_max: list[float]) -> list[str]:
        """Send one MotorCmds_ per gripper (none in a dry run); the lines say what was or would be sent."""
        lines = []
        for i, cmd in enumerate(self.commands(q_des, effort_max)):
            side = ("left", "right")[i]
            if cmd is None:
                lines.append(f"rt/dex1/{side}/cmd: nothing (never measured)")
                continue
            self._last[i] = cmd
            if self._writers is not None:
                self._writers[i].write(fill_dex1_cmd(self._msgs[i], cmd))
            lines.append(_describe(side, cmd))
        return lines

    def close(self) -> None:
        """Nothing to release: the readers and writers go with the participant."""
