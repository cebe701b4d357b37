"""Two-stage retrieval: task label -> impedance entry -> gripper entry per arm (the paper's RAG step).

0. **Distractors out.** Clauses that name an object the robot must not act on ("next to the cup",
   "not the banana", "leave the sponge alone") are cut from the label first
   (:func:`retrieval.text.strip_distractors`).
1. **Stage 1.** Every task entry gets a fused score (:mod:`retrieval.scoring`): the best cosine of
   the label against its descriptions (MiniLM + FAISS), plus its action aliases found in the label
   (lexical), plus the object structure (the category of a named object against the categories
   the entry's arms hold), plus the action class (:mod:`retrieval.lexicon`: general verb lexicons;
   the request's class is that of its first action phrase). Out of distribution: a request with an
   off-domain word (:data:`retrieval.lexicon.OFF_DOMAIN_WORDS`, reason ``off_domain``), or one
   whose action evidence is below the floor (:data:`retrieval.defaults.OOD_FLOOR`), lowered by
   :data:`retrieval.defaults.STRUCTURE_MARGIN` when it has both an action class and a known
   object (or a surface, for surface/press/two-hand requests). Then no task is chosen: the result
   is out of distribution and carries the conservative default gain set,
   flagged ``is_default`` - or, with interpolation enabled and validated entries close enough, a
   blend of them flagged ``interpolated`` (:mod:`retrieval.interpolate`). A label ``"unknown"`` or
   an empty label gives the default without searching.
2. **Stage 2.** For every arm of the entry that holds an object, the query is the arm's context
   (its ``gripper_context``, or else the entry's scenario) concatenated with the label; gripper
   entries of the categories the arm can hold are scored (dense + the object's names, materials
   and categories found in the label) and the best one gives the angles and the effort limit.
   Below the gripper floor (:data:`retrieval.defaults.GRIPPER_FLOOR`) the arm gets **no** gripper
   entry: the gripper stays open, the arm is flagged ``below_floor`` and the controller refuses
   grasp tasks for it.

Everything here is a deterministic function of the label, the knowledge base and the embedder; no
I/O. See :mod:`retrieval.defaults` for how the controller must treat a default gain set.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Final

import numpy as np
import numpy.typing as npt

from retrieval.candidates import INITIAL_ROWS, stage1_candidates
from retrieval.defaults import GRIPPER_FLOOR, INTERP_FLOOR, OOD_FLOOR, STRUCTURE_MARGIN, default_arms
from retrieval.embedder import Embedder
from retrieval.errors import RetrievalError
from retrieval.interpolate import blend
from retrieval.knowledge_base import KnowledgeBase
from retrieval.lexicon import (
    OFF_DOMAIN_WEAK_WORDS,
    OFF_DOMAIN_WORDS,
    SURFACE_CLASSES,
    SURFACE_WORDS,
    action_class,
    has_any,
    lexical_text,
)
from retrieval.result import ArmResult, GripperMatch, RetrievalReason, RetrievalResult
from retrieval.schema import ArmGainSpec, ImpedanceEntry
from retrieval.scoring import ScoringParams, stage2_scores
from retrieval.text import mask_words, strip_distractors

__all__ = ["UNKNOWN_LABELS", "RetrievalOptions", "Retriever", "normalize_label", "retrieve", "stage2_query"]

UNKNOWN_LABELS: Final = frozenset({"", "unknown"})
N_CANDIDATES: Final = 3


def normalize_label(label: str) -> str:
    """Collapse whitespace; the label text is otherwise embedded as given."""
    return " ".join(label.split())


def stage2_query(context: str, label: str) -> str:
    """The stage-2 query: the scenario/arm context concatenated with the label."""
    return f"{context.strip()} {label}"


@dataclass(frozen=True, kw_only=True)
class RetrievalOptions:
    """Floors, fusion weights and the interpolation switch.

    Attributes:
        ood_floor: fused stage-1 score below which the label is out of distribution.
        gripper_floor: fused stage-2 score below which an arm gets no gripper entry.
        interpolate: blend validated entries when no task passes ``ood_floor`` (off by default).
        interp_floor: lowest fused stage-1 score that takes part in a blend.
        structure_margin: how much lower the floor is for a structured request (an action class
            and a known object or a surface, :mod:`retrieval.lexicon`).
        scoring: the fusion weights.
        candidate_rows: rows of the dense search fetched per query vector at first, to find the
            stage-1 candidates (:mod:`retrieval.candidates`; the result does not depend on it);
            ``None`` fuses every entry (the reference the candidate set is tested against).
    """

    ood_floor: float = OOD_FLOOR
    gripper_floor: float = GRIPPER_FLOOR
    interpolate: bool = False
    interp_floor: float = INTERP_FLOOR
    structure_margin: float = STRUCTURE_MARGIN
    scoring: ScoringParams = field(default_factory=ScoringParams)
    candidate_rows: int | None = INITIAL_ROWS


def _no_gripper(*, below_floor: bool = False, query: str = "", score: float | None = None,
                runner_up: tuple[str, float] | None = None) -> GripperMatch:
    return GripperMatch(
        gripper_id=None, score=score, open_rad=0.0, close_rad=0.0, effort_max_nm=0.0, category=None, query=query,
        runner_up=runner_up, below_floor=below_floor,
    )


def _default(query: str, reason: RetrievalReason, kb: KnowledgeBase, opts: RetrievalOptions, *, score: float, cands: tuple,  # type: ignore[type-arg]
             arms: tuple[ArmResult, ...] | None = None, sources: tuple[tuple[str, float], ...] = ()) -> RetrievalResult:
    """The flagged result when no task is chosen: the default gains, or a blend (``arms`` given)."""
    k_range, d_range = kb.gain_ranges
    return RetrievalResult(
        query=query,
        task_id=None,
        scenario_id="",
        trajectory="",
        task_score=score,
        candidates=cands,
        out_of_distribution=True,
        is_default=arms is None,
        reason=reason,
        ood_floor=opts.ood_floor,
        arms=default_arms() if arms is None else arms,
        database_version=kb.version,
        interpolated=arms is not None,
        sources=sources,
        k_range=k_range,
        d_range=d_range,
        gripper_floor=opts.gripper_floor,
        action_score=score,
    )


def _all_scores(index_hits: list[tuple[int, float]], n: int) -> npt.NDArray[np.float64]:
    out = np.full(n, -1.0)
    for i, score in index_hits:
        out[i] = score
    return out


def _object_lexical(query: str, kb: KnowledgeBase, opts: RetrievalOptions) -> npt.NDArray[np.float64]:
    """Per gripper entry: its names/synonyms found in the query, plus (weaker) its category's words."""
    return kb.gripper_lexical.scores(query) + opts.scoring.w_cat * kb.gripper_category_lexical.scores(query)


def _named_categories(query: str, kb: KnowledgeBase, opts: RetrievalOptions) -> frozenset[str]:
    names = kb.gripper_lexical.scores(query)
    cats = kb.gripper_category_lexical.scores(query)
    hit = (names >= opts.scoring.mention_min) | (cats > 0.0)
    return frozenset(kb.gripper.entries[i].category for i in np.flatnonzero(hit))


def retrieve(label: str, embedder: Embedder, kb: KnowledgeBase, *, ood_floor: float | None = None,
             options: RetrievalOptions | None = None) -> RetrievalResult:
    """Run both stages for one task label.

    Args:
        label: task label text from perception (or typed by hand).
        embedder: the model that built ``kb`` (same identity).
        kb: databases and indices.
        ood_floor: overrides ``options.ood_floor`` (kept for callers of the one-floor API).
        options: floors, weights, interpolation; defaults: :class:`RetrievalOptions`.

    Returns:
        The result; ``is_default`` and ``out_of_distribution`` are set when no task was chosen.
    """
    opts = options or RetrievalOptions()
    if ood_floor is not None:
        opts = replace(opts, ood_floor=ood_floor)
    query = normalize_label(label)
    if query.lower() in UNKNOWN_LABELS:
        return _default(query, RetrievalReason.LABEL_UNKNOWN, kb, opts, score=-1.0, cands=())
    clean, _removed = strip_distractors(query)
    masked = mask_words(clean, kb.object_vocabulary)
    vectors = embedder.embed([clean, masked] if opts.scoring.mask_objects and masked != clean else [clean])
    # Ranking: the label as written, or its action with the named objects masked out, whichever
    # fits better. The floor: the label as written only (masking makes any text look like a task).
    # Only the candidates are fused (dense top rows + lexicon hits, retrieval.candidates): the
    # same ranking as fusing every entry, without touching every entry.
    named = _named_categories(clean, kb, opts)
    cls = action_class(clean)
    s1 = stage1_candidates(vectors, kb, opts.scoring, lex_hits=kb.task_lexical.hits(lexical_text(clean)), cls=cls,
                           named=named, n_best=N_CANDIDATES,
                           interp_floor=opts.interp_floor if opts.interpolate else None, k_rows=opts.candidate_rows)
    entries = kb.impedance.entries
    order = [int(i) for i in s1.entries]
    fused = dict(zip(order, s1.fused.tolist(), strict=True))
    action = dict(zip(order, s1.action.tolist(), strict=True))
    cands = tuple((entries[i].id, fused[i]) for i in order[:N_CANDIDATES])
    best_index, best_score = order[0], fused[order[0]]
    # Out of distribution: an off-domain request (media, messaging, scheduling...) always; a request
    # with both a task action (its class) and a thing to act on (a known object, material or
    # category; or a surface for the classes that act on one) needs the floor less the structure margin; any other the floor.
    structured = cls is not None and cls in kb.task_class_sizes and bool(
        named or (cls in SURFACE_CLASSES and has_any(clean, SURFACE_WORDS)))
    floor = opts.ood_floor - (opts.structure_margin if structured else 0.0)
    off_domain = has_any(clean, OFF_DOMAIN_WORDS) or (not structured and has_any(clean, OFF_DOMAIN_WEAK_WORDS))
    best_action = float(s1.action.max())
    if off_domain or best_action < floor:
        best_score = best_action
        if off_domain:
            return _default(query, RetrievalReason.OFF_DOMAIN, kb, opts, score=best_score, cands=cands)
        if opts.interpolate:
            blended = blend(kb.impedance, [(i, action[i]) for i in order], opts.interp_floor, ranges=kb.gain_ranges)
            if blended is not None:
                return _default(query, RetrievalReason.INTERPOLATED, kb, opts, score=best_score, cands=cands, arms=blended[0],
                                sources=blended[1])
        return _default(query, RetrievalReason.BELOW_FLOOR, kb, opts, score=best_score, cands=cands)
    entry = kb.impedance.entries[best_index]
    k_range, d_range = kb.gain_ranges
    return RetrievalResult(
        query=query,
        task_id=entry.id,
        scenario_id=entry.scenario_id,
        trajectory=entry.trajectory,
        task_score=best_score,
        candidates=cands,
        out_of_distribution=False,
        is_default=False,
        reason=RetrievalReason.MATCHED,
        ood_floor=opts.ood_floor,
        arms=_stage2(entry, clean, embedder, kb, opts),
        database_version=kb.version,
        k_range=k_range,
        d_range=d_range,
        gripper_floor=opts.gripper_floor,
        action_score=best_action,
    )


def _stage2(entry: ImpedanceEntry, query: str, embedder: Embedder, kb: KnowledgeBase,
            opts: RetrievalOptions) -> tuple[ArmResult, ...]:
    wanted: list[ArmGainSpec] = [a for a in entry.arms if a.gripper == "retrieve"]
    texts = [stage2_query(a.gripper_context or entry.scenario, query) for a in wanted]
    matches: dict[int, GripperMatch] = {}
    vectors = embedder.embed(texts) if texts else np.zeros((0, kb.gripper_index.dim), dtype=np.float32)
    n = len(kb.gripper.entries)
    label_lex = _object_lexical(query, kb, opts)
    label_names = kb.gripper_lexical.scores(query)
    for spec, text, vector in zip(wanted, texts, vectors, strict=True):
        dense = _all_scores(kb.gripper_index.search(vector, k_entries=n), n)
        allowed = [i for i, g in enumerate(kb.gripper.entries)
                   if spec.gripper_categories is None or g.category in spec.gripper_categories]
        # An object the label names decides; a label that names none leaves it to the task's own
        # context ("holds a massage ball"), whose object names then count as the lexical signal.
        named = any(label_lex[i] >= opts.scoring.mention_min for i in allowed)
        lex = label_lex if named else kb.gripper_own_lexical.scores(text)
        fused = stage2_scores(dense, lex, opts.scoring)
        ranked = sorted(allowed, key=lambda i: (-fused[i], i))
        best = ranked[0]
        runner = (kb.gripper.entries[ranked[1]].id, float(fused[ranked[1]])) if len(ranked) > 1 else None
        # The floor guards against objects the database does not know; one the label names (by a
        # name or synonym; a material alone does not: "wooden spoon" is no cup) passes it.
        if fused[best] < opts.gripper_floor and not (named and label_names[best] >= opts.scoring.mention_min):
            matches[int(spec.arm)] = _no_gripper(below_floor=True, query=text, score=float(fused[best]),
                                                 runner_up=(kb.gripper.entries[best].id, float(fused[best])))
            continue
        g = kb.gripper.entries[best]
        matches[int(spec.arm)] = GripperMatch(
            gripper_id=g.id,
            score=float(fused[best]),
            open_rad=g.open_rad,
            close_rad=g.close_rad,
            effort_max_nm=g.effort_max_nm,
            category=g.category,
            query=text,
            runner_up=runner,
        )
    return tuple(ArmResult(arm=a.arm, K=a.K, D=a.D, gripper=matches.get(int(a.arm), _no_gripper()),
                           F_max_N=a.force_limit(), K_rot=a.K_rot, D_rot=a.D_rot) for a in entry.arms)


class Retriever:
    """An embedder, a knowledge base and a floor, loaded once (the CLI and the process use this).

    Args:
        embedder: the model.
        kb: databases and indices built with ``embedder``.
        ood_floor: overrides ``options.ood_floor``.
        options: see :class:`RetrievalOptions`.
    """

    def __init__(self, embedder: Embedder, kb: KnowledgeBase, *, ood_floor: float | None = None,
                 options: RetrievalOptions | None = None) -> None:
        if embedder.identity != kb.embedder_identity:
            raise RetrievalError(f"knowledge base built with {kb.embedder_identity}, not {embedder.identity}")
        self.embedder = embedder
        self.kb = kb
        opts = options or RetrievalOptions()
        self.options = opts if ood_floor is None else replace(opts, ood_floor=ood_floor)

    @property
    def ood_floor(self) -> float:
        """The stage-1 floor in use."""
        return self.options.ood_floor

    @property
    def gripper_floor(self) -> float:
        """The stage-2 floor in use."""
        return self.options.gripper_floor

    def query(self, label: str) -> RetrievalResult:
        """:func:`retrieve` for ``label``."""
        return retrieve(label, self.embedder, self.kb, options=self.options)
