"""The uncertainty band: a probability inside it is answered UNKNOWN, never rounded to a guess."""

from __future__ import annotations

from dataclasses import dataclass

from perception.answer_parsing import Answer

__all__ = ["DEFAULT_BAND", "UncertaintyBand"]


@dataclass(frozen=True)
class UncertaintyBand:
    """p(yes) <= ``low`` is NO, p(yes) >= ``high`` is YES, anything strictly between is UNKNOWN.

    Raises:
        ValueError: unless 0 <= low <= high <= 1 (low == high means no band: a hard threshold).
    """

    low: float = 0.4
    high: float = 0.6

    def __post_init__(self) -> None:
        if not (0.0 <= self.low <= self.high <= 1.0):
            raise ValueError(f"uncertainty band needs 0 <= low <= high <= 1, got low={self.low}, high={self.high}")

    def answer(self, p_yes: float) -> Answer:
        """YES / NO / UNKNOWN for ``p_yes`` (NaN is UNKNOWN)."""
        if p_yes >= self.high and p_yes > self.low:
            return Answer.YES
        if p_yes <= self.low and p_yes < self.high:
            return Answer.NO
        if self.low == self.high and p_yes == self.low:
            return Answer.YES
        return Answer.UNKNOWN

    def __str__(self) -> str:
        return f"{self.low:.2f}-{self.high:.2f}"


# Calibrated on the committed model's validation seeds (2000-2019, 220 images): of the bands
# 0.2-0.8 ... 0.45-0.55, 0.4-0.6 and 0.45-0.55 get the most walks right (217/220; 0 at a wrong task
# either way) and the wider one is kept. Measured after that choice on unseen seeds: perception/README.md.
DEFAULT_BAND = UncertaintyBand()
