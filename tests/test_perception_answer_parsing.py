"""Answer parsing: the shapes VLMs really answer in, and everything else is UNKNOWN (never a guess)."""

from __future__ import annotations

import pytest

from lcm_types import qa_step_t
from perception.answer_parsing import Answer, parse_answer

YES, NO, UNK = Answer.YES, Answer.NO, Answer.UNKNOWN

TABLE = [
    # plain
    ("Yes", YES), ("yes", YES), ("Yes.", YES), ("YES!", YES), (" Yes", YES), ("yes\n", YES),
    ("No", NO), ("no", NO), ("no.", NO), ("NO.", NO), (" No", NO),
    # with an explanation after the word
    ("yes, the robot is holding a fork", YES), ("Yes. There is an egg in the right hand.", YES),
    ("No, there is no egg on the table.", NO), ("No - the hand is empty", NO),
    # synonyms and echoed prefixes
    ("Yeah", YES), ("Correct.", YES), ("Nope", NO), ("Answer: yes", YES), ("A: No", NO), ("Assistant: yes.", YES),
    ('"Yes"', YES), ("**No**", NO), ("Not really.", NO), ("None.", NO),
    # negated statements
    ("It is not", NO), ("It is not.", NO), ("It's not a fork.", NO), ("It isn't.", NO), ("There is no egg.", NO),
    ("There isn't one", NO), ("The robot is not holding anything.", NO), ("The robot isn't holding a fork", NO),
    ("I do not see an egg.", NO), ("I don't see a cup", NO), ("The hand does not hold a fork.", NO),
    ("It\u2019s not a fork", NO),
    # not a yes/no answer: UNKNOWN
    ("", UNK), ("   ", UNK), ("maybe", UNK), ("I'm not sure", UNK), ("It is.", UNK), ("The robot is holding a fork", UNK),
    ("yes and no", UNK), ("Yes or no?", UNK), ("In the image, yes", UNK), ("egg", UNK), ("...", UNK), ("the no. in robot's", UNK),
]


@pytest.mark.parametrize(("raw", "expected"), TABLE)
def test_parse_table(raw: str, expected: Answer) -> None:
    assert parse_answer(raw) == expected


def test_answer_values_are_the_contract_constants() -> None:
    assert (Answer.NO, Answer.YES, Answer.UNKNOWN) == (qa_step_t.ANSWER_NO, qa_step_t.ANSWER_YES, qa_step_t.ANSWER_UNKNOWN)
