"""How the dense (MiniLM + FAISS) score, the lexical signal and the object structure are fused.

Stage 1, per task entry ``e`` (all pure functions of per-entry arrays)::

    s1(e) = dense(e) + w_lex * lex(e) + w_act * act(e) + w_obj * obj(e)

* ``dense(e)``: best cosine between the query (distractor clauses cut out) and ``e``'s descriptions;
* ``lex(e)``: :class:`retrieval.lexical.LexicalIndex` score of ``e``'s action aliases, in [0, 1];
* ``act(e)``: 1 when ``e``'s action class (:func:`retrieval.lexicon.entry_action_class`) is the
  request's (:func:`retrieval.lexicon.action_class`: the class of its first action phrase in the
  general action lexicons), else 0 (added in :func:`retrieval.retriever.retrieve`);
* ``obj(e)``: the object structure: +1 when an object named in the query (not as a distractor)
  has a category the entry's arms can hold (``gripper_categories``; none listed = any), -1 when
  objects are named and none fits, 0 when the entry's hands hold nothing or no object is named. This is what lets the object's
  category pick among the four grasp entries while the verb (lexical + dense) picks the action.

Stage 2, per gripper entry ``g`` an arm may hold: ``s2(g) = dense(context + query) + w_glex * glex(g)``,
with ``glex`` the lexical score of ``g``'s names and synonyms in the query plus ``w_cat`` times that
of its category's material/property words (:mod:`retrieval.lexicon`).

The weights were chosen on ``retrieval/data/generalisation_dev.jsonl`` only (never on the test
file); the floors by ``python -m retrieval calibrate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = ["ScoringParams", "action_scores", "object_signal", "stage1_scores", "stage2_scores"]


@dataclass(frozen=True, kw_only=True)
class ScoringParams:
    """Fusion weights (dimensionless; added to cosine similarities).

    Attributes:
        w_lex: weight of the stage-1 lexical (action alias) score.
        w_obj: weight of the stage-1 object-category signal.
        w_glex: weight of the stage-2 lexical (object alias) score.
        mention_min: stage-2 lexical score an object needs to count as *named* in the query.
        w_lex_ood: weight of the lexical score in the action evidence the out-of-distribution floor
            is compared with (lower than ``w_lex``: a task verb alone, "press the elevator button",
            must not lift an unrelated request over the floor).
        w_act: weight of the action-class signal (1 for the entries of the request's action class,
            :func:`retrieval.lexicon.action_class`).
        w_cat: weight of an object's category words (materials, properties) relative to its names
            in the stage-2 lexical score.
        mask_objects: the dense stage-1 score is the max over the label and the label with its
            object words masked (:func:`retrieval.text.mask_words`).
    """

    w_lex: float = 0.5
    w_obj: float = 0.2
    w_glex: float = 0.4
    mention_min: float = 0.3
    w_lex_ood: float = 0.15
    mask_objects: bool = True
    w_act: float = 0.5
    w_cat: float = 0.5


def object_signal(categories: list[frozenset[str] | None], holds: list[bool], named: frozenset[str]) -> npt.NDArray[np.float64]:
    """Per task entry: +1 / -1 / 0 (module doc) given the categories of the named objects.

    Args:
        categories: per entry, the categories its arms may hold (``None`` = any).
        holds: per entry, whether any arm holds an object (``gripper: "retrieve"``).
        named: categories of the objects named in the query.
    """
    out = np.zeros(len(categories))
    if not named:
        return out
    for i, (cats, held) in enumerate(zip(categories, holds, strict=True)):
        if held:
            out[i] = 1.0 if cats is None or cats & named else -1.0
    return out


def stage1_scores(dense: npt.NDArray[np.float64], lex: npt.NDArray[np.float64], obj: npt.NDArray[np.float64],
                  p: ScoringParams) -> npt.NDArray[np.float64]:
    """Fused stage-1 score per task entry (ranks the tasks)."""
    return dense + p.w_lex * lex + p.w_obj * obj


def action_scores(dense: npt.NDArray[np.float64], lex: npt.NDArray[np.float64], p: ScoringParams) -> npt.NDArray[np.float64]:
    """Per task entry, the evidence that the query asks for its *action*: dense + lexical, without the
    object term. The out-of-distribution floor applies to the best of these: naming a known object
    ("a plate of pasta with sauce") is not a request to act on it. The lexical part is capped at
    one phrase's worth (1): two task words ("wave both arms") must not carry an unrelated request."""
    return dense + p.w_lex_ood * np.minimum(lex, 1.0)


def stage2_scores(dense: npt.NDArray[np.float64], lex: npt.NDArray[np.float64], p: ScoringParams) -> npt.NDArray[np.float64]:
    """Fused stage-2 score per gripper entry."""
    return dense + p.w_glex * lex
