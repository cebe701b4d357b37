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

from perception.simcnn.augment import augment_batch, normalise_batch
from perception.simcnn.network import SimCnn

__all__ = ["ArraySet", "TrainConfig", "TrainResult", "train_model"]


@dataclass(frozen=True)
class ArraySet:
    """Images and answers as arrays.

    Attributes:
        images: uint8 (N, H, W, 3), already at the network input size.
        target: float32 (N, Q), 1 = yes.
        mask: float32 (N, Q), 1 = the answer is known (counts in the loss).
    """

    images: np.ndarray
    target: np.ndarray
    mask: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.images)
        if self.images.ndim != 4 or self.images.shape[3] != 3 or self.images.dtype != np.uint8:
            raise ValueError(f"images must be uint8 (N, H, W, 3), got {self.images.dtype} {self.images.shape}")
        if self.target.shape != self.mask.shape or len(self.target) != n:
            raise ValueError(f"target {self.target.shape} and mask {self.mask.shape} must both be ({n}, Q)")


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
    """

    epochs: int = 30
    batch_size: int = 32
    lr: float = 3e-3
    weight_decay: float = 1e-4
    seed: int = 0
    max_shift_px: int = 8
    max_pos_weight: float = 4.0
    threads: int | None = None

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


def _evaluate(model: SimCnn, data: ArraySet, pos_weight: torch.Tensor) -> tuple[float, float]:
    """(mean masked loss, fraction of labelled answers right at 0.5) on ``data``."""
    model.eval()
    losses, right, total = [], 0.0, 0.0
    with torch.inference_mode():
        for i in range(0, len(data.images), 64):
            x = normalise_batch(torch.from_numpy(data.images[i:i + 64]))
            t, m = torch.from_numpy(data.target[i:i + 64]), torch.from_numpy(data.mask[i:i + 64])
            logits = model(x)
            losses.append(float(_masked_loss(logits, t, m, pos_weight)) * float(m.sum()))
            right += float((((logits > 0).float() == t).float() * m).sum())
            total += float(m.sum())
    return sum(losses) / max(total, 1.0), right / max(total, 1.0)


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
                *, pos_weight: torch.Tensor, max_shift_px: int) -> float:
    """One optimiser step on the batch ``idx`` (augmented with ``gen``); returns its loss."""
    x = augment_batch(torch.from_numpy(train.images[idx]), gen, max_shift_px=max_shift_px)
    t, m = torch.from_numpy(train.target[idx]), torch.from_numpy(train.mask[idx])
    loss = _masked_loss(model(x), t, m, pos_weight)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    return float(loss.detach())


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
    q = train.target.shape[1]
    model = copy.deepcopy(init) if init is not None else SimCnn(q)
    if model.num_questions != q:
        raise ValueError(f"the model has {model.num_questions} outputs, the data {q} questions")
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
            loss = _train_step(model, opt, train, idx, gen, pos_weight=pos_weight, max_shift_px=config.max_shift_px)
            step += 1
            total_loss += loss * len(idx)
            bar.set_postfix(loss=f"{loss:.3f}")
        row: dict[str, Any] = {"epoch": epoch, "train_loss": total_loss / len(train.images),
                               "seconds": time.monotonic() - t_start}
        line = f"epoch {epoch:3d}/{config.epochs}: train loss {row['train_loss']:.4f}"
        if val is not None:
            row["val_loss"], row["val_answer_accuracy"] = _evaluate(model, val, pos_weight)
            line += f", val loss {row['val_loss']:.4f}, val answers right {100 * row['val_answer_accuracy']:.2f} %"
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
