"""The network: a small CNN with batch norm, image -> one yes-logit per tree question.

Input (N, 3, 144, 192) normalised RGB (:mod:`perception.simcnn.preprocess`); five 3x3 conv
blocks (conv, batch norm, ReLU; the first four with stride 2) take it to (N, 96, 9, 12); an
average pool to a 3 x 4 grid keeps *where* things are (the left / right hand questions depend on
it, a global pool would lose it); a hidden layer and a linear head give (N, Q) logits. About 0.25 M
parameters (~1 MB as float32), ~25 MFLOP per image.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["SimCnn"]

_CHANNELS = (16, 32, 48, 64, 96)


def _block(c_in: int, c_out: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False), nn.BatchNorm2d(c_out),
                         nn.ReLU(inplace=True))


class SimCnn(nn.Module):
    """Image -> question logits.

    Args:
        num_questions: Q, the number of outputs (one per tree question, in tree order).
        hidden: width of the hidden fully connected layer.
        dropout: dropout before the head (training only).
    """

    def __init__(self, num_questions: int, hidden: int = 128, dropout: float = 0.2) -> None:
        super().__init__()
        if num_questions < 1:
            raise ValueError(f"num_questions must be >= 1, got {num_questions}")
        c = _CHANNELS
        self.features = nn.Sequential(_block(3, c[0], 2), _block(c[0], c[1], 2), _block(c[1], c[2], 2), _block(c[2], c[3], 2),
                                      _block(c[3], c[4], 1), nn.AdaptiveAvgPool2d((3, 4)))
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(c[4] * 12, hidden), nn.ReLU(inplace=True), nn.Dropout(dropout),
                                  nn.Linear(hidden, num_questions))
        self.num_questions = num_questions
        self.hidden = hidden

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) normalised images -> (N, Q) logits (p(yes) = sigmoid)."""
        return self.head(self.features(x))
