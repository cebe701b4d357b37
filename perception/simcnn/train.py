"""The training loop: masked binary cross-entropy per question, AdamW, cosine schedule, best-on-validation.

:func:`train_model` is the one loop used for both the sim training (``make train-perception``)
and fine-tuning on a user's labelled images (every question without an answer is masked out).
It is deterministic for a given ``TrainConfig.seed`` and thread count (torch CPU kernels).
Progress: a tqdm bar per epoch and one line per epoch (loss, validation loss and accuracy).
"""

from __future__ import annotations

import copy
import functools
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - torch's own convention

from perception.simcnn.augment import augment_batch_with_shift, normalise_batch
from perception.simcnn.network import KEYPOINT_STRIDE, SimCnn, decode_keypoints

__all__ = ["ArraySet", "TrainConfig", "TrainResult", "train_model"]


@dataclass(frozen=True)
class ArraySet:
    """Images and answers as arrays.

    Attributes:
        images: uint8 (N, H, W, 3), already at the network input size.
        target: float32 (N, Q), 1 = yes.
        mask: float32 (N, Q), 1 = the answer is known (counts in the loss).
        keypoints: float32 (N, K, 2) keypoint pixels (u, v) at the input size, NaN where an image has
            none; None: no keypoint labels.
    """

    images: np.ndarray
    target: np.ndarray
    mask: np.ndarray
    keypoints: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.images)
        if self.images.ndim != 4 or self.images.shape[3] != 3 or self.images.dtype != np.uint8:
            raise ValueError(f"images must be uint8 (N, H, W, 3), got {self.images.dtype} {self.images.shape}")
        if self.target.shape != self.mask.shape or len(self.target) != n:
            raise ValueError(f"target {self.target.shape} and mask {self.mask.shape} must both be ({n}, Q)")
        if self.keypoints is not None and (self.keypoints.ndim != 3 or len(self.keypoints) != n
                                           or self.keypoints.shape[2] != 2):
            raise ValueError(f"keypoints must be ({n}, K, 2), got {self.keypoints.shape}")


@dataclass(frozen=True)
class TrainConfig:
    """Training hyper-parameters.

    Attributes:
        epochs: passes over the training set.
        batch_size: images per step.
        lr: [1] peak AdamW learning rate (cosine decay to 2 % of it, one epoch of linear warm-up).
        weight_decay: AdamW weight decay.
        seed: torch / numpy seed (initialisation, shuffling, augmentation).
        max_shift_px: [px] augmentation shift.
        max_pos_weight: cap of the per-question positive weight (rare yes answers weigh more).
        threads: torch intra-op threads (None: torch's default).
        keypoint_weight: weight of the keypoint loss (heat-map cross-entropy + 2 x offset L1, in cells)
            against the question loss.
    """

    epochs: int = 30
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    seed: int = 0
    max_shift_px: int = 8
    max_pos_weight: float = 4.0
    threads: int | None = None
    keypoint_weight: float = 0.2

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError(f"bad training config: {self}")


@dataclass
class TrainResult:
    """What a run produced: the model (best validation epoch, or the last without validation) and its history."""

    model: SimCnn
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    seconds: float = 0.0


def _masked_loss(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, pos_weight: torch.Tensor) -> torch.Tensor:
    loss = F.binary_cross_entropy_with_logits(logits, target, pos_weight=pos_weight, reduction="none")
    return (loss * mask).sum() / mask.sum().clamp(min=1.0)


def _keypoint_loss(kmap: torch.Tensor, keypoints: torch.Tensor) -> torch.Tensor:
    """Heat-map cross-entropy at the target cell + 2 x L1 of the sub-cell offset there, mean over the
    labelled keypoints (0 when none); ``keypoints`` (N, K, 2) input pixels, NaN where unlabelled."""
    n, c, h, w = kmap.shape
    k = c // 3
    g = (keypoints + 0.5) / KEYPOINT_STRIDE  # continuous cell coordinates
    cell = torch.floor(g)
    ok = torch.isfinite(g).all(-1) & (cell[..., 0] >= 0) & (cell[..., 0] < w) & (cell[..., 1] >= 0) & (cell[..., 1] < h)
    if not bool(ok.any()):
        return kmap.sum() * 0.0
    b, j = torch.nonzero(ok, as_tuple=True)
    ix, iy = cell[b, j, 0].long(), cell[b, j, 1].long()
    heat = kmap[b, j].reshape(len(b), h * w)
    ce = F.cross_entropy(heat, iy * w + ix)
    off = kmap[:, k:].reshape(n, k, 2, h, w)[b, j, :, iy, ix]
    l1 = (off - (g[b, j] - cell[b, j])).abs().sum(-1).mean()
    return ce + 2.0 * l1


def _evaluate(model: SimCnn, data: ArraySet, pos_weight: torch.Tensor,
              keypoint_weight: float = 0.0) -> tuple[float, float, dict[str, float]]:
    """(mean masked loss (+ keypoint loss × weight), fraction of labelled answers right at 0.5,
    keypoint pixel errors: median and p95 [input px]) on ``data``."""
    model.eval()
    losses, right, total = [], 0.0, 0.0
    kp_losses, errors = [], []
    with torch.inference_mode():
        for i in range(0, len(data.images), 64):
            x = normalise_batch(torch.from_numpy(data.images[i:i + 64]))
            t, m = torch.from_numpy(data.target[i:i + 64]), torch.from_numpy(data.mask[i:i + 64])
            logits, kmap = model.forward_all(x)
            losses.append(float(_masked_loss(logits, t, m, pos_weight)) * float(m.sum()))
            right += float((((logits > 0).float() == t).float() * m).sum())
            total += float(m.sum())
            if kmap is not None and data.keypoints is not None:
                kp = torch.from_numpy(data.keypoints[i:i + 64])
                kp_losses.append(float(_keypoint_loss(kmap, kp)) * len(kp))
                uv, _ = decode_keypoints(kmap, model.num_keypoints)
                err = torch.linalg.norm(uv - kp, dim=-1)
                errors.extend(err[torch.isfinite(err)].tolist())
    loss = sum(losses) / max(total, 1.0)
    kp_stats: dict[str, float] = {}
    if kp_losses:
        loss += keypoint_weight * sum(kp_losses) / len(data.images)
        if errors:
            kp_stats = {"val_keypoint_error_px_median": float(np.median(errors)),
                        "val_keypoint_error_px_p95": float(np.percentile(errors, 95))}
    return loss, right / max(total, 1.0), kp_stats


def _pos_weight(train: ArraySet, max_pos_weight: float) -> torch.Tensor:
    """Per-question weight of a "yes" in the loss: sqrt(no / yes) answers, clipped to [1, max_pos_weight]."""
    pos = (train.target * train.mask).sum(0)
    neg = ((1 - train.target) * train.mask).sum(0)
    return torch.from_numpy(np.clip(np.sqrt(neg / np.maximum(pos, 1.0)), 1.0, max_pos_weight)).float()


def _lr_at(lr: float, steps_per_epoch: int, total_steps: int, step: int) -> float:
    """Learning rate at ``step``: linear warm-up over the first epoch, then cosine down to 2 %."""
    if step < steps_per_epoch:
        return lr * (step + 1) / steps_per_epoch
    frac = (step - steps_per_epoch) / max(1, total_steps - steps_per_epoch)
    return lr * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * frac)))


def _train_step(model: SimCnn, opt: torch.optim.Optimizer, train: ArraySet, idx: np.ndarray, gen: torch.Generator,
                *, pos_weight: torch.Tensor, max_shift_px: int, keypoint_weight: float = 0.0) -> float:
    """One optimiser step on the batch ``idx`` (augmented with ``gen``); returns its loss."""
    x, shift = augment_batch_with_shift(torch.from_numpy(train.images[idx]), gen, max_shift_px=max_shift_px)
    t, m = torch.from_numpy(train.target[idx]), torch.from_numpy(train.mask[idx])
    logits, kmap = model.forward_all(x)
    loss = _masked_loss(logits, t, m, pos_weight)
    if kmap is not None and train.keypoints is not None and keypoint_weight > 0:
        kp = torch.from_numpy(train.keypoints[idx]) + shift[:, None, :]
        loss = loss + keypoint_weight * _keypoint_loss(kmap, kp)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


def _initial_model(train: ArraySet, init: SimCnn | None) -> SimCnn:
    """A fresh network for ``train`` or a copy of ``init``, with a keypoint head when ``train`` has keypoints.

    Raises:
        ValueError: ``init`` answers another number of questions.
    """
    q = train.target.shape[1]
    k = 0 if train.keypoints is None else train.keypoints.shape[1]
    model = copy.deepcopy(init) if init is not None else SimCnn(q, num_keypoints=k)
    if k and model.num_keypoints != k:  # a model without the head (or another K): add it, keep the rest
        grown = SimCnn(q, hidden=model.hidden, num_keypoints=k)
        grown.load_state_dict(model.state_dict(), strict=False)
        model = grown
    if model.num_questions != q:
        raise ValueError(f"the model has {model.num_questions} outputs, the data {q} questions")
    return model


def train_model(train: ArraySet, config: TrainConfig, *, val: ArraySet | None = None, init: SimCnn | None = None,
                progress: bool = True, log: Callable[[str], None] | None = None) -> TrainResult:
    """Train a :class:`SimCnn` (from ``init``'s parameters when given: fine-tuning).

    Args:
        train: the training set.
        config: hyper-parameters.
        val: held-out set for model selection (lowest validation loss); None keeps the last epoch.
        init: a model to start from (copied, not modified).
        progress: show a tqdm bar per epoch (on stderr).
        log: called with one line per epoch (default: print to stdout).
    """
    from tqdm import tqdm

    log = log or (lambda line: print(line, flush=True))
    if config.threads is not None:
        torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    gen = torch.Generator().manual_seed(config.seed)
    model = _initial_model(train, init)
    pos_weight = _pos_weight(train, config.max_pos_weight)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    steps_per_epoch = math.ceil(len(train.images) / config.batch_size)
    lr_at = functools.partial(_lr_at, config.lr, steps_per_epoch, config.epochs * steps_per_epoch)
    result = TrainResult(model)
    best_loss, best_state = math.inf, copy.deepcopy(model.state_dict())
    t_start = time.monotonic()
    step = 0
    for epoch in range(1, config.epochs + 1):
        model.train()
        order = rng.permutation(len(train.images))
        bar = tqdm(range(steps_per_epoch), desc=f"epoch {epoch}/{config.epochs}", leave=False, file=sys.stderr,
                   disable=not progress, unit="batch")
        total_loss = 0.0
        for b in bar:
            idx = order[b * config.batch_size:(b + 1) * config.batch_size]
            if len(idx) < 2:  # batch norm needs two samples
                continue
            for g in opt.param_groups:
                g["lr"] = lr_at(step)
            loss = _train_step(model, opt, train, idx, gen, pos_weight=pos_weight, max_shift_px=config.max_shift_px,
                               keypoint_weight=config.keypoint_weight)
            step += 1
            total_loss += loss * len(idx)
            bar.set_postfix(loss=f"{loss:.3f}")
        row: dict[str, Any] = {"epoch": epoch, "train_loss": total_loss / len(train.images),
                               "seconds": time.monotonic() - t_start}
        line = f"epoch {epoch:3d}/{config.epochs}: train loss {row['train_loss']:.4f}"
        if val is not None:
            row["val_loss"], row["val_answer_accuracy"], kp_stats = _evaluate(model, val, pos_weight, config.keypoint_weight)
            row.update(kp_stats)
            line += f", val loss {row['val_loss']:.4f}, val answers right {100 * row['val_answer_accuracy']:.2f} %"
            if kp_stats:
                line += (f", keypoints {kp_stats['val_keypoint_error_px_median']:.2f} / "
                         f"{kp_stats['val_keypoint_error_px_p95']:.2f} px (median / p95)")
            if row["val_loss"] < best_loss:
                best_loss, best_state, result.best_epoch = row["val_loss"], copy.deepcopy(model.state_dict()), epoch
                line += " *"
        log(line + f"  ({row['seconds']:.0f} s)")
        result.history.append(row)
    if val is not None:
        model.load_state_dict(best_state)
    else:
        result.best_epoch = config.epochs
    model.eval()
    result.seconds = time.monotonic() - t_start
    return result
