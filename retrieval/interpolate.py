"""Interpolated gains for an unseen task: a similarity-weighted blend of the nearest validated entries.

Used only when interpolation is enabled (off by default) and no task passed the stage-1 floor but
some came close (fused score >= the interpolation floor). Rules:

* only **validated** entries take part: the z components of K and D of every arm have provenance
  ``paper_table1`` or ``sim_validated`` (a project default is not evidence);
* weights are proportional to ``score - interp_floor`` over the entries above the interpolation
  floor (the closest counts most), at most :data:`MAX_SOURCES`, summing to 1;
* per arm, the blend is over the sources that use that arm; the result is clamped per component
  to ``[min, max]`` of that component over the whole database (never outside what was ever set);
* no gripper entry (the task is unknown): grippers stay open, flagged ``below_floor``.

Pure functions of the database and the scores.
"""

from __future__ import annotations

from typing import Final

import numpy as np

from lcm_types.joints import Arm
from retrieval.result import ArmResult, GripperMatch
from retrieval.schema import ImpedanceDatabase, ImpedanceEntry

__all__ = ["MAX_SOURCES", "VALIDATED", "blend", "database_ranges", "is_validated"]

MAX_SOURCES: Final = 3
VALIDATED: Final = frozenset({"paper_table1", "sim_validated"})


def is_validated(entry: ImpedanceEntry) -> bool:
    """Every arm's K_z and D_z come from the paper or a sim validation."""
    return all(a.provenance_K[2] in VALIDATED and a.provenance_D[2] in VALIDATED for a in entry.arms)


def database_ranges(db: ImpedanceDatabase) -> tuple[tuple[float, float], tuple[float, float]]:
    """``((K min, K max), (D min, D max))`` over every component of every arm of every entry."""
    ks = [k for e in db.entries for a in e.arms for k in a.K]
    ds = [d for e in db.entries for a in e.arms for d in a.D]
    return (min(ks), max(ks)), (min(ds), max(ds))


def _open(reason_query: str) -> GripperMatch:
    return GripperMatch(gripper_id=None, score=None, open_rad=0.0, close_rad=0.0, effort_max_nm=0.0, category=None,
                        query=reason_query, runner_up=None, below_floor=True)


def blend(db: ImpedanceDatabase, scores: list[tuple[int, float]], interp_floor: float, *,
          ranges: tuple[tuple[float, float], tuple[float, float]] | None = None,
          ) -> tuple[tuple[ArmResult, ...], tuple[tuple[str, float], ...]] | None:
    """Blend the validated entries whose score is at least ``interp_floor``.

    Args:
        db: the impedance database.
        scores: ``(entry index, fused stage-1 score)``, any order.
        interp_floor: lowest score that takes part.
        ranges: :func:`database_ranges` of ``db`` when already known (it is O(entries)).

    Returns:
        ``(arms, sources)`` or ``None`` when no validated entry is close enough.
    """
    close = sorted(((i, s) for i, s in scores if s >= interp_floor and is_validated(db.entries[i])), key=lambda t: -t[1])
    close = close[:MAX_SOURCES]
    if not close:
        return None
    raw = np.array([s - interp_floor for _, s in close]) + 1e-6
    weights = raw / raw.sum()
    (k_lo, k_hi), (d_lo, d_hi) = database_ranges(db) if ranges is None else ranges
    arms: list[ArmResult] = []
    for arm in Arm:
        users = [(db.entries[i], w) for (i, _), w in zip(close, weights, strict=True)
                 if any(a.arm == arm for a in db.entries[i].arms)]
        if not users:
            continue
        total = sum(w for _, w in users)
        K = sum(np.asarray(next(a for a in e.arms if a.arm == arm).K) * w for e, w in users) / total
        D = sum(np.asarray(next(a for a in e.arms if a.arm == arm).D) * w for e, w in users) / total
        K = np.clip(K, k_lo, k_hi)
        D = np.clip(D, d_lo, d_hi)
        arms.append(ArmResult(arm=arm, K=(float(K[0]), float(K[1]), float(K[2])),
                              D=(float(D[0]), float(D[1]), float(D[2])), gripper=_open("")))
    sources = tuple((db.entries[i].id, float(w)) for (i, _), w in zip(close, weights, strict=True))
    return tuple(arms), sources
