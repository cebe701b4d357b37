"""Training-time augmentation on a uint8 image batch: light photometric jitter and a small shift.

No flips: left and right are part of the questions. The simulator already randomises lighting,
colours, camera pose and object placement per seed; this only adds what one render cannot
(a few pixels of shift, exposure, sensor noise).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F  # noqa: N812 - torch's own convention

from perception.simcnn.preprocess import MEAN, STD

__all__ = ["augment_batch", "augment_batch_with_shift", "normalise_batch"]


def normalise_batch(images: torch.Tensor) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> normalised float32 (N, 3, H, W), exactly as at inference."""
    return (images.permute(0, 3, 1, 2).float() / 255.0 - MEAN) / STD


def augment_batch(images: torch.Tensor, gen: torch.Generator, *, max_shift_px: int = 8) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> augmented, normalised float32 (N, 3, H, W).

    Per image: brightness x U(0.75, 1.25), contrast x U(0.8, 1.2), per-channel gain x U(0.92, 1.08),
    a shift of up to ``max_shift_px`` px in x and y (edge pixels repeated), Gaussian noise (sigma 0.02).
    """
    return augment_batch_with_shift(images, gen, max_shift_px=max_shift_px)[0]


def augment_batch_with_shift(images: torch.Tensor, gen: torch.Generator, *,
                             max_shift_px: int = 8) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`augment_batch` and the shift it applied, (N, 2) [px] (x, y): image content at pixel
    (u, v) moved to (u + shift_x, v + shift_y), so keypoint targets move with it."""
    n, h, w, _ = images.shape
    shift = torch.zeros(n, 2)
    x = images.permute(0, 3, 1, 2).float() / 255.0

    def u(lo: float, hi: float, *shape: int) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(*shape, generator=gen)

    mean = x.mean(dim=(1, 2, 3), keepdim=True)
    x = (x - mean) * u(0.8, 1.2, n, 1, 1, 1) + mean
    x = x * u(0.75, 1.25, n, 1, 1, 1) * u(0.92, 1.08, n, 3, 1, 1)
    if max_shift_px > 0:
        s = max_shift_px
        padded = F.pad(x, (s, s, s, s), mode="replicate")
        dx = torch.randint(0, 2 * s + 1, (n,), generator=gen)
        dy = torch.randint(0, 2 * s + 1, (n,), generator=gen)
        x = torch.stack([padded[i, :, int(dy[i]):int(dy[i]) + h, int(dx[i]):int(dx[i]) + w] for i in range(n)])
        shift = torch.stack([s - dx, s - dy], dim=1).float()
    x = x + 0.02 * torch.randn(x.shape, generator=gen)
    return (x.clamp(0.0, 1.0) - MEAN) / STD, shift
