"""How good a model is: per-question confusion and the task accuracy of full tree walks.

:func:`predict` batches images through the network. :func:`question_confusion` counts, per
question, TP / FP / TN / FN and the answers that fell in the uncertainty band (UNKNOWN).
:func:`task_outcomes` walks the real question tree (:func:`perception.infer.infer_task`) on each
image's probabilities and compares the leaf's task id with the scene's: a task scene is right
when the walk ends at a leaf of its own task, an ``ood_*`` scene when it ends in ``"unknown"``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from perception.answer_parsing import Answer
from perception.backends.base import Backend, BackendAnswer, Observation
from perception.infer import infer_task
from perception.simcnn.augment import normalise_batch
from perception.simcnn.band import UncertaintyBand
from perception.simcnn.network import SimCnn
from perception.tree import Question, QuestionTree

__all__ = ["TaskOutcome", "expected_task", "predict", "question_confusion", "summarise_outcomes", "task_outcomes"]


def predict(model: SimCnn, images: np.ndarray, batch_size: int = 64) -> np.ndarray:
    """p(yes), float64 of shape (N, Q), for uint8 images of shape (N, H, W, 3) (model in eval mode)."""
    model.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(images), batch_size):
            x = normalise_batch(torch.from_numpy(images[i:i + batch_size]))
            out.append(torch.sigmoid(model(x)).numpy().astype(np.float64))
    return np.concatenate(out) if out else np.zeros((0, model.num_questions))


def question_confusion(p: np.ndarray, target: np.ndarray, mask: np.ndarray, question_ids: Sequence[str],
                       band: UncertaintyBand) -> dict[str, dict[str, int]]:
    """Per question: ``tp``, ``fp``, ``tn``, ``fn`` (answered yes / no) and ``unknown`` (inside the band),
    over the labelled entries (``mask``) of (N, Q) arrays."""
    out = {}
    for j, q in enumerate(question_ids):
        counts = {"tp": 0, "fp": 0, "tn": 0, "fn": 0, "unknown": 0}
        for i in np.flatnonzero(mask[:, j] > 0):
            a = band.answer(float(p[i, j]))
            yes = target[i, j] > 0.5
            if a == Answer.UNKNOWN:
                counts["unknown"] += 1
            elif a == Answer.YES:
                counts["tp" if yes else "fp"] += 1
            else:
                counts["fn" if yes else "tn"] += 1
        out[q] = counts
    return out


class _TableBackend(Backend):
    """Answers from one precomputed probability row (evaluation only)."""

    is_oracle = False

    def __init__(self, question_ids: Sequence[str], band: UncertaintyBand) -> None:
        self.name = "simcnn-eval"
        self._index = {q: i for i, q in enumerate(question_ids)}
        self.band = band
        self.row = np.zeros(len(question_ids))

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        p = float(self.row[self._index[question.id]])
        return BackendAnswer(self.band.answer(p), f"p={p:.3f}", p)


@dataclass(frozen=True)
class TaskOutcome:
    """One image's tree walk: the scene, the expected task id (None for ood), the label and task id reached."""

    scene: str
    seed: int | None
    expected: str | None
    label: str
    task_id: str | None
    unknown_reason: str

    @property
    def correct(self) -> bool:
        """Right task (task scene) or ``"unknown"`` (ood scene)."""
        return self.task_id == self.expected


def expected_task(scene: str, tree: QuestionTree) -> str | None:
    """The task id a walk should reach on ``scene``: the scene name for a task scene, None (unknown) otherwise."""
    return scene if scene in tree.task_ids else None


def task_outcomes(p: np.ndarray, scenes: Sequence[str], seeds: Sequence[int | None], tree: QuestionTree, *,
                  question_ids: Sequence[str], band: UncertaintyBand) -> list[TaskOutcome]:
    """Walk ``tree`` on each row of ``p`` (N, Q) and compare with the scene's task."""
    backend = _TableBackend(question_ids, band)
    out = []
    for row, scene, seed in zip(p, scenes, seeds, strict=True):
        backend.row = row
        r = infer_task(tree, backend, Observation(None))
        out.append(TaskOutcome(scene, seed, expected_task(scene, tree), r.label, r.task_id, r.unknown_reason))
    return out


def summarise_outcomes(outcomes: Sequence[TaskOutcome]) -> dict[str, Any]:
    """Per scene ``correct`` / ``total`` / ``unknown``, and the totals over task scenes and over ood scenes."""
    per_scene: dict[str, dict[str, int]] = {}
    for o in outcomes:
        s = per_scene.setdefault(o.scene, {"correct": 0, "total": 0, "unknown": 0})
        s["total"] += 1
        s["correct"] += int(o.correct)
        s["unknown"] += int(o.task_id is None)
    task = [o for o in outcomes if o.expected is not None]
    ood = [o for o in outcomes if o.expected is None]
    return {
        "per_scene": per_scene,
        "task_correct": sum(o.correct for o in task), "task_total": len(task),
        "task_wrong_task": sum(o.task_id is not None and not o.correct for o in task),
        "task_unknown": sum(o.task_id is None for o in task),
        "ood_unknown": sum(o.correct for o in ood), "ood_total": len(ood),
    }
