"""The seed ranges of the data set: disjoint by construction, written into the model card.

Seeds below :data:`TRAIN_SEED_START` (0-999) are never rendered for training or validation:
``make eval`` (retrieval seeds 0..N-1), the Table 1 episodes and the sim tests use them, so every
figure they report is on seeds the network never saw. Validation (model selection) and test
(the final figure) have their own ranges.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

__all__ = ["TEST_SEED_START", "TRAIN_SEED_START", "VAL_SEED_START", "SeedRange", "parse_seed_range"]

TRAIN_SEED_START: Final = 1000
VAL_SEED_START: Final = 2000
TEST_SEED_START: Final = 3000


@dataclass(frozen=True)
class SeedRange:
    """Seeds ``start`` .. ``start + count - 1`` of every scene."""

    start: int
    count: int

    def seeds(self) -> list[int]:
        """The seeds, in order."""
        return list(range(self.start, self.start + self.count))

    def __str__(self) -> str:
        return f"{self.start}:{self.start + self.count}"


def parse_seed_range(text: str) -> SeedRange:
    """``"START:STOP"`` (STOP exclusive) -> :class:`SeedRange`.

    Raises:
        ValueError: not two integers with 0 <= START < STOP.
    """
    try:
        start_s, stop_s = text.split(":")
        start, stop = int(start_s), int(stop_s)
    except ValueError:
        raise ValueError(f"seed range {text!r}: expected START:STOP, e.g. 1000:1100") from None
    if not 0 <= start < stop:
        raise ValueError(f"seed range {text!r}: need 0 <= START < STOP")
    return SeedRange(start, stop - start)
