"""The impedance model's state: the compliant hand target x_cmd = x_ref − e_c, both arms.

Holds the model error e_c = x_ref − x_cmd and its rate (shape (2, 3) each, row = Arm), forms the
compliant target inside the workspace box (no wind-up: when the box clips, the model rests on the
box face), keeps x_cmd continuous when the reference switches (:meth:`Compliance.rebase`), and
advances the model one tick with the exact ZOH update of :mod:`rt_controller.impedance` (the
arithmetic of :func:`~rt_controller.impedance.impedance_step`, on the (2, 3) arrays; the
discretisation compiled, recomputed when the gains change).
"""

from __future__ import annotations

import numpy as np

from rt_controller.config import ControllerConfig
from rt_controller.force_feedback import model_input
from rt_controller.kernels import zoh_coefficients
from rt_controller.safety import clip_workspace

__all__ = ["Compliance"]


class Compliance:
    """Model error (e_c, ė_c) of both arms and the compliant target built from it.

    Args:
        cfg: configuration (mass, tick, workspace box, impedance mode, force scale).
    """

    def __init__(self, cfg: ControllerConfig) -> None:
        self.cfg = cfg
        self.force_driven = cfg.impedance_mode == "force"  # the estimated force is an input of the model
        self.dt = float(cfg.dt_nominal)
        self.M = np.asarray(cfg.mass, dtype=np.float64)
        self.ws_lo = np.asarray(cfg.workspace_lo)
        self.ws_hi = np.asarray(cfg.workspace_hi)
        self.e = np.zeros((2, 3))  # impedance model error e_c = x_ref - x_cmd [m], at the current tick
        self.de = np.zeros((2, 3))  # [m/s]
        # the gains of the last discretisation and its coefficients
        self._coeff_last: tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]] | None = None

    def reset(self) -> None:
        """At rest on the reference (seeding)."""
        self.e, self.de = np.zeros((2, 3)), np.zeros((2, 3))

    def target(self, x_ref: np.ndarray, v_ref: np.ndarray, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """x_cmd = x_ref − e_c + offset, clipped into the workspace box.

        Args:
            x_ref: [m] reference, shape (2, 3).
            v_ref: [m/s] reference velocity, shape (2, 3).
            offset: [m] the force limit's back-off, shape (2, 3).

        Returns:
            (x_cmd (2, 3), clipped mask (2, 3)).
        """
        x_cmd, clipped = clip_workspace(x_ref - self.e + offset, self.ws_lo, self.ws_hi)
        if np.logical_or.reduce(clipped, axis=None):  # no wind-up: the model rests on the box face
            self.e = x_ref - x_cmd + offset
            self.de = np.where(clipped, v_ref, self.de)
        return x_cmd, clipped

    def rebase(self, x_old: np.ndarray, v_old: np.ndarray, x_new: np.ndarray, v_new: np.ndarray) -> None:
        """Switch the reference while keeping x_cmd and its velocity continuous."""
        x_cmd, v_cmd = x_old - self.e, v_old - self.de
        self.e, self.de = x_new - x_cmd, v_new - v_cmd

    def advance(self, a_ref: np.ndarray, F_drive: np.ndarray | None, K: np.ndarray, D: np.ndarray) -> None:
        """Advance to the next tick: exact ZOH of w ẍ_ref − F / (s M) held over the tick (``a_ref`` alone
        in ``impedance_mode = "paper"``, where ``F_drive`` may be ``None``)."""
        if self.force_driven:
            if F_drive is None:  # pragma: no cover - the controller passes it in force mode
                raise ValueError("force mode needs the driving force")
            a_in = model_input(a_ref, F_drive, self.M, self.cfg.force_scale, self.cfg.force_ref_weight)
        else:
            a_in = a_ref
        p00, p01, p10, p11, g0, g1 = self._coefficients(K, D)
        e, de = self.e, self.de
        # impedance_step's arithmetic, term for term, on the (2, 3) arrays (no ravel / state objects).
        self.e, self.de = p00 * e + p01 * de + g0 * a_in, p10 * e + p11 * de + g1 * a_in

    def _coefficients(self, K: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, ...]:
        """Φ and Γ of the gains in force as six (2, 3) arrays (Φ00, Φ01, Φ10, Φ11, Γ0, Γ1).

        The same (read-only) gain arrays as last tick are constant gains: the same coefficients. Any
        other gains (a transition replaces the arrays every tick) are discretised again, compiled
        (:func:`rt_controller.kernels.zoh_coefficients`, bit-identical to :func:`~rt_controller.impedance.discretise`).
        """
        last = self._coeff_last
        if last is not None and last[0] is K and last[1] is D and not (K.flags.writeable or D.flags.writeable):
            return last[2]
        coeffs = tuple(np.empty((2, 3)) for _ in range(6))
        zoh_coefficients(K, D, self.M, self.dt, *coeffs)
        self._coeff_last = (K, D, coeffs)
        return coeffs
