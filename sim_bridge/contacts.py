"""Contact aggregation for the ground truth: per-geom contacts -> one entry per pair of named entities.

Entities are what the evaluation cares about: ``left_hand`` / ``right_hand`` (wrist-yaw link and
its jaws), ``robot`` (the rest of the G1), each scene object by name, ``table``, ``floor``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["AggregatedContact", "ContactRecord", "aggregate_contacts", "entity_rank", "max_normal_force_on"]


@dataclass(frozen=True)
class ContactRecord:
    """One MuJoCo contact, already resolved to entities.

    Attributes:
        entity_a, entity_b: entity names of the two sides.
        body_a, body_b: MuJoCo body ids of the two sides.
        force_on_a: [N] contact force on side a from side b, world frame, shape (3,).
        normal_force: [N] normal component (>= 0).
        position: [m] contact point, world frame, shape (3,).
    """

    entity_a: str
    entity_b: str
    body_a: int
    body_b: int
    force_on_a: np.ndarray
    normal_force: float
    position: np.ndarray


@dataclass(frozen=True)
class AggregatedContact:
    """All contacts between two entities: total force on ``body_a`` [N, world], summed normal force [N],
    mean contact point [m, world]."""

    body_a: str
    body_b: str
    force: np.ndarray
    normal_force: float
    position: np.ndarray


def entity_rank(name: str) -> tuple[int, str]:
    """Ordering key that puts hands first, then the robot, objects, the table and the floor."""
    if name.endswith("_hand"):
        return (0, name)
    order = {"robot": 1, "table": 3, "floor": 4}
    return (order.get(name, 2), name)


def aggregate_contacts(records: Iterable[ContactRecord]) -> list[AggregatedContact]:
    """Sum ``records`` per unordered entity pair; ``body_a`` is the one with the lower :func:`entity_rank`.

    Contacts within one entity (e.g. two links of the robot) are dropped. The result is sorted by
    (rank of a, rank of b), so it is deterministic.
    """
    acc: dict[tuple[str, str], list[np.ndarray | float | int]] = {}
    for r in records:
        if r.entity_a == r.entity_b:
            continue
        if entity_rank(r.entity_a) <= entity_rank(r.entity_b):
            a, b, f = r.entity_a, r.entity_b, np.asarray(r.force_on_a, dtype=float)
        else:
            a, b, f = r.entity_b, r.entity_a, -np.asarray(r.force_on_a, dtype=float)
        slot = acc.setdefault((a, b), [np.zeros(3), 0.0, np.zeros(3), 0])
        slot[0] = slot[0] + f
        slot[1] = float(slot[1]) + float(r.normal_force)
        slot[2] = slot[2] + np.asarray(r.position, dtype=float)
        slot[3] = int(slot[3]) + 1
    out = [AggregatedContact(a, b, np.asarray(s[0]), float(s[1]), np.asarray(s[2]) / int(s[3])) for (a, b), s in acc.items()]
    out.sort(key=lambda c: (entity_rank(c.body_a), entity_rank(c.body_b)))
    return out


def max_normal_force_on(records: Iterable[ContactRecord], body: int) -> float:
    """[N] The largest summed normal force that any single other body exerts on MuJoCo body ``body``.

    This is the squeeze measure used for the egg: two jaws squeezing the egg each count on their
    own (their vector sum would cancel).
    """
    per_body: dict[int, float] = {}
    for r in records:
        if r.body_a == body and r.body_b != body:
            per_body[r.body_b] = per_body.get(r.body_b, 0.0) + r.normal_force
        elif r.body_b == body and r.body_a != body:
            per_body[r.body_a] = per_body.get(r.body_a, 0.0) + r.normal_force
    return max(per_body.values(), default=0.0)
