"""How the simulated G1 measures its joint torques: joint friction in the physics, noise on ``tau_est``.

A real G1 arm motor reports ``tau_est`` from its phase current: the torque the motor applies (what
the motor law commands, after the torque limit), not the torque that reaches the link. Between the
two sit the gearbox's friction (Unitree publishes a static friction of the order of 0.6 N m for the
G1 arm actuators; Menagerie's g1.xml models 0.3 N m) and the current-sensor noise. The simulator
therefore

* sets MuJoCo's ``frictionloss`` (Coulomb friction, solved by the constraint solver: static and
  sliding) of every arm joint to :attr:`TorqueSensing.arm_friction_nm`, and
* reports ``tau_est`` = the motor torque + white Gaussian noise of standard deviation
  :attr:`TorqueSensing.tau_noise_nm`, drawn from a generator seeded by the scene seed
  (deterministic: the same episode gives the same measurements). With
  :attr:`TorqueSensing.period_mean` (default) the motor torque is its mean over the control period
  (the 10 physics steps of 2 ms since the last state), what a bridge that decimates the motors'
  500 Hz reports to 50 Hz by averaging delivers (an anti-alias filter: the PD torque varies within a
  tick, and a single sample of it is what made the 50 Hz estimate biased during motion, ~3.7 N vs
  ~2.3 N rms free-space error in a check on apply_pressure seed 0); without it, the torque of the
  last physics step.

So an estimator fed from ``tau_est`` sees the friction as an unmodelled torque (a dead band of a
few N at the hand) and the noise, as on the robot. Both are on by default; :meth:`TorqueSensing.ideal`
turns both off (the sim's previous, perfect signal with Menagerie's friction), for comparisons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final

from sim_bridge.errors import SimBridgeError

__all__ = ["ARM_FRICTION_NM", "MENAGERIE_FRICTION_NM", "TAU_NOISE_NM", "TorqueSensing"]

ARM_FRICTION_NM: Final = 0.6  # [N m] static friction of a G1 arm actuator (Unitree's figure, order of)
MENAGERIE_FRICTION_NM: Final = 0.3  # [N m] frictionloss of Menagerie's g1.xml (the model's own default)
TAU_NOISE_NM: Final = 0.15  # [N m] std of the tau_est noise (current-sensor noise, an assumption)


@dataclass(frozen=True, kw_only=True)
class TorqueSensing:
    """Joint friction and torque-measurement noise of the simulated arms.

    Attributes:
        arm_friction_nm: [N m] MuJoCo ``frictionloss`` of each of the 14 arm joints (>= 0).
        tau_noise_nm: [N m] standard deviation of the white noise added to each ``tau_est`` (>= 0).
        period_mean: report the motor torque's mean over the control period (else the last sample).
    """

    arm_friction_nm: float = ARM_FRICTION_NM
    tau_noise_nm: float = TAU_NOISE_NM
    period_mean: bool = True

    def __post_init__(self) -> None:
        for name in ("arm_friction_nm", "tau_noise_nm"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise SimBridgeError(f"TorqueSensing.{name}: must be a finite number >= 0, got {value!r}")

    @staticmethod
    def ideal() -> TorqueSensing:
        """No noise, Menagerie's own friction, the last sample: the ``tau_est`` the sim reported before."""
        return TorqueSensing(arm_friction_nm=MENAGERIE_FRICTION_NM, tau_noise_nm=0.0, period_mean=False)
