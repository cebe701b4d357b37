"""Task label -> impedance gains + gripper angles: the paper's two-stage FAISS retrieval (RAG) step.

Data flow: ``task_label_t`` (perception) -> :func:`retrieval.retriever.retrieve` (stage 1: label ->
impedance entry; stage 2: scenario + label -> gripper entry per arm; below the similarity floor ->
flagged conservative default) -> ``gain_set_t`` (rt_controller). Databases: ``retrieval/data/``,
schema in ``retrieval/SCHEMA.md``. CLI: ``python -m retrieval --help``.

This package import is light: sentence-transformers (~7 s to import) is loaded only by
:class:`retrieval.st_embedder.SentenceTransformerEmbedder`.
"""

from __future__ import annotations

from retrieval.errors import DatabaseError, EmbedderError, IndexStoreError, RetrievalError

__all__ = ["DatabaseError", "EmbedderError", "IndexStoreError", "RetrievalError"]
