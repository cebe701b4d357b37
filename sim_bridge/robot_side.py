"""The narrow robot-side interface that the MuJoCo bridge implements (and a fake robot could).

The LCM node only talks to this: ``write_command`` latches the latest command, ``advance`` runs
one control period of the robot (physics, or wall time on hardware), ``read_state`` returns the
measured state as the contract message.
"""

from __future__ import annotations

from typing import Protocol

from g1_description.joint_command import JointCommand
from lcm_types import robot_state_t

__all__ = ["RobotSide"]


class RobotSide(Protocol):
    """What a robot side must offer the bridge node."""

    def write_command(self, command: JointCommand) -> JointCommand:
        """Latch ``command`` as the latest; return what will actually be applied."""
        ...

    def advance(self) -> None:
        """Run one control period (20 ms) applying the latest command."""
        ...

    def read_state(self) -> robot_state_t:
        """The measured state now, as ``robot_state_t`` (utime = robot clock, seq filled by the caller)."""
        ...
