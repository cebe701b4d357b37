"""The network: a small CNN with batch norm, image -> one yes-logit per tree question.

Input (N, 3, 144, 192) normalised RGB (:mod:`perception.simcnn.preprocess`); five 3x3 conv
blocks (conv, batch norm, ReLU; the first four with stride 2) take it to (N, 96, 9, 12); an
average pool to a 3 x 4 grid keeps *where* things are (the left / right hand questions depend on
it, a global pool would lose it); a hidden layer and a linear head give (N, Q) logits. About 0.25 M
parameters (~1 MB as float32), ~25 MFLOP per image.

With ``num_keypoints`` K > 0 a keypoint head sits beside the question head: the stride-16 features
(projected, upsampled x4) added to the stride-4 ones of the second block, one 3x3 conv, then per
keypoint a heat-map logit and a sub-cell offset (x, y) on the stride-4 grid (36 x 48 cells of 4 x 4
input pixels). :func:`decode_keypoints` turns them into pixels: the arg-max cell plus its offset,
and a confidence (the softmax mass of the 3 x 3 cells around it).
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["KEYPOINT_STRIDE", "SimCnn", "decode_keypoints"]

_CHANNELS = (16, 32, 48, 64, 96)
KEYPOINT_STRIDE = 4  # [input px] per keypoint-grid cell
_KP_WIDTH = 32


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

    def __init__(self, num_questions: int, hidden: int = 128, dropout: float = 0.2, num_keypoints: int = 0) -> None:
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
        self.num_keypoints = int(num_keypoints)
        if self.num_keypoints > 0:
            k = self.num_keypoints
            self.kp_lateral = nn.Conv2d(c[1], _KP_WIDTH, 1)
            self.kp_top = nn.Conv2d(c[4], _KP_WIDTH, 1)
            self.kp_mix = _block(_KP_WIDTH, _KP_WIDTH, 1)
            self.kp_out = nn.Conv2d(_KP_WIDTH, 3 * k, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) normalised images -> (N, Q) logits (p(yes) = sigmoid)."""
        return self.head(self.features(x))

    def forward_all(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(N, 3, H, W) -> question logits (N, Q) and the keypoint map (N, 3K, H/4, W/4) (None without a head):
        channels [0, K) heat-map logits, [K, 3K) offsets (x then y per keypoint, in cells)."""
        f = self.features
        s4 = f[1](f[0](x))
        s16 = f[4](f[3](f[2](s4)))
        logits = self.head(f[5](s16))
        if self.num_keypoints == 0:
            return logits, None
        top = nn.functional.interpolate(self.kp_top(s16), size=s4.shape[-2:], mode="bilinear", align_corners=False)
        return logits, self.kp_out(self.kp_mix(self.kp_lateral(s4) + top))


def decode_keypoints(kmap: torch.Tensor, num_keypoints: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Keypoint map (N, 3K, h, w) -> pixels (N, K, 2) (u, v at the input size) and confidences (N, K).

    The pixel is the arg-max cell's centre moved by its predicted offset; the confidence the softmax
    probability mass of the 3 x 3 cells around the arg-max.
    """
    n, _, h, w = kmap.shape
    k = num_keypoints
    heat = kmap[:, :k].reshape(n, k, h * w)
    prob = torch.softmax(heat, dim=-1).reshape(n, k, h, w)
    idx = heat.argmax(dim=-1)
    iy, ix = idx // w, idx % w
    off = kmap[:, k:].reshape(n, k, 2, h, w)
    b = torch.arange(n)[:, None].expand(n, k)
    j = torch.arange(k)[None, :].expand(n, k)
    ox, oy = off[b, j, 0, iy, ix], off[b, j, 1, iy, ix]
    u = (ix.float() + ox.clamp(0.0, 1.0)) * KEYPOINT_STRIDE - 0.5
    v = (iy.float() + oy.clamp(0.0, 1.0)) * KEYPOINT_STRIDE - 0.5
    pooled = nn.functional.avg_pool2d(prob.reshape(n * k, 1, h, w), 3, stride=1, padding=1, count_include_pad=True) * 9
    conf = pooled.reshape(n, k, h * w).gather(-1, idx.unsqueeze(-1)).squeeze(-1)
    return torch.stack([u, v], dim=-1), conf
