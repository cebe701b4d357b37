"""Exceptions of the retrieval package: one root, :class:`RetrievalError`."""

from __future__ import annotations

__all__ = ["DatabaseError", "EmbedderError", "IndexStoreError", "RetrievalError"]


class RetrievalError(Exception):
    """Root of every error the retrieval package raises on purpose."""


class DatabaseError(RetrievalError):
    """A JSON database (or a case file) is invalid.

    The message always names the file, the entry and the field, e.g.
    ``impedance_db.json: entry 'grasp_soft' (index 5): field 'arms.right.K[2]': -1.0 is negative``.
    Nothing is published from a database that raised this.
    """

    def __init__(self, file: str, entry: str | None, field: str | None, problem: str) -> None:
        self.file = file
        self.entry = entry
        self.field = field
        self.problem = problem
        where = file
        if entry is not None:
            where += f": entry {entry}"
        if field is not None:
            where += f": field {field!r}"
        super().__init__(f"{where}: {problem}")


class EmbedderError(RetrievalError):
    """The embedding model could not be loaded or returned unusable vectors."""


class IndexStoreError(RetrievalError):
    """A persisted FAISS index could not be read or written."""
