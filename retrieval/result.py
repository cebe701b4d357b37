"""Immutable results of one label -> gain-set retrieval, and their JSON form (``query --json``)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from lcm_types.joints import Arm

__all__ = ["ArmResult", "GripperMatch", "RetrievalReason", "RetrievalResult", "arm_name"]


def arm_name(arm: Arm) -> str:
    """``"left"`` / ``"right"``: the key used in the databases and in JSON output."""
    return arm.name.lower()


class RetrievalReason(StrEnum):
    """Why retrieval returned what it did (``RetrievalResult.reason``; ``query --json``'s ``reason`` is its value)."""

    MATCHED = "matched"  # a task passed the floor
    BELOW_FLOOR = "below_floor"  # no task's action score reached the floor: the flagged default
    OFF_DOMAIN = "off_domain"  # not a manipulation request (retrieval.lexicon.OFF_DOMAIN_WORDS): the default
    INTERPOLATED = "interpolated"  # no task passed; gains blended from the nearest validated entries
    LABEL_UNKNOWN = "label_unknown"  # perception published "unknown": the default

    def __repr__(self) -> str:
        return repr(self.value)


@dataclass(frozen=True, slots=True)
class GripperMatch:
    """Stage-2 outcome for one arm.

    Attributes:
        gripper_id: gripper database id; ``None`` when the arm holds nothing (or on the default).
        score: cosine similarity of the match, [-1, 1]; ``None`` when not retrieved.
        open_rad: open target [rad].
        close_rad: close target [rad] (equal to ``open_rad`` when nothing is held: stay open).
        effort_max_nm: gripper effort limit [N m] of the entry; 0 when nothing is held (the
            controller then uses its configured default).
        category: object category; ``None`` when nothing is held.
        query: the stage-2 query text (scenario context + label); ``""`` when not retrieved.
        runner_up: ``(gripper_id, score)`` of the second-best entry, or ``None``.
        below_floor: stage 2 ran but no entry reached the gripper floor: no gripper entry, the
            gripper stays open and the controller refuses grasp tasks for this arm.
    """

    gripper_id: str | None
    score: float | None
    open_rad: float
    close_rad: float
    effort_max_nm: float
    category: str | None
    query: str
    runner_up: tuple[str, float] | None
    below_floor: bool = False


@dataclass(frozen=True, slots=True)
class ArmResult:
    """Gains and gripper of one arm.

    Attributes:
        arm: which arm.
        K: stiffness (x, y, z) [virtual N/m].
        D: damping (x, y, z) [virtual N s/m].
        gripper: the stage-2 result.
        F_max_N: [N] force limit of the hand (database entry or its category default); 0 = the
            controller's default (defaults, interpolated sets).
        K_rot, D_rot: rotational gains (virtual units) or ``None`` (fixed orientation).
    """

    arm: Arm
    K: tuple[float, float, float]
    D: tuple[float, float, float]
    gripper: GripperMatch
    F_max_N: float = 0.0
    K_rot: tuple[float, float, float] | None = None
    D_rot: tuple[float, float, float] | None = None


@dataclass(frozen=True, slots=True)
class RetrievalResult:
    """What one label retrieves.

    Attributes:
        query: the normalized label (stage-1 query).
        task_id: impedance entry id; ``None`` when out of distribution or the label is unknown.
        scenario_id: scenario id of that entry; ``""`` when none.
        trajectory: trajectory the task runs; ``""`` when none.
        task_score: cosine similarity of the best stage-1 entry, [-1, 1]; -1 when nothing was searched.
        candidates: the best stage-1 entries ``(task_id, score)``, best first (also when OOD).
        out_of_distribution: no task matched at or above ``ood_floor`` (or the label is "unknown").
        is_default: the gains are the conservative default (:mod:`retrieval.defaults`).
        reason: a :class:`RetrievalReason` (``matched``, ``below_floor``, ``off_domain``: a request
            that is not manipulation, media, messaging, scheduling..., :data:`retrieval.lexicon.OFF_DOMAIN_WORDS`,
            ``interpolated`` or ``label_unknown``).
        ood_floor: the similarity floor used.
        arms: per-arm gains, arm order (left before right).
        database_version: version + content hashes of the databases.
        interpolated: the gains are blended from the nearest validated entries (no entry passed the
            floor; only with interpolation enabled); ``is_default`` is false then, and
            ``out_of_distribution`` stays true so a controller that does not know the flag refuses it.
        sources: ``(task_id, weight)`` of the blended entries (weights sum to 1); empty otherwise.
        k_range: [virtual N/m] ``(min, max)`` over every database K component: the clamp of a blend.
        d_range: [virtual N s/m] ``(min, max)`` over every database D component.
        gripper_floor: the stage-2 floor used.
        action_score: best per-task action evidence (dense + lexical, no object term): what the
            out-of-distribution floor is compared with (-1 when nothing was searched).
    """

    query: str
    task_id: str | None
    scenario_id: str
    trajectory: str
    task_score: float
    candidates: tuple[tuple[str, float], ...]
    out_of_distribution: bool
    is_default: bool
    reason: RetrievalReason
    ood_floor: float
    arms: tuple[ArmResult, ...]
    database_version: str
    interpolated: bool = False
    sources: tuple[tuple[str, float], ...] = ()
    k_range: tuple[float, float] = (0.0, 0.0)
    d_range: tuple[float, float] = (0.0, 0.0)
    gripper_floor: float = 0.0
    action_score: float = -1.0

    def arm(self, arm: Arm) -> ArmResult | None:
        """The result of ``arm``, or ``None`` if this task does not use it."""
        return next((a for a in self.arms if a.arm == arm), None)

    def to_json(self) -> dict[str, Any]:
        """The ``query --json`` object: ``task_id``, ``task_score``, ``gripper`` (per arm: ``id``,
        ``score``, ``open_rad``, ``close_rad``, ``category``), ``out_of_distribution``, per-arm ``K``
        and ``D``, plus ``is_default``, ``reason``, ``ood_floor``, ``scenario_id``, ``trajectory``,
        ``candidates``, ``database_version`` and ``query``.
        """
        return {
            "query": self.query,
            "task_id": self.task_id,
            "task_score": self.task_score,
            "out_of_distribution": self.out_of_distribution,
            "is_default": self.is_default,
            "reason": self.reason,
            "ood_floor": self.ood_floor,
            "scenario_id": self.scenario_id,
            "trajectory": self.trajectory,
            "candidates": [{"task_id": t, "score": s} for t, s in self.candidates],
            "gripper": {
                arm_name(a.arm): {
                    "id": a.gripper.gripper_id,
                    "score": a.gripper.score,
                    "open_rad": a.gripper.open_rad,
                    "close_rad": a.gripper.close_rad,
                    "effort_max_nm": a.gripper.effort_max_nm,
                    "category": a.gripper.category,
                    "below_floor": a.gripper.below_floor,
                }
                for a in self.arms
            },
            "K": {arm_name(a.arm): list(a.K) for a in self.arms},
            "D": {arm_name(a.arm): list(a.D) for a in self.arms},
            "database_version": self.database_version,
            "interpolated": self.interpolated,
            "sources": [{"task_id": t, "weight": w} for t, w in self.sources],
            "gripper_floor": self.gripper_floor,
            "action_score": self.action_score,
        }
