"""A tiny deterministic bag-of-words embedder, for unit tests of the retrieval logic only.

Each lower-cased word is hashed (CRC-32) into one of ``dim`` buckets with a sign; the sum is
normalized. Texts that share words get high cosine similarity, texts that share none get ~0.
No model, no torch import, microseconds per text. Never used in production.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from retrieval.embedder import normalize_rows

__all__ = ["HashingEmbedder"]

_WORD = re.compile(r"[a-z0-9]+")


class HashingEmbedder:
    """Signed feature hashing of words (implements :class:`retrieval.embedder.Embedder`).

    Args:
        dim: vector dimension (number of hash buckets).
    """

    def __init__(self, dim: int = 256) -> None:
        self.dim = dim
        self.identity = f"hashing-bow:dim={dim}:v1"

    def embed(self, texts: Sequence[str]) -> npt.NDArray[np.float32]:
        """Embed ``texts`` (see :meth:`retrieval.embedder.Embedder.embed`)."""
        out = np.zeros((len(texts), self.dim), dtype=np.float32)
        for row, text in enumerate(texts):
            words = _WORD.findall(text.lower()) or ["<empty>"]
            for word in words:
                h = zlib.crc32(word.encode())
                out[row, h % self.dim] += 1.0 if (h >> 16) & 1 else -1.0
            if not np.any(out[row]):
                out[row, 0] = 1.0  # words cancelled out exactly: keep the row non-zero
        return normalize_rows(out)
