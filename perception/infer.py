"""Run the question tree on one observation with one backend, recording the full trace.

:func:`infer_task` walks the tree from the root. A ``question`` node asks one question; a
``choice`` node asks its independent questions in one :meth:`Backend.ask_batch` call. Any UNKNOWN
answer, an ambiguous choice (several yes), a branch that ends in ``"unknown"`` or a backend error
ends the walk with the label ``"unknown"`` and a reason: the tree never guesses.
:meth:`InferenceResult.to_message` builds the ``task_label_t`` that carries the trace.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

from lcm_types import qa_step_t, task_label_t
from perception.answer_parsing import Answer
from perception.backends.base import Backend, BackendAnswer, Observation
from perception.errors import BackendError
from perception.localise import Localisation, ObjectEstimate
from perception.tree import UNKNOWN, ChoiceNode, Leaf, Question, QuestionNode, QuestionTree
from runtime.text_limits import clip_text

__all__ = ["InferenceResult", "QaStep", "infer_task"]

_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class QaStep:
    """One question asked, as published in ``qa_step_t``.

    Attributes:
        question_id: tree id of the question.
        question: text of the question (without the answer instruction).
        raw_answer: backend output, verbatim.
        answer: parsed answer.
        probability: [0, 1] yes-probability, or -1 where the backend exposes none.
        elapsed_ms: [ms] wall time of the question.
    """

    question_id: str
    question: str
    raw_answer: str
    answer: Answer
    probability: float
    elapsed_ms: float

    def to_message(self) -> qa_step_t:
        """This step as a ``qa_step_t``."""
        msg = qa_step_t()
        msg.question_id = self.question_id
        msg.question = self.question
        msg.raw_answer = self.raw_answer
        msg.answer = int(self.answer)
        msg.probability = float(self.probability)
        msg.elapsed_ms = float(self.elapsed_ms)
        return msg


@dataclass(frozen=True)
class InferenceResult:
    """The outcome of one tree walk.

    Attributes:
        label: the leaf's task label, or ``"unknown"``.
        leaf_id: id of the leaf reached, "" when unknown.
        task_id: the leaf's intended task id (from the tree file; for tests and evaluation, not
            published), None when unknown.
        unknown_reason: why the label is unknown ("" when it is not).
        trace: every question asked, in order.
        inference_ms: [ms] wall time of the whole walk.
        backend: backend name; is_oracle: the backend read ground truth, not the image.
        tree_version: the tree file's version.
        image_utime: [us] camera utime, -1 for an image file; image_seq: camera seq, -1 for a file.
        objects: where the leaf's objects are (:mod:`perception.localise`; empty for "unknown").
        localisation_reason: why an object of the leaf has no estimate ("" when each has one).
    """

    label: str
    leaf_id: str
    task_id: str | None
    unknown_reason: str
    trace: tuple[QaStep, ...]
    inference_ms: float
    backend: str
    is_oracle: bool
    tree_version: str
    image_utime: int
    image_seq: int
    objects: tuple[ObjectEstimate, ...] = ()
    localisation_reason: str = ""

    def to_message(self, seq: int, utime: int | None = None) -> task_label_t:
        """The ``task_label_t`` to publish on TASK_LABEL.

        Args:
            seq: label counter (+1 per label).
            utime: [us] production time; default now.
        """
        msg = task_label_t()
        msg.utime = int(time.time() * 1e6) if utime is None else int(utime)
        msg.seq = int(seq)
        msg.image_utime = int(self.image_utime)
        msg.image_seq = int(self.image_seq)
        msg.label = self.label
        msg.leaf_id = self.leaf_id
        msg.unknown_reason = self.unknown_reason
        msg.question_tree_version = self.tree_version
        msg.backend = self.backend
        msg.is_oracle = bool(self.is_oracle)
        msg.num_steps = len(self.trace)
        msg.trace = [s.to_message() for s in self.trace]
        msg.inference_ms = float(self.inference_ms)
        msg.localisation_reason = clip_text(self.localisation_reason)
        msg.objects = [o.to_message() for o in self.objects]
        msg.num_objects = len(msg.objects)
        return msg

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (answers as "yes"/"no"/"unknown")."""
        out = asdict(self)
        out["trace"] = [{**asdict(s), "answer": s.answer.name.lower()} for s in self.trace]
        out["objects"] = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(o).items()}
                          for o in self.objects]  # JSON has no NaN (an unmeasured top height)
        return out


def _step(q: Question, a: BackendAnswer) -> QaStep:
    return QaStep(q.id, q.text, a.raw_text, a.answer, a.probability, a.elapsed_ms)


def _localise(backend: Backend, observation: Observation, leaf: Leaf) -> Localisation:
    """The backend's object positions for ``leaf``; a failure keeps the label and says why."""
    try:
        where = backend.locate(observation, leaf)
    except (BackendError, ValueError) as exc:  # the label stands; the positions are missing, and why
        where = Localisation((), f"localisation failed: {exc}")
    if where.reason:
        _log.warning("leaf %s: %s", leaf.id, where.reason)
    return where


def infer_task(tree: QuestionTree, backend: Backend, observation: Observation) -> InferenceResult:
    """Walk ``tree`` on ``observation`` with ``backend``.

    Returns:
        The label and the full trace. Never raises for a backend failure: a
        :class:`~perception.errors.BackendError` ends the walk as "unknown" with the error as reason.
    """
    t0 = time.perf_counter()
    trace: list[QaStep] = []
    node_id = tree.root
    reason = ""
    leaf: Leaf | None = None
    while True:
        if node_id == UNKNOWN:
            last = trace[-1].question_id if trace else tree.root
            reason = reason or f"no task in the tree for this branch (after {last!r})"
            break
        node = tree.nodes[node_id]
        if isinstance(node, Leaf):
            leaf = node
            break
        questions = [node.question] if isinstance(node, QuestionNode) else [o.question for o in node.options]
        try:
            if isinstance(node, QuestionNode):
                answers = [backend.ask(observation, node.question, tree.answer_instruction)]
            else:
                answers = backend.ask_batch(observation, questions, tree.answer_instruction)
        except BackendError as exc:
            reason = f"backend error at {node_id!r}: {exc}"
            _log.error("%s", reason)
            break
        steps = [_step(q, a) for q, a in zip(questions, answers, strict=True)]
        trace.extend(steps)
        for s in steps:
            _log.info("Q %-30s %-7s p=%6.3f %7.1f ms  raw=%r",
                      s.question_id, s.answer.name, s.probability, s.elapsed_ms, s.raw_answer)
        unknown = [s.question_id for s in steps if s.answer == Answer.UNKNOWN]
        if unknown:
            reason = f"unparseable answer to {unknown[0]!r}: {next(s.raw_answer for s in steps if s.answer == Answer.UNKNOWN)!r}"
            break
        if isinstance(node, QuestionNode):
            node_id = node.yes if steps[0].answer == Answer.YES else node.no
            continue
        assert isinstance(node, ChoiceNode)
        yes = [o for o, s in zip(node.options, steps, strict=True) if s.answer == Answer.YES]
        if len(yes) > 1:
            reason = f"ambiguous choice {node_id!r}: yes to {[o.question.id for o in yes]}"
            break
        node_id = yes[0].then if yes else node.none
        if node_id == UNKNOWN and not yes:
            reason = f"no option of {node.id!r} answered yes"
    if leaf is None:
        inference_ms = (time.perf_counter() - t0) * 1e3
        return InferenceResult(UNKNOWN, "", None, reason, tuple(trace), inference_ms, backend.name, backend.is_oracle,
                               tree.version, observation.utime, observation.seq)
    where = _localise(backend, observation, leaf)
    inference_ms = (time.perf_counter() - t0) * 1e3
    return InferenceResult(leaf.label, leaf.id, leaf.task_id, "", tuple(trace), inference_ms, backend.name, backend.is_oracle,
                           tree.version, observation.utime, observation.seq, where.estimates, where.reason)
