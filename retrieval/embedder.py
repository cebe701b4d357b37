"""The narrow interface between retrieval logic and an embedding model.

Retrieval only needs ``embed(texts) -> unit-norm float32 rows`` plus an identity string that
changes whenever the vectors would (it is part of the persisted index's hash). The production
implementation is :class:`retrieval.st_embedder.SentenceTransformerEmbedder` (all-MiniLM-L6-v2);
:class:`retrieval.hashing_embedder.HashingEmbedder` is a tiny deterministic stand-in for unit tests
of the pure logic.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from retrieval.errors import EmbedderError

__all__ = ["Embedder", "normalize_rows"]


@runtime_checkable
class Embedder(Protocol):
    """Text -> unit-norm vectors.

    Attributes:
        dim: vector dimension.
        identity: string that identifies the model and its weights (hashed into the index key).
    """

    dim: int
    identity: str

    def embed(self, texts: Sequence[str]) -> npt.NDArray[np.float32]:
        """Embed ``texts``.

        Returns:
            Array of shape (len(texts), dim), float32, C-contiguous, every row of L2 norm 1.
        """
        ...


def normalize_rows(vectors: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """L2-normalize each row, so that inner product = cosine similarity.

    Args:
        vectors: array of shape (n, dim).

    Returns:
        float32 C-contiguous array of shape (n, dim) with unit rows.

    Raises:
        EmbedderError: a row is zero or not finite (a model that returns that is broken).
    """
    out = np.ascontiguousarray(np.asarray(vectors, dtype=np.float32))
    if out.ndim != 2:
        raise EmbedderError(f"expected a 2-D array of vectors, got shape {out.shape}")
    norms = np.linalg.norm(out, axis=1, keepdims=True)
    if not np.all(np.isfinite(out)) or np.any(norms <= 1e-12):
        raise EmbedderError("embedding model returned a zero or non-finite vector")
    return np.ascontiguousarray(out / norms, dtype=np.float32)
