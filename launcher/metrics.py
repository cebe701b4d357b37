"""Per-episode figures from the controller's telemetry and the simulator's ground truth.

Pure functions over recorded samples, shared by ``make demo`` (its summary) and ``make eval``
(the reproduced Table 1). The z axis is the world vertical (the paper's normal direction).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lcm_types.joints import Arm

__all__ = ["CONTACT_THRESHOLD_N", "ArmMetrics", "EpisodeRecorder", "arm_metrics", "pearson"]

CONTACT_THRESHOLD_N = 1.0  # [N] a tick is a contact tick when the true external force on the hand is above this


@dataclass(frozen=True)
class ArmMetrics:
    """The paper's Table 1 columns for one arm, plus what only simulation measures.

    Attributes:
        K_z: [virtual N/m] stiffness in z applied at the end of the task.
        D_z: [virtual N s/m] damping in z.
        mean_abs_e_z_m: [m] mean |e_z| over the task's ticks.
        max_abs_e_z_m: [m] max |e_z|.
        max_abs_F_virt_z: [virtual N] max |F_virt,z| (paper: "arb." units).
        max_contact_force_N: [N] peak over the task of |net external force on the hand and what it
            holds| (``sim_ground_truth_t.hand_external_force``: every contact force from another
            entity plus the held object's weight; the grip's internal squeeze cancels), averaged over
            the control period that ended at the state (:meth:`sim_bridge.sim.G1Sim.advance`) (sim only).
        f_virt_contact_corr: Pearson correlation of |F_virt| (``arm_status_t.F_virt``: the impedance
            model's spring-damper force K e_c + D ė_c) and that force's magnitude over the task (nan
            when either is constant).
        f_virt_meas_contact_corr: the same for K e + D ė on the **measured** tracking error (the
            published e, ė: F_virt's definition before it became the model's), for comparison.
        f_ext_contact_corr: Pearson correlation of |F_ext| (the controller's estimate) and the same
            ground truth magnitude over the task (nan when either is constant).
        f_ext_rms_error_N: [N] RMS of |F_ext − F_true| (vector error) over the contact ticks (true
            magnitude > CONTACT_THRESHOLD_N); nan without contact ticks.
        contact_ticks: number of contact ticks.
        force_limited_ticks: ticks on which the controller reported the arm over its force limit
            (``arm_status_t.force_limited``: it backed off).
        ticks: number of samples.
    """

    K_z: float
    D_z: float
    mean_abs_e_z_m: float
    max_abs_e_z_m: float
    max_abs_F_virt_z: float
    max_contact_force_N: float
    f_virt_contact_corr: float
    ticks: int
    f_ext_contact_corr: float = float("nan")
    f_ext_rms_error_N: float = float("nan")
    contact_ticks: int = 0
    force_limited_ticks: int = 0
    f_virt_meas_contact_corr: float = float("nan")


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two equal-length series; nan if either has no variance."""
    if len(a) < 2 or np.std(a) == 0 or np.std(b) == 0:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


@dataclass
class EpisodeRecorder:
    """Samples of one arm's telemetry while a task runs (appended once per controller tick)."""

    e: list[list[float]] = field(default_factory=list)  # [m]
    de: list[list[float]] = field(default_factory=list)  # [m/s]
    F_virt: list[list[float]] = field(default_factory=list)  # [virtual N]
    K: list[list[float]] = field(default_factory=list)
    D: list[list[float]] = field(default_factory=list)
    contact_force: list[float] = field(default_factory=list)  # [N], aligned with e (0 when unknown)
    x_ref: list[list[float]] = field(default_factory=list)  # [m]
    x: list[list[float]] = field(default_factory=list)  # [m]
    F_ext: list[list[float]] = field(default_factory=list)  # [N] estimate (arm_status_t.F_ext)
    F_true: list[list[float]] = field(default_factory=list)  # [N] ground truth vector (zeros when unknown)
    force_limited: list[bool] = field(default_factory=list)
    gt_known: list[bool] = field(default_factory=list)  # the tick's ground truth arrived (its force figures count)

    def add(self, arm_status: object, contact_force_n: float, external_force: list[float] | None = None, *,
            known: bool = True) -> None:
        """Append one tick of an ``arm_status_t``, the hand's true external force magnitude [N] and,
        when known, its vector [N] (world); ``known`` False: this tick's ground truth never arrived
        (its force figures are left out)."""
        s = arm_status
        self.e.append(list(s.e))  # type: ignore[attr-defined]
        self.de.append(list(getattr(s, "de", (0.0, 0.0, 0.0))))
        self.F_virt.append(list(s.F_virt))  # type: ignore[attr-defined]
        self.K.append(list(s.K))  # type: ignore[attr-defined]
        self.D.append(list(s.D))  # type: ignore[attr-defined]
        self.x_ref.append(list(s.x_ref))  # type: ignore[attr-defined]
        self.x.append(list(s.x))  # type: ignore[attr-defined]
        self.contact_force.append(float(contact_force_n))
        self.F_ext.append(list(getattr(s, "F_ext", (0.0, 0.0, 0.0))))
        self.F_true.append(list(external_force) if external_force is not None else [0.0, 0.0, 0.0])
        self.force_limited.append(bool(getattr(s, "force_limited", False)))
        self.gt_known.append(bool(known))


def arm_metrics(rec: EpisodeRecorder) -> ArmMetrics:
    """Reduce one arm's samples to :class:`ArmMetrics`. Raises ValueError on no samples."""
    if not rec.e:
        raise ValueError("no samples recorded for this arm")
    e = np.asarray(rec.e)
    f = np.asarray(rec.F_virt)
    # Force figures over the ticks whose ground truth arrived (over UDP a lost sim_ground_truth_t
    # would otherwise read as 0 N); the e figures over every tick.
    known = np.asarray(rec.gt_known, dtype=bool) if len(rec.gt_known) == len(rec.e) else np.ones(len(rec.e), bool)
    contact = np.asarray(rec.contact_force)[known]
    f_ext, f_true, f_known = np.asarray(rec.F_ext)[known], np.asarray(rec.F_true)[known], f[known]
    # K e + D ė on the measured error (per tick's gains), for the comparison column.
    de = np.asarray(rec.de) if len(rec.de) == len(rec.e) else np.zeros_like(e)
    f_meas = (np.asarray(rec.K) * e + np.asarray(rec.D) * de)[known]
    in_contact = contact > CONTACT_THRESHOLD_N
    err = np.linalg.norm(f_ext[in_contact] - f_true[in_contact], axis=1)
    return ArmMetrics(
        K_z=float(rec.K[-1][2]),
        D_z=float(rec.D[-1][2]),
        mean_abs_e_z_m=float(np.mean(np.abs(e[:, 2]))),
        max_abs_e_z_m=float(np.max(np.abs(e[:, 2]))),
        max_abs_F_virt_z=float(np.max(np.abs(f[:, 2]))),
        max_contact_force_N=float(np.max(contact)) if len(contact) else 0.0,
        f_virt_contact_corr=pearson(np.linalg.norm(f_known, axis=1), contact),
        ticks=len(e),
        f_ext_contact_corr=pearson(np.linalg.norm(f_ext, axis=1), contact),
        f_ext_rms_error_N=float(np.sqrt(np.mean(err ** 2))) if err.size else float("nan"),
        contact_ticks=int(in_contact.sum()),
        force_limited_ticks=int(sum(rec.force_limited)),
        f_virt_meas_contact_corr=pearson(np.linalg.norm(f_meas, axis=1), contact),
    )


ARM_NAMES = {Arm.LEFT: "left", Arm.RIGHT: "right"}
