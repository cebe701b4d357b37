"""P(yes) from the logits of the first generated token, for tokenizers that have yes/no tokens.

Tokenizers spell the answer word in several single tokens (``"yes"``, ``"Yes"``, ``" yes"``,
``"▁Yes"``, ...). :func:`yes_no_token_ids` collects every variant that encodes to exactly one known
token; :func:`yes_probability` sums the softmax mass on each set and returns
P(yes) / (P(yes) + P(no)), or -1 when the tokenizer has no such tokens. It is the model's
preference between the two answers at the first step, not a calibrated confidence.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["yes_no_token_ids", "yes_probability"]

_YES_VARIANTS = ("yes", "Yes", "YES", " yes", " Yes", " YES")
_NO_VARIANTS = ("no", "No", "NO", " no", " No", " NO")


def _single_ids(tokenizer: Any, variants: tuple[str, ...]) -> set[int]:
    unk = getattr(tokenizer, "unk_token_id", None)
    ids: set[int] = set()
    for text in variants:
        try:
            encoded = tokenizer.encode(text, add_special_tokens=False)
        except Exception:  # a tokenizer that cannot encode a variant simply lacks it
            continue
        if len(encoded) == 1 and encoded[0] != unk:
            ids.add(int(encoded[0]))
    return ids


def yes_no_token_ids(tokenizer: Any) -> tuple[frozenset[int], frozenset[int]]:
    """The single-token ids of "yes" and of "no" variants (empty sets when there are none).

    A token id in both sets (a tokenizer that maps both words to unk-like ids) is dropped from both.
    """
    yes, no = _single_ids(tokenizer, _YES_VARIANTS), _single_ids(tokenizer, _NO_VARIANTS)
    both = yes & no
    return frozenset(yes - both), frozenset(no - both)


def yes_probability(first_step_logits: Any, yes_ids: frozenset[int], no_ids: frozenset[int]) -> float:
    """P(yes) / (P(yes) + P(no)) from one row of first-step logits.

    Args:
        first_step_logits: torch tensor of shape (vocab,), the scores of the first generated token.
        yes_ids, no_ids: from :func:`yes_no_token_ids`.

    Returns:
        A value in [0, 1], or -1 when either set is empty or both masses vanish / are not finite.
    """
    if not yes_ids or not no_ids:
        return -1.0
    import torch

    probs = torch.softmax(first_step_logits.detach().float(), dim=-1)
    vocab = probs.shape[-1]
    p_yes = float(sum(probs[i] for i in yes_ids if i < vocab))
    p_no = float(sum(probs[i] for i in no_ids if i < vocab))
    total = p_yes + p_no
    if not (math.isfinite(total) and total > 0.0):
        return -1.0
    return p_yes / total
