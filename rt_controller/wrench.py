"""Sensorless external force per hand from the joint torques the motors report (``tau_est``).

The G1 has no wrist force sensor; each arm motor reports ``tau_est``. The arm obeys

    M(q) q̈ + C(q, q̇) q̇ + g(q) = τ_m − τ_f + Jᵀ(q) F_ext

(τ_m the motor torque that ``tau_est`` measures, τ_f the joint friction, F_ext the force the
environment applies on the hand and what it holds, at the TCP, world frame). Two steps:

1. **Joint residual: a generalised-momentum observer** (De Luca & Mattone 2003). With
   p = M(q) q̇ one has ṗ = τ_m − τ_f + Cᵀ q̇ − g + τ_ext, so

       r_k = K_O [ p_k − p_0 − Σ_{j<k} (τ_est,j + Cᵀ_j q̇_j − g_j + r_j) dt ]

   converges to τ_ext − τ_f without differentiating q̇ (a finite-difference q̈ at 50 Hz is what makes
   a plain "RNEA − τ_est" residual noisy). In continuous time r is τ_ext − τ_f through a first-order
   low-pass of time constant 1/K_O = :attr:`WrenchEstimator.tau_s` (**the filter and its lag**:
   63 % of a step after tau_s, a group delay of tau_s at low frequency). Discretely (explicit sum,
   τ_est held over the tick) the residual is stable for K_O dt < 2 and free of ringing for
   K_O dt ≤ 1: tau_s ≥ dt is required (default 0.06 s = 3 ticks).
2. **To the hand: damped least squares on Jᵀ.** The contact is taken at the TCP and without a
   moment (the 7 residuals over-determine the 3 forces), F = (J Jᵀ + λ I)⁻¹ J r with J the 3×7
   translational Jacobian (world-aligned) and λ = :attr:`WrenchEstimator.damping` [m²] (a
   regulariser for near-singular arm poses; 1e-3 m² is small next to J Jᵀ ≈ 0.05–0.3 m² in the
   workspace).

What remains unmodelled, by design (the same as on the robot): the joint friction (0.6 N m static
per G1 arm actuator: a dead band of a few N at the hand, see ``force_deadband_n`` in the
controller), the ``tau_est`` noise, model errors. The held object's weight is *part* of F_ext
(it is a force the environment applies on hand + object). The state is explicit
(:class:`ObserverState`) and every step is a pure function of (state, measurement), so a log replay
reproduces the estimate bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from g1_description.robot import NUM_ARM_JOINTS
from rt_controller.errors import ConfigError
from rt_controller.model import ArmModel

__all__ = ["ObserverState", "WrenchEstimate", "WrenchEstimator", "dls_force"]


@dataclass(frozen=True)
class ObserverState:
    """The momentum observer's state (contract joint order, shape (14,) each).

    Attributes:
        integral: [N m s] p_0 + Σ (τ_est + Cᵀ q̇ − g + r) dt so far.
        r: [N m] residual (estimate of τ_ext − τ_f) at the last update.
        u: [N m] τ_est + Cᵀ q̇ − g at the last measurement (held over the next tick).
    """

    integral: np.ndarray
    r: np.ndarray
    u: np.ndarray


@dataclass(frozen=True)
class WrenchEstimate:
    """One tick's estimate.

    Attributes:
        F_ext: [N] force of the environment on each hand (and what it holds), world frame, shape (2, 3).
        r: [N m] joint residual, shape (14,).
    """

    F_ext: np.ndarray
    r: np.ndarray


def dls_force(jac_lin: np.ndarray, r_arm: np.ndarray, damping: float) -> np.ndarray:
    """F = (J Jᵀ + λ I)⁻¹ J r: the force at the TCP whose Jᵀ F best explains the residual ``r_arm``.

    Args:
        jac_lin: translational Jacobian of one arm, shape (3, 7) [m/rad].
        r_arm: joint residual torques of that arm, shape (7,) [N m].
        damping: λ [m²] > 0.

    Returns:
        [N] shape (3,).
    """
    A = jac_lin @ jac_lin.T
    A[np.diag_indices(len(A))] += damping
    return np.linalg.solve(A, jac_lin @ r_arm)


class WrenchEstimator:
    """Momentum observer + damped least squares on both arms (see the module docstring).

    Args:
        model: the controller's arm model (its own pinocchio data is used, not ``model.data``).
        dt: [s] tick period.
        tau_s: [s] observer time constant 1/K_O, >= dt.
        damping: [m²] DLS damping λ > 0.
        friction_nm: [N m] Coulomb friction of each arm joint the residual is corrected by while the
            joint slides, f_c tanh(q̇ / friction_v_s) (0: no correction). Static friction (|q̇| ≈ 0)
            cannot be known from the measurement and stays a dead band.
        friction_v_s: [rad/s] velocity scale of the smooth sign, > 0.
    """

    def __init__(self, model: ArmModel, *, dt: float, tau_s: float, damping: float, friction_nm: float = 0.0,
                 friction_v_s: float = 0.05) -> None:
        if not (tau_s >= dt > 0.0):
            raise ConfigError(f"wrench estimator: need tau_s >= dt > 0, got tau_s={tau_s!r}, dt={dt!r}")
        if not damping > 0.0:
            raise ConfigError(f"wrench estimator: damping must be > 0, got {damping!r}")
        self.model, self.dt, self.tau_s, self.damping = model, dt, tau_s, damping
        if not (friction_nm >= 0.0 and friction_v_s > 0.0):
            raise ConfigError(f"wrench estimator: need friction_nm >= 0 and friction_v_s > 0, got "
                              f"{friction_nm!r}, {friction_v_s!r}")
        self.k_o = 1.0 / tau_s
        self.friction_nm, self.friction_v_s = friction_nm, friction_v_s
        self._pin = model.model
        self._data = self._pin.createData()
        self._perm = model._perm  # contract -> model index map
        self._zero = np.zeros(NUM_ARM_JOINTS)
        self._damp = damping * np.eye(3)

    def _terms(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p = M q̇, β = Cᵀ q̇ − g), contract order, shape (14,) each."""
        qm, vm = self.model.to_model(q), self.model.to_model(dq)
        g = pin.computeGeneralizedGravity(self._pin, self._data, qm)
        p = pin.rnea(self._pin, self._data, qm, self._zero, vm) - g  # RNEA(q, 0, q̇) = M(q) q̇ + g(q)
        C = pin.computeCoriolisMatrix(self._pin, self._data, qm, vm)
        beta = C.T @ vm - g
        return p[self._perm], beta[self._perm]

    def start(self, q: np.ndarray, dq: np.ndarray, tau_est: np.ndarray) -> ObserverState:
        """Latch the observer on a measurement (residual 0 there)."""
        p, beta = self._terms(q, dq)
        return ObserverState(p, np.zeros(NUM_ARM_JOINTS), tau_est + beta)

    def update(self, state: ObserverState, q: np.ndarray, dq: np.ndarray, tau_est: np.ndarray,
               jac: np.ndarray) -> tuple[ObserverState, WrenchEstimate]:
        """Advance one tick (the previous measurement's τ_est + Cᵀ q̇ − g and r held over it) and map the
        residual to the hands.

        Args:
            state: the observer state after the previous measurement.
            q, dq: [rad], [rad/s] measured now, shape (14,).
            tau_est: [N m] measured now, shape (14,).
            jac: world-aligned 6×7 Jacobians at ``q``, shape (2, 6, 7) (:meth:`ArmModel.jacobians`).

        Returns:
            The new state and the estimate at this measurement.
        """
        p, beta = self._terms(q, dq)
        integral = state.integral + (state.u + state.r) * self.dt
        r = self.k_o * (p - integral)
        tau_ext = r + self.friction_nm * np.tanh(dq / self.friction_v_s) if self.friction_nm > 0.0 else r
        # dls_force for both arms in one batched solve (the same arithmetic, one call).
        J = jac[:, :3, :]  # (2, 3, 7)
        A = J @ J.transpose(0, 2, 1) + self._damp
        F = np.linalg.solve(A, (J @ tau_ext.reshape(2, 7, 1)))[..., 0]
        return ObserverState(integral, r, tau_est + beta), WrenchEstimate(F, r)
