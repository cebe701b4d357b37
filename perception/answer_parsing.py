"""Turn a model's free-text reply into YES, NO or UNKNOWN.

VLMs answer a yes/no question in many shapes: ``"Yes."``, ``" yes, the robot is holding a fork"``,
``"No"``, ``"no."``, ``"It is not."``, ``"There is no egg."``. :func:`parse_answer` accepts the
first word (or a leading negated statement) and returns UNKNOWN for everything else, including a
reply that says both ("yes and no"). UNKNOWN is never turned into a guess downstream: the tree
ends with the "unknown" label.
"""

from __future__ import annotations

import re
from enum import IntEnum

from lcm_types import qa_step_t

__all__ = ["Answer", "parse_answer"]


class Answer(IntEnum):
    """A parsed answer; the values are the ``qa_step_t.ANSWER_*`` constants of the contract."""

    NO = qa_step_t.ANSWER_NO
    YES = qa_step_t.ANSWER_YES
    UNKNOWN = qa_step_t.ANSWER_UNKNOWN


_YES_WORDS = frozenset({"yes", "yeah", "yep", "yup", "y", "correct", "true", "affirmative", "indeed", "certainly", "definitely"})
_NO_WORDS = frozenset({"no", "nope", "nah", "n", "not", "false", "negative", "none", "never", "incorrect"})
# A leading "Answer:" / "A:" / "Assistant:" prefix some chat models echo.
_PREFIX = re.compile(r"^\s*(?:answer|a|assistant|response)\s*[:\-]\s*", re.IGNORECASE)
# "It is not ...", "There is no ...", "The robot isn't ...", "It does not ...", "I don't see ...".
_NEGATED_STATEMENT = re.compile(
    r"^(?:it|this|that|there|they|he|she|the\s+robot|the\s+\w+|i)"
    r"(?:'s|'re|\s+(?:is|are|was|does|do|did|can|has|have))?\s+(?:not|no)\b",
    re.IGNORECASE,
)
_CONTRACTED_NEGATION = re.compile(
    r"^(?:it|this|that|there|they|he|she|the\s+robot|the\s+\w+|i)\s+(?:isn't|aren't|doesn't|don't|didn't|can't|hasn't|haven't|wasn't)\b",
    re.IGNORECASE,
)
_BOTH = re.compile(r"\b(?:yes|no)\s*(?:and|or|/)\s*(?:yes|no)\b", re.IGNORECASE)
_WORD = re.compile(r"[a-z]+", re.IGNORECASE)


def parse_answer(raw: str) -> Answer:
    """Parse one reply to a yes/no question.

    Args:
        raw: the model's decoded text (only the newly generated tokens), verbatim.

    Returns:
        YES or NO when the reply starts with an unambiguous yes/no word or a negated statement;
        UNKNOWN when it is empty, says both, or starts with anything else.
    """
    text = raw.strip().strip("\"'`*").replace("\u2019", "'")
    text = _PREFIX.sub("", text).strip()
    word = _opening_word(text)
    if word is None:
        return Answer.UNKNOWN
    if word in _YES_WORDS:
        return Answer.YES
    if word in _NO_WORDS or _NEGATED_STATEMENT.match(text) or _CONTRACTED_NEGATION.match(text):
        return Answer.NO
    return Answer.UNKNOWN


def _opening_word(text: str) -> str | None:
    """The reply's first word, lower case; None when it is empty, says both, or opens with no word
    (the first word must open the reply, ignoring punctuation, not be found deep inside it)."""
    if not text or _BOTH.search(text):
        return None
    first = _WORD.search(text)
    if first is None or text[: first.start()].strip(" \t\n.,;:!?-()[]") != "":
        return None
    return first.group(0).lower()
