"""``simcnn``: a small CNN trained on simulator renders answers every tree question from pixels.

It reads only the image (never the scene description): ``is_oracle`` is false. One forward
pass gives p(yes) for every question of the tree at once; the walk then asks question by question
as with a VLM, and each answer is that question's p(yes) through the uncertainty band
(:class:`perception.simcnn.band.UncertaintyBand`): a probability inside the band is UNKNOWN, which
ends the walk in the ``"unknown"`` label. ``name`` is ``simcnn:<content hash of the weights>``.
Its keypoint head gives, per arm, the pixel of the footprint centre of the object the task lays that
arm out from (:meth:`SimCnnBackend.locate`, :mod:`perception.localise`).

The model was trained on simulator renders only (see ``perception/data/simcnn/MODEL_CARD.md``);
it says nothing about real camera images until fine-tuned on them.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from perception.backends.base import Backend, BackendAnswer, Observation, elapsed_ms_since
from perception.errors import BackendError
from perception.localise import Localisation, from_footprint_pixel
from perception.simcnn.band import DEFAULT_BAND, UncertaintyBand
from perception.simcnn.network import decode_keypoints
from perception.simcnn.preprocess import INPUT_HEIGHT, INPUT_WIDTH, to_input_array
from perception.simcnn.weights import DEFAULT_WEIGHTS, load_weights
from perception.tree import Leaf, Question

__all__ = ["SIMCNN_PREFIX", "SimCnnBackend"]

SIMCNN_PREFIX = "simcnn"
_log = logging.getLogger(__name__)


class SimCnnBackend(Backend):
    """Answers from the image with the trained network.

    Args:
        weights: weights file (or a folder holding ``simcnn.pt``); default: the committed model.
        band: the uncertainty band.
        threads: torch intra-op threads (None: leave torch's setting alone).
        min_keypoint_confidence: a keypoint whose confidence (softmax mass around its peak) is below
            this gives no object estimate.

    Raises:
        BackendUnavailableError: the weights cannot be loaded.
    """

    is_oracle = False

    def __init__(self, weights: str | Path | None = None, *, band: UncertaintyBand = DEFAULT_BAND,
                 threads: int | None = None, min_keypoint_confidence: float = 0.3) -> None:
        if threads is not None:
            torch.set_num_threads(int(threads))
        self.loaded = load_weights(Path(weights) if weights else DEFAULT_WEIGHTS)
        self.band = band
        self.name = f"{SIMCNN_PREFIX}:{self.loaded.content_hash}"
        self._index = {q: i for i, q in enumerate(self.loaded.question_ids)}
        self._last_image: Image.Image | None = None
        self._last_p: np.ndarray | None = None
        self._last_kp: np.ndarray | None = None
        self._last_conf: np.ndarray | None = None
        self.min_keypoint_confidence = float(min_keypoint_confidence)
        # [input px] 1-sigma keypoint error: the model's validation p95 / 2 (its card), else 2 px
        self.keypoint_sigma_px = float(self.loaded.keypoint_error_px.get("p95", 4.0)) / 2.0
        _log.info("simcnn %s (%s): %d questions, tree %s, uncertainty band %s; trained on simulator renders only",
                  self.loaded.content_hash, self.loaded.path, len(self._index), self.loaded.tree_version, band)

    def probabilities(self, image: Image.Image) -> np.ndarray:
        """p(yes) of every question (model order, ``loaded.question_ids``), shape (Q,), for ``image``.

        The last image's result is kept: a tree walk on one observation runs the network once.
        """
        return self._forward(image)[0]

    def _forward(self, image: Image.Image) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """p(yes) (Q,), keypoint pixels at the input size (K, 2) and confidences (K,) of ``image`` (the
        last image's kept); the keypoints are None for a model without the head."""
        if image is self._last_image and self._last_p is not None:
            return self._last_p, self._last_kp, self._last_conf
        x = torch.from_numpy(to_input_array(image)).unsqueeze(0)
        model = self.loaded.model
        with torch.inference_mode():
            logits, kmap = model.forward_all(x)
            p = torch.sigmoid(logits)[0].numpy().astype(np.float64)
            kp = conf = None
            if kmap is not None:
                uv, c = decode_keypoints(kmap, model.num_keypoints)
                kp, conf = uv[0].numpy().astype(np.float64), c[0].numpy().astype(np.float64)
        self._last_image, self._last_p, self._last_kp, self._last_conf = image, p, kp, conf
        return p, kp, conf

    def locate(self, observation: Observation, leaf: Leaf) -> Localisation:
        """Each object's footprint pixel from the keypoint head (the keypoint of the object's arm), then
        its ray through the table height (:func:`perception.localise.from_footprint_pixel`). A keypoint
        below ``min_keypoint_confidence`` gives no estimate (the reason says so)."""
        if not leaf.locate:
            return Localisation()
        if observation.image is None or observation.camera is None:
            return Localisation((), "no image with a camera pose and depth (HEAD_CAMERA_DEPTH) to localise from")
        _, kp, conf = self._forward(observation.image)
        if kp is None or conf is None:
            return Localisation((), f"{self.name} has no keypoint head (retrain with `make train-perception`)")
        cam = observation.camera
        sx, sy = cam.width / INPUT_WIDTH, cam.height / INPUT_HEIGHT
        found, reasons = [], []
        for spec in leaf.locate:
            if spec.arm >= len(kp):
                reasons.append(f"no keypoint for arm {spec.arm}")
                continue
            c = float(conf[spec.arm])
            if c < self.min_keypoint_confidence:
                reasons.append(f"{spec.words}: keypoint confidence {c:.2f} below {self.min_keypoint_confidence:.2f}")
                continue
            u, v = (float(kp[spec.arm, 0]) + 0.5) * sx - 0.5, (float(kp[spec.arm, 1]) + 0.5) * sy - 0.5
            est, why = from_footprint_pixel(spec, u, v, cam, confidence=c, sigma_px=self.keypoint_sigma_px * sx,
                                            method=f"{SIMCNN_PREFIX}-keypoint+table-plane")
            if est is None:
                reasons.append(why)
            else:
                found.append(est)
        return Localisation(tuple(found), "; ".join(reasons))

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        """p(yes) of ``question`` from the image, through the band (``instruction`` is ignored).

        Raises:
            BackendError: no image, or a question the model was not trained on.
        """
        return self.ask_batch(observation, [question], instruction)[0]

    def ask_batch(self, observation: Observation, questions: Sequence[Question], instruction: str = "") -> list[BackendAnswer]:
        """All ``questions`` from one forward pass (its time is split evenly over them)."""
        t0 = time.perf_counter()
        if observation.image is None:
            raise BackendError(f"{self.name}: no image to answer from")
        missing = [q.id for q in questions if q.id not in self._index]
        if missing:
            raise BackendError(f"{self.name}: the model has no output for {missing} (trained on tree "
                               f"{self.loaded.tree_version}; retrain with `make train-perception`)")
        p_all = self.probabilities(observation.image)
        per_q = elapsed_ms_since(t0) / max(1, len(questions))
        out = []
        for q in questions:
            p = float(p_all[self._index[q.id]])
            answer = self.band.answer(p)
            word = answer.name.lower()
            raw = f"{word} (p={p:.3f}" + (f" inside the uncertainty band {self.band})" if word == "unknown" else ")")
            out.append(BackendAnswer(answer, raw, p, per_q))
        return out
