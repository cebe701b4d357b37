"""The tree walk: the trace records every question in order, unknown answers stop it, choices are batched,
and the result encodes into a task_label_t that decodes to the same trace."""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from lcm_types import channels, qa_step_t
from lcm_types.codec import decode, encode
from perception.answer_parsing import Answer, parse_answer
from perception.backends.base import Backend, BackendAnswer, Observation
from perception.errors import BackendError
from perception.infer import infer_task
from perception.tree import Question, load_question_tree


class ScriptedBackend(Backend):
    """Answers from a question-id -> raw text table (unlisted questions: "No."); records the calls."""

    name = "scripted"

    def __init__(self, replies: dict[str, str], fail_on: str | None = None) -> None:
        self.replies = replies
        self.fail_on = fail_on
        self.calls: list[list[str]] = []

    def _answer(self, q: Question) -> BackendAnswer:
        if q.id == self.fail_on:
            raise BackendError("GPU fell off the bus")
        raw = self.replies.get(q.id, "No.")
        return BackendAnswer(parse_answer(raw), raw, 0.9 if raw.lower().startswith("yes") else 0.1, 1.5)

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        self.calls.append([question.id])
        return self._answer(question)

    def ask_batch(self, observation: Observation, questions: Sequence[Question], instruction: str = "") -> list[BackendAnswer]:
        self.calls.append([q.id for q in questions])
        return [self._answer(q) for q in questions]


@pytest.fixture(scope="module")
def tree():  # type: ignore[no-untyped-def]
    return load_question_tree()


def test_fork_in_right_hand_walks_to_tool_poke_with_a_batched_choice(tree) -> None:  # type: ignore[no-untyped-def]
    backend = ScriptedBackend({"right_hand_holds_object": "Yes.", "right_hand_holds_fork": "yes, the robot holds a fork"})
    result = infer_task(tree, backend, Observation(None, utime=123, seq=7))
    assert result.task_id == "tool_poke" and result.leaf_id == "leaf_tool_poke" and result.unknown_reason == ""
    assert backend.calls == [["left_hand_holds_object"], ["right_hand_holds_object"],
                             ["right_hand_holds_fork", "right_hand_holds_massage_ball", "right_hand_holds_tennis_ball"]]
    assert [s.question_id for s in result.trace] == [q for call in backend.calls for q in call]
    assert [s.answer for s in result.trace] == [Answer.NO, Answer.YES, Answer.YES, Answer.NO, Answer.NO]
    assert result.trace[2].raw_answer == "yes, the robot holds a fork" and result.trace[2].probability == 0.9
    assert (result.image_utime, result.image_seq) == (123, 7)


def test_an_unparseable_answer_ends_in_unknown_never_a_guess(tree) -> None:  # type: ignore[no-untyped-def]
    backend = ScriptedBackend({"left_hand_holds_object": "The robot appears to be holding something"})
    result = infer_task(tree, backend, Observation(None))
    assert result.label == "unknown" and result.task_id is None
    assert "unparseable answer to 'left_hand_holds_object'" in result.unknown_reason
    assert len(result.trace) == 1 and result.trace[0].answer == Answer.UNKNOWN


def test_unknown_in_a_choice_even_next_to_a_yes_is_unknown(tree) -> None:  # type: ignore[no-untyped-def]
    backend = ScriptedBackend({"egg_on_table": "Yes", "cup_on_table": "maybe"})
    result = infer_task(tree, backend, Observation(None))
    assert result.label == "unknown" and "'cup_on_table'" in result.unknown_reason


def test_a_backend_error_mid_tree_is_unknown_with_the_partial_trace(tree) -> None:  # type: ignore[no-untyped-def]
    backend = ScriptedBackend({}, fail_on="curved_surface_on_table")
    result = infer_task(tree, backend, Observation(None))
    assert result.label == "unknown"
    assert "backend error at 'curved_surface_on_table': GPU fell off the bus" in result.unknown_reason
    assert [s.question_id for s in result.trace] == ["left_hand_holds_object", "right_hand_holds_object"]


def test_result_round_trips_through_task_label_t(tree) -> None:  # type: ignore[no-untyped-def]
    backend = ScriptedBackend({"right_hand_holds_object": "Yes", "right_hand_holds_tennis_ball": "Yes.", "plate_on_table": "yes"})
    result = infer_task(tree, backend, Observation(None, utime=5, seq=2))
    msg = decode(channels.TASK_LABEL, encode(channels.TASK_LABEL, result.to_message(seq=11, utime=99)))
    assert (msg.utime, msg.seq, msg.image_utime, msg.image_seq) == (99, 11, 5, 2)
    assert msg.label == result.label and msg.leaf_id == "leaf_place_single" and msg.unknown_reason == ""
    assert msg.backend == "scripted" and msg.is_oracle is False and msg.question_tree_version == tree.version
    assert msg.num_steps == len(result.trace) == len(msg.trace)
    for step, sent in zip(result.trace, msg.trace, strict=True):
        assert (sent.question_id, sent.question, sent.raw_answer) == (step.question_id, step.question, step.raw_answer)
        assert sent.answer == int(step.answer) and sent.answer in (qa_step_t.ANSWER_NO, qa_step_t.ANSWER_YES)
        assert sent.probability == step.probability and sent.elapsed_ms == step.elapsed_ms
    assert msg.inference_ms == pytest.approx(result.inference_ms)
    assert result.to_dict()["trace"][0]["answer"] == "no"
