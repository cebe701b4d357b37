"""Text helpers of the lexical side of retrieval: word stems, distractor clauses, phrase matching.

Pure functions, no model. The stemmer is deliberately crude (suffixes ``ing``, ``ed``, ``es``,
``s``, ``e``, a doubled final consonant): it only has to map the inflections of one word onto one
stem, identically for the database's aliases and for the query.

A **distractor clause** names an object that is *not* the one to act on: "the egg *next to the
cup*", "the tomato, *not the banana*", "*leave the sponge alone* and grab ...". Such clauses are
cut out of the query before either stage scores it (:func:`strip_distractors`), so the second
object cannot pull the match.
"""

from __future__ import annotations

import re
from typing import Final

__all__ = ["STOPWORDS", "mask_words", "phrase_matches", "stem", "strip_distractors", "tokens"]

_WORD: Final = re.compile(r"[a-z]+")
STOPWORDS: Final = frozenset({
    "a", "an", "the", "this", "that", "these", "those", "it", "its", "of", "on", "onto", "in", "into", "to", "from",
    "for", "with", "by", "at", "up", "down", "off", "out", "over", "and", "or", "is", "are", "be", "been", "being",
    "was", "were", "you", "your", "yours", "me", "my", "i", "we", "our", "please", "could", "would", "can", "will",
    "should", "go", "ahead", "robot", "now", "then", "just", "some", "any", "one", "thing", "object", "item",
    "there", "here", "which", "who", "what",
})
# A relation word followed by a (short) noun phrase, up to a clause boundary.
_RELATION: Final = (
    r"next to|beside|besides|near|nearby|close to|behind|in front of|alongside|rather than|instead of|other than|"
    r"except|but not|and not|not|ignore|avoid|apart from|left of|right of|away from"
)
_STOP: Final = r"and|then|but|with|using|up|down|off|from|into|onto|on|to|in|at|for"
_DISTRACTOR: Final = re.compile(
    rf"(?:,\s*)?\b(?:that\s+is\s+|which\s+is\s+|sitting\s+|lying\s+|standing\s+)?(?:{_RELATION})\b"
    r"(?:\s+(?:the|a|an|that|this))?(?:\s+(?!(?:{_STOP})\b)[a-z'\-]+){1,4}?"
    rf"(?=\s*(?:,|;|\.|$|\b(?:{_STOP}|alone|where)\b))"
    r"(?:\s+alone|\s+where it is|\s+be)?"
)


_LEAVE: Final = re.compile(
    r"(?:,\s*)?\b(?:and\s+)?leave\s+(?:the\s+|a\s+|an\s+)?(?:[a-z'\-]+\s+){0,3}?[a-z'\-]+\s+(?:alone|where it is|be)\b"
)


def stem(word: str) -> str:
    """Crude English stem of one lower-case word (see module doc)."""
    w = word.lower()
    for suffix in ("ing", "ed", "es", "s", "e"):
        if len(w) > len(suffix) + 2 and w.endswith(suffix) and not (suffix == "s" and w.endswith("ss")):
            w = w[: -len(suffix)]
            if suffix in ("ing", "ed") and len(w) > 3 and w[-1] == w[-2] and w[-1] not in "sl":
                w = w[:-1]
            break
    return w


def tokens(text: str, *, keep_stopwords: bool = False) -> list[str]:
    """Stems of the words of ``text`` (lower-cased; apostrophes split words; stopwords dropped)."""
    words = _WORD.findall(text.lower())
    return [stem(w) for w in words if keep_stopwords or w not in STOPWORDS]


def strip_distractors(text: str) -> tuple[str, tuple[str, ...]]:
    """Cut the distractor clauses out of ``text``.

    Returns:
        ``(cleaned text, removed clauses)``; the text is unchanged when it has none.
    """
    lowered = " ".join(text.lower().split())
    removed = tuple(m.group(0).strip(" ,") for p in (_LEAVE, _DISTRACTOR) for m in p.finditer(lowered))
    cleaned = " ".join(_DISTRACTOR.sub(" ", _LEAVE.sub(" ", lowered)).split())
    return (cleaned or lowered), removed


def phrase_matches(phrase_stems: tuple[str, ...], query_stems: frozenset[str]) -> bool:
    """True when every stem of an alias phrase occurs in the query (in any order)."""
    return bool(phrase_stems) and all(s in query_stems for s in phrase_stems)


def mask_words(text: str, vocabulary: frozenset[str], placeholder: str = "object") -> str:
    """``text`` with every run of words whose stem is in ``vocabulary`` replaced by one ``placeholder``.

    Used to embed the *action* of a request apart from the object it names ("squash the spiky ball
    into the pad" -> "squash the object into the pad"): MiniLM otherwise follows the object.
    """
    out: list[str] = []
    for word in text.split():
        core = _WORD.findall(word.lower())
        if core and all(stem(c) in vocabulary or c in STOPWORDS for c in core) and any(stem(c) in vocabulary for c in core):
            if not out or out[-1] != placeholder:
                out.append(placeholder)
        else:
            out.append(word)
    return " ".join(out)
