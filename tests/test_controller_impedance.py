"""The discrete impedance model against the closed-form solution of M ë + D ė + K e = 0."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rt_controller.config import ControllerConfig
from rt_controller.impedance import ImpedanceState, discretise, impedance_step, virtual_force

DT = 0.02
# The discretisation is the exact flow of the ODE, so the samples match the closed form to rounding.
TOL = 1e-9  # [m]


def closed_form(K: float, D: float, M: float, *, e0: float, de0: float, t: np.ndarray) -> np.ndarray:
    """Textbook solution of M ë + D ė + K e = 0 from (e0, ė0), written independently of the module."""
    wn = math.sqrt(K / M)
    zeta = D / (2.0 * math.sqrt(K * M))
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        return np.exp(-zeta * wn * t) * (e0 * np.cos(wd * t) + (de0 + zeta * wn * e0) / wd * np.sin(wd * t))
    if zeta == 1.0:
        return (e0 + (de0 + wn * e0) * t) * np.exp(-wn * t)
    r1 = -zeta * wn + wn * math.sqrt(zeta * zeta - 1.0)
    r2 = -zeta * wn - wn * math.sqrt(zeta * zeta - 1.0)
    c1 = (de0 - r2 * e0) / (r1 - r2)
    c2 = e0 - c1
    return c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t)


def simulate(K: float, D: float, M: float, *, e0: float, de0: float, n: int, a: float = 0.0) -> np.ndarray:
    disc = discretise(np.full(3, K), np.full(3, D), np.full(3, M), DT)
    state = ImpedanceState(np.full(3, e0), np.full(3, de0))
    out = [state.e[0]]
    for _ in range(n):
        state = impedance_step(state, np.full(3, a), disc)
        out.append(state.e[0])
    return np.array(out)


@pytest.mark.parametrize(
    ("K", "D", "M", "case"),
    [
        (4.0, 1.0, 1.0, "under-damped (ζ = 0.25)"),
        (3.0, 2.0, 1.0, "under-damped, follow_surface gains (ζ = 0.58)"),
        (4.0, 4.0, 1.0, "critically damped (ζ = 1)"),
        (2.0, 6.0, 1.0, "over-damped (ζ = 2.1)"),
        (6.0, 1.5, 2.0, "under-damped, heavier M"),
    ],
)
@pytest.mark.parametrize(("e0", "de0"), [(0.05, 0.0), (-0.02, 0.3)])
def test_discrete_response_matches_closed_form(K: float, D: float, M: float, case: str, e0: float,  # noqa: PLR0917
                                               de0: float) -> None:
    n = 500  # 10 s
    t = np.arange(n + 1) * DT
    err = np.max(np.abs(simulate(K, D, M, e0=e0, de0=de0, n=n) - closed_form(K, D, M, e0=e0, de0=de0, t=t)))
    assert err < TOL, f"{case}: max |e_discrete - e_closed_form| = {err:.3g} m"


def test_near_critical_damping_is_continuous() -> None:
    # The series branch (ω ≈ 0) must agree with both neighbours.
    crit = discretise(np.array([4.0]), np.array([4.0]), np.array([1.0]), DT).phi
    for D in (4.0 - 1e-5, 4.0 + 1e-5):
        other = discretise(np.array([4.0]), np.array([D]), np.array([1.0]), DT).phi
        assert np.max(np.abs(other - crit)) < 1e-6


def test_stable_for_every_admissible_gain() -> None:
    cfg = ControllerConfig()
    Ks = np.linspace(*cfg.k_bounds, 25)
    Ds = np.linspace(*cfg.d_bounds, 25)
    KK, DD = np.meshgrid(Ks, Ds)
    for M in (0.1, 1.0, 10.0):
        disc = discretise(KK.ravel(), DD.ravel(), np.full(KK.size, M), DT)
        radius = np.max(np.abs(np.linalg.eigvals(disc.phi)), axis=1)
        assert np.all(radius < 1.0), f"M={M}: spectral radius up to {radius.max()}"


def test_constant_reference_acceleration_gives_the_static_lag() -> None:
    # M ë + D ė + K e = M a  →  e → M a / K.
    K, D, M, a = 5.0, 3.0, 1.0, 0.2
    e = simulate(K, D, M, e0=0.0, de0=0.0, n=2000, a=a)
    assert e[-1] == pytest.approx(M * a / K, abs=1e-9)


def test_virtual_force_is_K_e_plus_D_de() -> None:
    F = virtual_force(np.array([3.0, 4, 5]), np.array([2.0, 1, 3]), np.array([0.01, -0.02, 0.0]), np.array([0.1, 0, -0.1]))
    np.testing.assert_allclose(F, [0.23, -0.08, -0.3])
