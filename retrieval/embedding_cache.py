"""An embedding cache in front of any :class:`retrieval.embedder.Embedder`.

Perception's question tree ends in a fixed set of labels, so the retrieval process sees the same
few texts (a label, and per arm the scenario description + label) again and again. The cache maps
text -> vector for the texts already embedded; only texts not seen before reach the model.

The cache never changes a vector: it returns exactly the row the wrapped embedder produced for that
text (read-only copies), and its ``identity`` is the wrapped one's, so an index built through it is
the index built without it. That holds bit for bit when the wrapped embedder's vector of a text does
not depend on the batch it came in (true for :class:`retrieval.onnx_embedder.OnnxEmbedder`).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from retrieval.embedder import Embedder

__all__ = ["CachingEmbedder"]


class CachingEmbedder:
    """Least-recently-used text -> vector cache (implements :class:`retrieval.embedder.Embedder`).

    Args:
        inner: the embedder that computes vectors for texts not in the cache.
        max_entries: texts kept; the least recently used is dropped beyond that.

    Attributes:
        hits: texts answered from the cache.
        misses: texts sent to ``inner``.
    """

    def __init__(self, inner: Embedder, max_entries: int = 4096) -> None:
        if max_entries < 1:
            raise ValueError(f"max_entries must be >= 1, got {max_entries}")
        self.inner = inner
        self.dim = inner.dim
        self.identity = inner.identity
        self.max_entries = max_entries
        self.hits = self.misses = 0
        self._cache: OrderedDict[str, npt.NDArray[np.float32]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._cache)

    def clear(self) -> None:
        """Forget every cached text (the counters stay)."""
        self._cache.clear()

    def embed(self, texts: Sequence[str]) -> npt.NDArray[np.float32]:
        """Embed ``texts`` (see :meth:`retrieval.embedder.Embedder.embed`); unseen texts in one call to ``inner``."""
        missing = list(dict.fromkeys(t for t in texts if t not in self._cache))
        if missing:
            vectors = self.inner.embed(missing)
            for text, row in zip(missing, vectors, strict=True):
                kept = row.copy()
                kept.flags.writeable = False
                self._cache[text] = kept
        out = np.empty((len(texts), self.dim), dtype=np.float32)
        for i, text in enumerate(texts):
            out[i] = self._cache[text]
            self._cache.move_to_end(text)
        self.misses += len(missing)
        self.hits += len(texts) - len(missing)
        while len(self._cache) > self.max_entries:
            self._cache.popitem(last=False)
        return out
