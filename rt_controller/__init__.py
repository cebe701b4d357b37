"""rt_controller: the deterministic 50 Hz cartesian impedance + IK controller of the G1 arms.

Data flow of one tick (:meth:`rt_controller.controller.Controller.step`)::

    robot_state_t ──► safety checks ──► trajectory x_ref ──► impedance model (x_cmd) ──► workspace clip
        ──► IK (q_des) ──► joint limits − margin ──► slew limit ──► gravity tau_ff ──► joint_command_t
    gain_set_t ──► validation ──► pending ──(task boundary)──► rate-limited, stability-checked transition

Everything here is a pure function of (tick index, nominal dt, inputs, own state) except
:mod:`rt_controller.node` (LCM I/O and the loop clock) and :mod:`rt_controller.__main__` (CLI).
"""

from __future__ import annotations

from rt_controller.config import ControllerConfig
from rt_controller.errors import ConfigError, ControllerError, ModelError

__all__ = ["ConfigError", "ControllerConfig", "ControllerError", "ModelError"]
