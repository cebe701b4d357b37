"""The weights file: network parameters plus what is needed to use them, and its content hash.

One ``torch.save`` dict (loaded with ``weights_only=True``: no pickled code runs)::

    {"format": "hvlm.simcnn", "format_version": 1, "question_ids": [...], "tree_version": "...",
     "input_size": [192, 144], "hidden": 128, "num_keypoints": 2, "state_dict": {...}}

(``num_keypoints`` 0 or absent: no keypoint head, the model localises nothing.)

The content hash (first 12 hex digits of the file's SHA-256) names the model in
``task_label_t.backend`` (``simcnn:<hash>``) and in the model card.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Final

import torch

from perception.errors import BackendUnavailableError
from perception.simcnn.network import SimCnn
from perception.simcnn.preprocess import INPUT_HEIGHT, INPUT_WIDTH

__all__ = ["DEFAULT_WEIGHTS", "FORMAT", "LoadedModel", "content_hash", "load_weights", "save_weights"]

FORMAT: Final = "hvlm.simcnn"
FORMAT_VERSION: Final = 1
DEFAULT_WEIGHTS: Final = Path(str(resources.files("perception") / "data" / "simcnn" / "simcnn.pt"))


@dataclass(frozen=True)
class LoadedModel:
    """A network in eval mode and its metadata.

    Attributes:
        model: the network (eval mode).
        question_ids: output order, one per logit.
        tree_version: the question tree it was trained against.
        content_hash: 12 hex digits of the file's SHA-256.
        path: where it came from.
        keypoint_error_px: the keypoint head's validation pixel errors at the input size
            (``"median"``, ``"p95"``), empty when unknown.
    """

    model: SimCnn
    question_ids: tuple[str, ...]
    tree_version: str
    content_hash: str
    path: Path
    keypoint_error_px: dict[str, float] = field(default_factory=dict)


def content_hash(data: bytes) -> str:
    """First 12 hex digits of the SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()[:12]


def save_weights(model: SimCnn, question_ids: list[str], tree_version: str, path: Path, *,
                 keypoint_error_px: dict[str, float] | None = None) -> str:
    """Write ``model`` to ``path`` (with its keypoint validation errors, when given); returns the
    content hash of the file written."""
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "question_ids": list(question_ids),
           "tree_version": tree_version, "input_size": [INPUT_WIDTH, INPUT_HEIGHT], "hidden": model.hidden,
           "num_keypoints": model.num_keypoints, "keypoint_error_px": dict(keypoint_error_px or {}),
           "state_dict": state}
    buf = io.BytesIO()
    torch.save(doc, buf)
    data = buf.getvalue()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return content_hash(data)


def load_weights(path: Path = DEFAULT_WEIGHTS) -> LoadedModel:
    """Load a weights file written by :func:`save_weights`.

    Raises:
        BackendUnavailableError: missing / unreadable file, wrong format, or parameters that do not fit.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "simcnn.pt"
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise BackendUnavailableError(f"simcnn: cannot read weights {path}: {exc.strerror or exc} "
                                      "(run `make train-perception` to make them)") from None
    try:
        doc: Any = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for a corrupt file; all mean "not a weights file"
        raise BackendUnavailableError(f"simcnn: {path} is not a loadable weights file: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
        raise BackendUnavailableError(f"simcnn: {path} is not a {FORMAT} v{FORMAT_VERSION} weights file")
    if list(doc.get("input_size", [])) != [INPUT_WIDTH, INPUT_HEIGHT]:
        raise BackendUnavailableError(f"simcnn: {path} was trained at input size {doc.get('input_size')}, "
                                      f"this code feeds {[INPUT_WIDTH, INPUT_HEIGHT]}")
    qids = tuple(str(q) for q in doc["question_ids"])
    model = SimCnn(len(qids), hidden=int(doc["hidden"]), num_keypoints=int(doc.get("num_keypoints", 0)))
    try:
        model.load_state_dict(doc["state_dict"])
    except RuntimeError as exc:
        raise BackendUnavailableError(f"simcnn: {path}: parameters do not fit the network: {exc}") from None
    model.eval()
    errors = {str(k): float(v) for k, v in dict(doc.get("keypoint_error_px", {})).items()}
    return LoadedModel(model, qids, str(doc["tree_version"]), content_hash(data), path, errors)
