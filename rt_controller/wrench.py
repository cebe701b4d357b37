"""Sensorless external force per hand from the joint torques the motors report (``tau_est``).

The G1 has no wrist force sensor; each arm motor reports ``tau_est``. The arm obeys

    M(q) q̈ + C(q, q̇) q̇ + g(q) = τ_m − τ_f + Jᵀ(q) F_ext

(τ_m the motor torque that ``tau_est`` measures, τ_f the joint friction, F_ext the force the
environment applies on the hand and what it holds, at the TCP, world frame). Two steps:

1. **Joint residual: a generalised-momentum observer** (De Luca & Mattone 2003). With
   p = M(q) q̇ one has ṗ = τ_m − τ_f + Cᵀ q̇ − g + τ_ext, so

       r_k = K_O [ p_k − p_0 − Σ_{j<=k} (τ_est,j + Cᵀ_{j−1} q̇_{j−1} − g_{j−1} + r_{j−1}) dt ]

   converges to τ_ext − τ_f without differentiating q̇ (a finite-difference q̈ at 50 Hz is what makes
   a plain "RNEA − τ_est" residual noisy: inertia and Coriolis are in it exactly, through p and
   Cᵀ q̇). ``tau_est`` at state k is the motor torque over the period (t_{k−1}, t_k] that ends at that
   state (its mean, as a bridge that averages the motors' 500 Hz reports delivers), so it is the
   measurement that integrates over that period — not the previous one, which put the torque one
   tick late into the integral (a 20 ms misalignment, most of the error while the arm accelerates).
   In continuous time r is τ_ext − τ_f through a first-order low-pass of time constant
   1/K_O = :attr:`WrenchEstimator.tau_s` (**the filter and its lag**: 63 % of a step after tau_s, a
   group delay of tau_s at low frequency). Discretely the residual is stable for K_O dt < 2 and free
   of ringing for K_O dt ≤ 1: tau_s ≥ dt is required (default 0.04 s = 2 ticks).
2. **Friction.** Sliding joints: the Coulomb friction f_c tanh(q̇ / v_s) is added back (f_c 0.6 N m,
   v_s 0.02 rad/s: the simulator's friction, mean over a tick against |q̇| at the tick's end, reaches
   half of f_c at ~0.01 rad/s and all of it above ~0.08 rad/s; on a robot v_s is identified the same
   way). What stays unknown — friction while a joint sticks or reverses, and the ``tau_est`` noise —
   is a **dead band per joint**: a joint's residual may be explained by up to ``band_nm`` of unknown
   torque (default 0.3 N m = 2 σ of the simulator's noise) plus ``band_stick`` × f_c × (1 − |tanh|) of
   unknown static friction (default 0.6), and the force is the smallest one consistent with that (below).
3. **To the hand: damped least squares on Jᵀ with the per-joint dead band.** The contact is taken at
   the TCP and without a moment (the 7 residuals over-determine the 3 forces):

       min_{F, |f_i| ≤ b_i}  |r − f − Jᵀ F|² + λ |F|²,

   J the 3×7 translational Jacobian (world-aligned), b the band, λ = :attr:`WrenchEstimator.damping`
   [m²] (a regulariser for near-singular arm poses). Without a band this is F = (J Jᵀ + λ I)⁻¹ J r.
   With it, a convex problem solved by a fixed number (``band_iterations``) of alternating exact
   minimisations (F given f: the DLS solve; f given F: clip(r − Jᵀ F, ±b)), which decrease the cost
   monotonically; deterministic (compiled: :func:`rt_controller.kernels.dead_band_forces`). In
   free space the residual is mostly inside the band and F is 0; in contact the estimate is short
   of the truth by at most what the band can hold.

What remains unmodelled, by design (the same as on the robot): friction beyond the model, the
noise beyond the band, model errors. The held object's weight is *part* of F_ext
(it is a force the environment applies on hand + object). The state is explicit
(:class:`ObserverState`) and every step is a pure function of (state, measurement), so a log replay
reproduces the estimate bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from g1_description.robot import NUM_ARM_JOINTS
from rt_controller.errors import ConfigError
from rt_controller.kernels import dead_band_forces, observer_step
from rt_controller.model import ArmModel

__all__ = ["ObserverState", "WrenchEstimate", "WrenchEstimator", "dls_force"]


class ObserverState(NamedTuple):
    """The momentum observer's state (contract joint order, shape (14,) each; a tuple: one per tick, cheaply).

    Attributes:
        integral: [N m s] p_0 + Σ (τ_est + Cᵀ q̇ − g + r) dt so far.
        r: [N m] residual (estimate of τ_ext − τ_f) at the last update.
        beta: [N m] Cᵀ q̇ − g at the last measurement (held over the next tick).
    """

    integral: np.ndarray
    r: np.ndarray
    beta: np.ndarray


class WrenchEstimate(NamedTuple):
    """One tick's estimate (a tuple: one per tick, cheaply).

    Attributes:
        F_ext: [N] force of the environment on each hand (and what it holds), world frame, shape (2, 3).
        r: [N m] joint residual, shape (14,).
        tau_ext: [N m] the residual with the sliding friction added back (what the hand forces explain), (14,).
    """

    F_ext: np.ndarray
    r: np.ndarray
    tau_ext: np.ndarray | None = None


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
    """Momentum observer + friction model + dead-banded damped least squares on both arms (module docstring).

    Args:
        model: the controller's arm model (its own pinocchio data is used, not ``model.data``).
        dt: [s] tick period.
        tau_s: [s] observer time constant 1/K_O, >= dt.
        damping: [m²] DLS damping λ > 0.
        friction_nm: [N m] Coulomb friction f_c of each arm joint the residual is corrected by while the
            joint slides, f_c tanh(q̇ / friction_v_s) (0: no correction).
        friction_v_s: [rad/s] velocity scale of the smooth sign, > 0.
        band_nm: [N m] per-joint dead band for unmodelled torque (noise, model error), >= 0.
        band_stick: fraction of f_c (1 − |tanh(q̇ / v_s)|) added to the band (friction of a sticking
            joint, which the measurement cannot know), >= 0.
        band_iterations: alternating minimisations of the dead-banded least squares, >= 1.
    """

    def __init__(self, model: ArmModel, *, dt: float, tau_s: float, damping: float, friction_nm: float = 0.0,
                 friction_v_s: float = 0.02, band_nm: float = 0.0, band_stick: float = 0.0,
                 band_iterations: int = 10) -> None:
        if not (tau_s >= dt > 0.0):
            raise ConfigError(f"wrench estimator: need tau_s >= dt > 0, got tau_s={tau_s!r}, dt={dt!r}")
        if not damping > 0.0:
            raise ConfigError(f"wrench estimator: damping must be > 0, got {damping!r}")
        self.model, self.dt, self.tau_s, self.damping = model, float(dt), float(tau_s), float(damping)
        if not (friction_nm >= 0.0 and friction_v_s > 0.0 and band_nm >= 0.0 and band_stick >= 0.0
                and band_iterations >= 1):
            raise ConfigError(f"wrench estimator: need friction_nm, band_nm, band_stick >= 0, friction_v_s > 0 and "
                              f"band_iterations >= 1, got {friction_nm!r}, {band_nm!r}, {band_stick!r}, "
                              f"{friction_v_s!r}, {band_iterations!r}")
        self.k_o = 1.0 / tau_s
        self.friction_nm, self.friction_v_s = float(friction_nm), float(friction_v_s)
        self.band_nm, self.band_stick, self.band_iterations = float(band_nm), float(band_stick), int(band_iterations)
        self._pin = model.model
        self._data = self._pin.createData()
        self._perm = model._perm  # contract -> model index map
        self._zero = np.zeros(NUM_ARM_JOINTS)

    def _terms(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p = M q̇, β = Cᵀ q̇ − g), contract order, shape (14,) each."""
        qm, vm = self.model.to_model(q), self.model.to_model(dq)
        g = pin.computeGeneralizedGravity(self._pin, self._data, qm)
        p = pin.rnea(self._pin, self._data, qm, self._zero, vm) - g  # RNEA(q, 0, q̇) = M(q) q̇ + g(q)
        C = pin.computeCoriolisMatrix(self._pin, self._data, qm, vm)
        beta = C.T @ vm - g
        return p[self._perm], beta[self._perm]

    def start(self, q: np.ndarray, dq: np.ndarray, tau_est: np.ndarray) -> ObserverState:
        """Latch the observer on a measurement (residual 0 there; ``tau_est`` is not needed to start)."""
        p, beta = self._terms(q, dq)
        return ObserverState(p, np.zeros(NUM_ARM_JOINTS), beta)

    def update(self, state: ObserverState, q: np.ndarray, dq: np.ndarray, tau_est: np.ndarray,
               jac: np.ndarray) -> tuple[ObserverState, WrenchEstimate]:
        """Advance one tick (this measurement's τ_est, the motor torque over the tick that ends now, with the
        previous measurement's Cᵀ q̇ − g and r held over it) and map the residual to the hands.

        Args:
            state: the observer state after the previous measurement.
            q, dq: [rad], [rad/s] measured now, shape (14,).
            tau_est: [N m] measured now, shape (14,).
            jac: world-aligned 6×7 Jacobians at ``q``, shape (2, 6, 7) (:meth:`ArmModel.jacobians`).

        Returns:
            The new state and the estimate at this measurement.
        """
        p, beta = self._terms(q, dq)
        integral, r, tau_ext, F = observer_step(
            p, state.integral, state.beta, state.r, np.asarray(tau_est, dtype=np.float64), np.asarray(dq, dtype=np.float64),
            jac, self.dt, self.k_o, self.friction_nm, self.friction_v_s, self.band_nm, self.band_stick, self.damping,
            self.band_iterations)
        return ObserverState(integral, r, beta), WrenchEstimate(F, r, tau_ext)

    def hand_forces(self, tau_ext: np.ndarray, jac: np.ndarray, band: np.ndarray | float) -> np.ndarray:
        """min over F, |f| <= band of |τ_ext − f − Jᵀ F|² + λ |F|², both arms (module docstring, step 3).

        Args:
            tau_ext: [N m] joint torques to explain, shape (14,).
            jac: world-aligned Jacobians, shape (2, 6, 7).
            band: [N m] per-joint dead band, shape (14,) or a scalar (0: plain DLS).

        Returns:
            [N] shape (2, 3).
        """
        b = band if isinstance(band, np.ndarray) and band.shape == (NUM_ARM_JOINTS,) and band.dtype == np.float64 \
            else np.broadcast_to(np.asarray(band, dtype=np.float64), (NUM_ARM_JOINTS,))
        return dead_band_forces(jac, np.asarray(tau_ext, dtype=np.float64), b, self.damping,  # type: ignore[no-any-return]
                                self.band_iterations)
