"""Two-stage retrieval: task label -> impedance entry -> gripper entry per arm (the paper's RAG step).

1. **Stage 1.** The label is embedded and searched in the impedance index; the entry with the best
   description wins. If its cosine similarity is below the floor
   (:data:`retrieval.defaults.OOD_FLOOR`), no task is chosen: the result is out of distribution and
   carries the conservative default gain set, flagged ``is_default``. A label ``"unknown"`` (what
   perception publishes when its question tree reaches no task) or an empty label gives the same
   default without searching.
2. **Stage 2.** For every arm of the entry that holds an object, the query is the arm's context
   (its ``gripper_context``, or else the entry's scenario description) concatenated with the
   label; it is searched in the gripper index and the best entry gives the open/close angles.
   For bimanual tasks each arm has its own context, hence its own gripper entry.

Everything here is a deterministic function of the label, the knowledge base and the embedder; no
I/O. See :mod:`retrieval.defaults` for how the controller must treat a default gain set.
"""

from __future__ import annotations

from typing import Final

import numpy as np

from retrieval.defaults import OOD_FLOOR, default_arms
from retrieval.embedder import Embedder
from retrieval.errors import RetrievalError
from retrieval.knowledge_base import KnowledgeBase
from retrieval.result import ArmResult, GripperMatch, RetrievalResult
from retrieval.schema import ArmGainSpec, ImpedanceEntry

__all__ = ["UNKNOWN_LABELS", "Retriever", "normalize_label", "retrieve", "stage2_query"]

UNKNOWN_LABELS: Final = frozenset({"", "unknown"})
N_CANDIDATES: Final = 3


def normalize_label(label: str) -> str:
    """Collapse whitespace; the label text is otherwise embedded as given."""
    return " ".join(label.split())


def stage2_query(context: str, label: str) -> str:
    """The stage-2 query: the scenario/arm context concatenated with the label."""
    return f"{context.strip()} {label}"


def _no_gripper() -> GripperMatch:
    return GripperMatch(
        gripper_id=None, score=None, open_rad=0.0, close_rad=0.0, effort_max_nm=0.0, category=None, query="", runner_up=None
    )


def _default(query: str, reason: str, kb: KnowledgeBase, *, floor: float, score: float, cands: tuple) -> RetrievalResult:  # type: ignore[type-arg]
    return RetrievalResult(
        query=query,
        task_id=None,
        scenario_id="",
        trajectory="",
        task_score=score,
        candidates=cands,
        out_of_distribution=True,
        is_default=True,
        reason=reason,
        ood_floor=floor,
        arms=default_arms(),
        database_version=kb.version,
    )


def retrieve(label: str, embedder: Embedder, kb: KnowledgeBase, *, ood_floor: float = OOD_FLOOR) -> RetrievalResult:
    """Run both stages for one task label.

    Args:
        label: task label text from perception (or typed by hand).
        embedder: the model that built ``kb`` (same identity).
        kb: databases and indices.
        ood_floor: stage-1 cosine similarity below which the label is out of distribution.

    Returns:
        The result; ``is_default`` and ``out_of_distribution`` are set when no task was chosen.
    """
    query = normalize_label(label)
    if query.lower() in UNKNOWN_LABELS:
        return _default(query, "label_unknown", kb, floor=ood_floor, score=-1.0, cands=())
    hits = kb.task_index.search(embedder.embed([query])[0], k_entries=N_CANDIDATES)
    cands = tuple((kb.impedance.entries[i].id, score) for i, score in hits)
    best_index, best_score = hits[0]
    if best_score < ood_floor:
        return _default(query, "below_floor", kb, floor=ood_floor, score=best_score, cands=cands)
    entry = kb.impedance.entries[best_index]
    return RetrievalResult(
        query=query,
        task_id=entry.id,
        scenario_id=entry.scenario_id,
        trajectory=entry.trajectory,
        task_score=best_score,
        candidates=cands,
        out_of_distribution=False,
        is_default=False,
        reason="matched",
        ood_floor=ood_floor,
        arms=_stage2(entry, query, embedder, kb),
        database_version=kb.version,
    )


def _stage2(entry: ImpedanceEntry, query: str, embedder: Embedder, kb: KnowledgeBase) -> tuple[ArmResult, ...]:
    wanted: list[ArmGainSpec] = [a for a in entry.arms if a.gripper == "retrieve"]
    texts = [stage2_query(a.gripper_context or entry.scenario, query) for a in wanted]
    matches: dict[int, GripperMatch] = {}
    vectors = embedder.embed(texts) if texts else np.zeros((0, kb.gripper_index.dim), dtype=np.float32)
    for spec, text, vector in zip(wanted, texts, vectors, strict=True):
        hits = kb.gripper_index.search(vector, k_entries=2)
        g = kb.gripper.entries[hits[0][0]]
        runner = (kb.gripper.entries[hits[1][0]].id, hits[1][1]) if len(hits) > 1 else None
        matches[int(spec.arm)] = GripperMatch(
            gripper_id=g.id,
            score=hits[0][1],
            open_rad=g.open_rad,
            close_rad=g.close_rad,
            effort_max_nm=g.effort_max_nm,
            category=g.category,
            query=text,
            runner_up=runner,
        )
    return tuple(ArmResult(arm=a.arm, K=a.K, D=a.D, gripper=matches.get(int(a.arm), _no_gripper())) for a in entry.arms)


class Retriever:
    """An embedder, a knowledge base and a floor, loaded once (the CLI and the process use this).

    Args:
        embedder: the model.
        kb: databases and indices built with ``embedder``.
        ood_floor: see :func:`retrieve`.
    """

    def __init__(self, embedder: Embedder, kb: KnowledgeBase, *, ood_floor: float = OOD_FLOOR) -> None:
        if embedder.identity != kb.embedder_identity:
            raise RetrievalError(f"knowledge base built with {kb.embedder_identity}, not {embedder.identity}")
        self.embedder = embedder
        self.kb = kb
        self.ood_floor = ood_floor

    def query(self, label: str) -> RetrievalResult:
        """:func:`retrieve` for ``label``."""
        return retrieve(label, self.embedder, self.kb, ood_floor=self.ood_floor)
