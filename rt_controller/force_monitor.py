"""The external force on each hand, per tick, and the force limit that acts on it.

Every tick with a valid state the momentum observer (:mod:`rt_controller.wrench`) turns ``tau_est``
into F_ext per hand (world frame, published as ``arm_status_t.F_ext``). During a task, F = F_ext −
F_ext at the task start (the tare: a held object's weight and the estimator's bias at rest) is
checked against the arm's force limit (:func:`rt_controller.force_feedback.force_limit_step`: over the
limit the command backs off along F) and, after a dead band, is the force that drives the impedance
model in ``impedance_mode = "force"``. Over the limit for ``force_hold_s`` without a break →
:meth:`ForceMonitor.persistent_arm` names the arm, and the controller holds.
"""

from __future__ import annotations

import math

import numpy as np

from lcm_types.joints import Arm
from rt_controller.config import ControllerConfig
from rt_controller.force_feedback import LIMIT_RELEASE_FRACTION
from rt_controller.gain_validation import GainSet
from rt_controller.kernels import force_limit_tick
from rt_controller.model import ArmModel
from rt_controller.wrench import ObserverState, WrenchEstimator

__all__ = ["ForceMonitor"]


class ForceMonitor:
    """Force estimate, tare, limit and back-off of both hands (arrays of shape (2, ...), row = Arm).

    Args:
        cfg: configuration (estimator, dead band, limits, back-off speed, hold time).
        model: the arm model the estimator uses.
    """

    def __init__(self, cfg: ControllerConfig, model: ArmModel) -> None:
        self.cfg = cfg
        self.dt = cfg.dt_nominal
        self.wrench = WrenchEstimator(model, dt=self.dt, tau_s=cfg.wrench_tau_s, damping=cfg.wrench_damping,
                                      friction_nm=cfg.wrench_friction_nm, friction_v_s=cfg.wrench_friction_v_s,
                                      band_nm=cfg.wrench_band_nm, band_stick=cfg.wrench_band_stick)
        self._observer: ObserverState | None = None  # None: latch on the next state
        self._drive: np.ndarray | None = None  # [N] (2, 3) this tick's tared force, dead band removed (None: no task)
        self._persistent: tuple[np.ndarray, int | None] | None = None  # (the tick counts, the arm they name)
        self.F_ext = np.zeros((2, 3))  # [N] estimate at the current tick, world frame
        self.tau_ext: np.ndarray | None = None  # [N m] friction-corrected joint residual of the last estimate
        self.F_tare = np.zeros((2, 3))  # [N] F_ext at the task start
        self.F_max = np.full(2, float(cfg.force_max_default_n))  # [N] limit per arm of the running task
        self.offset = np.zeros((2, 3))  # [m] back-off of x_cmd along F while over the limit
        self.limited = np.zeros(2, dtype=bool)
        self.limited_ticks = np.zeros(2, dtype=np.int64)  # consecutive ticks over the limit
        self.limit_count = 0  # ticks any arm spent over its limit since start
        self._hold_ticks = max(1, math.ceil(cfg.force_hold_s / self.dt - 1e-9))
        # Shared by every idle tick (no drive, nothing limited): read-only, replaced, never written.
        self._zeros23, self._false2, self._zero_ticks = np.zeros((2, 3)), np.zeros(2, dtype=bool), np.zeros(2, np.int64)
        for a in (self._zeros23, self._false2, self._zero_ticks):
            a.flags.writeable = False

    def reset(self) -> None:
        """Seeding: no back-off; the observer latches again on the next state."""
        self.offset = np.zeros((2, 3))
        self._observer = None

    def start_task(self, active: GainSet | None) -> None:
        """Tare on the current estimate and take the force limits of the gain set in force."""
        if active is not None:
            for arm in Arm:
                entry = active.arms.get(arm)
                self.F_max[arm] = entry.F_max if entry is not None and entry.F_max > 0.0 \
                    else self.cfg.force_max_default_n
        self.F_tare = self.F_ext.copy()
        self.offset = np.zeros((2, 3))
        self.limited_ticks = np.zeros(2, dtype=np.int64)

    def retare(self, *, keep_in_contact: bool = False) -> None:
        """Tare again on the current estimate; the limits and any back-off stay.

        At a segment that ends at rest in free space just before a contact (``Segment.tare``) the
        estimate is taken as zero. At the end of a connecting move (``keep_in_contact``: at rest at the
        task anchor, where a START from there would have tared, but the move may have brushed an
        object) an arm whose estimate is more than twice the dead band from its tare is in contact,
        not biased: it keeps its tare (the contact's force taken for zero would drive the model off by
        as much once it ends).
        """
        if not keep_in_contact:
            self.F_tare = self.F_ext.copy()
            return
        keep = np.linalg.norm(self.F_ext - self.F_tare, axis=1) > 2.0 * self.cfg.force_deadband_n
        self.F_tare = np.where(keep[:, None], self.F_tare, self.F_ext)

    def update(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, jac: np.ndarray, *, task_running: bool) -> None:
        """Update F_ext from the measured state; advance the force limit (during a task).

        Args:
            q, dq, tau: [rad], [rad/s], [N m] measured now, shape (14,).
            jac: world-aligned Jacobians at ``q``, shape (2, 6, 7).
            task_running: the limit and the drive act only during a task.
        """
        finite = math.isfinite(float(np.add.reduce(tau))) or bool(np.isfinite(tau).all())  # a finite sum: all finite
        if self._observer is None or not finite:
            self._observer = self.wrench.start(q, dq, np.nan_to_num(tau)) if finite else None
            self.F_ext = np.zeros((2, 3))
        else:
            self._observer, est = self.wrench.update(self._observer, q, dq, tau, jac)
            self.F_ext, self.tau_ext = est.F_ext, est.tau_ext
        if not task_running:
            self.limited, self.limited_ticks = self._false2, self._zero_ticks
            self._drive = None
            return
        # F = F_ext − F_tare, force_limit_step, the tick counts and the drive's dead band, in one compiled
        # call (the same arithmetic: force_feedback's functions stay the definitions, tested bit-identical).
        F, offset, drive = np.empty((2, 3)), np.empty((2, 3)), np.empty((2, 3))
        limited, ticks = np.empty(2, dtype=np.bool_), np.empty(2, dtype=np.int64)
        persistent, any_limited = force_limit_tick(
            self.F_ext, self.F_tare, self.F_max, self.offset, self.limited_ticks,
            float(self.cfg.force_backoff_speed * self.dt), LIMIT_RELEASE_FRACTION, float(self.cfg.force_deadband_n),
            self._hold_ticks, F, offset, limited, ticks, drive)
        drive.flags.writeable = False
        self._drive, self.offset, self.limited, self.limited_ticks = drive, offset, limited, ticks
        self._persistent = (ticks, None if persistent < 0 else int(persistent))
        self.limit_count += int(any_limited)

    def drive(self) -> np.ndarray:
        """[N] (2, 3) the force that drives the model this tick: tared, dead band removed; zero when no
        task runs (read-only)."""
        if self._drive is None:
            return self._zeros23
        return self._drive

    def persistent_arm(self) -> int | None:
        """The arm over its limit for ``force_hold_s`` without a break (``None`` when none is)."""
        ticks = self.limited_ticks
        known = self._persistent
        if known is not None and known[0] is ticks:  # counted by this tick's update
            return known[1]
        if int(ticks.max()) >= self._hold_ticks:
            return int(np.argmax(ticks))
        return None
