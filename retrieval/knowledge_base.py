"""The two databases together with their embedded FAISS indices: what retrieval searches."""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from retrieval.embedder import Embedder
from retrieval.index import EntryIndex
from retrieval.interpolate import database_ranges
from retrieval.lexical import LexicalIndex
from retrieval.lexicon import CATEGORY_WORDS, entry_action_class, object_synonyms
from retrieval.schema import SCHEMA_VERSION, GripperDatabase, ImpedanceDatabase

__all__ = ["KnowledgeBase", "TaskArrays", "build_knowledge_base", "database_version", "index_key"]


def database_version(impedance: ImpedanceDatabase, gripper: GripperDatabase) -> str:
    """Schema version and content hashes of both databases, as published in ``gain_set_t``.

    Example: ``"v1 impedance:3f9a0c1d2e4b gripper:77ab01c3d9e2"``.
    """
    return f"v{SCHEMA_VERSION} impedance:{impedance.content_sha256[:12]} gripper:{gripper.content_sha256[:12]}"


def index_key(impedance: ImpedanceDatabase, gripper: GripperDatabase, embedder_identity: str) -> str:
    """SHA-256 (hex) over both database contents and the embedding model's identity.

    A persisted index is valid only for exactly this key: any edit of a database (a description, a
    gain) or another model/weights changes it, and the index is rebuilt.
    """
    h = hashlib.sha256()
    for part in (f"schema:{SCHEMA_VERSION}", impedance.content_sha256, gripper.content_sha256, embedder_identity):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


@dataclass(frozen=True)
class TaskArrays:
    """Per-task-entry signals as arrays (built once; what the candidate set indexes).

    Attributes:
        class_names: the action classes present, sorted.
        class_ids: per entry, its class's position in ``class_names`` (-1: none), shape (n,).
        holds: per entry, whether an arm holds an object, shape (n,).
        fits: per category, whether the entry's arms may hold it (no categories listed = any), shape (n,).
        any_category: per entry, no arm lists categories (any object fits), shape (n,).
    """

    class_names: tuple[str, ...]
    class_ids: npt.NDArray[np.int64]
    holds: npt.NDArray[np.bool_]
    fits: dict[str, npt.NDArray[np.bool_]]
    any_category: npt.NDArray[np.bool_]


@dataclass(frozen=True)
class KnowledgeBase:
    """Databases plus indices.

    Attributes:
        impedance: the validated impedance database.
        gripper: the validated gripper database.
        task_index: stage-1 index, rows = impedance entry descriptions.
        gripper_index: stage-2 index, rows = gripper entry descriptions.
        embedder_identity: identity of the model that embedded the rows (queries must use it too).
        key: :func:`index_key` of all of the above.
    """

    impedance: ImpedanceDatabase
    gripper: GripperDatabase
    task_index: EntryIndex
    gripper_index: EntryIndex
    embedder_identity: str
    key: str

    @cached_property
    def task_lexical(self) -> LexicalIndex:
        """Stage-1 lexical index: every task's alias phrases (action verbs)."""
        return LexicalIndex.build([e.aliases for e in self.impedance.entries])

    @cached_property
    def gripper_own_lexical(self) -> LexicalIndex:
        """Every object's name, id words and database aliases (the task-context fallback of stage 2)."""
        return LexicalIndex.build([(e.name, e.id.replace("_", " "), *e.aliases) for e in self.gripper.entries])

    @cached_property
    def gripper_lexical(self) -> LexicalIndex:
        """Stage-2 lexical index: every object's own names and aliases widened by the general
        synonyms of :data:`retrieval.lexicon.OBJECT_SYNONYMS` (:func:`retrieval.lexicon.object_synonyms`)."""
        return LexicalIndex.build([(*own, *object_synonyms(own)) for e in self.gripper.entries
                                   for own in [(e.name, e.id.replace("_", " "), *e.aliases)]])

    @cached_property
    def gripper_category_lexical(self) -> LexicalIndex:
        """Per object, the material/property words of its category (:data:`retrieval.lexicon.CATEGORY_WORDS`):
        a weaker stage-2 signal than its names, and what names a category in stage 1."""
        return LexicalIndex.build([CATEGORY_WORDS.get(e.category, ()) for e in self.gripper.entries])

    @cached_property
    def task_classes(self) -> tuple[str | None, ...]:
        """Per task entry, its action class (:func:`retrieval.lexicon.entry_action_class`)."""
        return tuple(entry_action_class(e.aliases) for e in self.impedance.entries)

    @cached_property
    def task_class_sizes(self) -> dict[str, int]:
        """Entries per action class (:attr:`task_classes`)."""
        return dict(Counter(c for c in self.task_classes if c is not None))

    @cached_property
    def task_categories(self) -> tuple[frozenset[str] | None, ...]:
        """Per task entry, the categories its arms may hold (``None`` = any)."""
        return tuple(e.categories() for e in self.impedance.entries)

    @cached_property
    def task_holds(self) -> tuple[bool, ...]:
        """Per task entry, whether an arm holds an object (``gripper: "retrieve"``)."""
        return tuple(any(a.gripper == "retrieve" for a in e.arms) for e in self.impedance.entries)

    @cached_property
    def task_arrays(self) -> TaskArrays:
        """:attr:`task_classes`, :attr:`task_holds` and :attr:`task_categories` as arrays over the entries."""
        names = sorted(self.task_class_sizes)
        ids = np.array([-1 if c is None else names.index(c) for c in self.task_classes], dtype=np.int64)
        cats = sorted({c for cs in self.task_categories if cs is not None for c in cs} | set(CATEGORY_WORDS))
        fit = {c: np.array([cs is None or c in cs for cs in self.task_categories], dtype=bool) for c in cats}
        return TaskArrays(class_names=tuple(names), class_ids=ids, holds=np.array(self.task_holds, dtype=bool),
                          fits=fit, any_category=np.array([cs is None for cs in self.task_categories], dtype=bool))

    @cached_property
    def object_vocabulary(self) -> frozenset[str]:
        """Every word stem of the objects' names and aliases (masked out of the action query)."""
        return frozenset(stem for lex in (self.gripper_lexical, self.gripper_category_lexical)
                         for entry in lex.phrases for phrase in entry for stem in phrase)

    @cached_property
    def gain_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """:func:`retrieval.interpolate.database_ranges` of the impedance database (computed once)."""
        return database_ranges(self.impedance)

    @property
    def version(self) -> str:
        """:func:`database_version` of the databases."""
        return database_version(self.impedance, self.gripper)


def _rows(entries: tuple) -> tuple[list[str], list[int]]:  # type: ignore[type-arg]
    texts: list[str] = []
    owners: list[int] = []
    for i, entry in enumerate(entries):
        texts.extend(entry.descriptions)
        owners.extend([i] * len(entry.descriptions))
    return texts, owners


def build_knowledge_base(impedance: ImpedanceDatabase, gripper: GripperDatabase, embedder: Embedder) -> KnowledgeBase:
    """Embed every description of both databases and index them (exact ``IndexFlatIP`` at this size).

    Args:
        impedance: validated impedance database.
        gripper: validated gripper database.
        embedder: the model; queries must later be embedded with the same one.

    Returns:
        The knowledge base.
    """
    task_texts, task_owners = _rows(impedance.entries)
    grip_texts, grip_owners = _rows(gripper.entries)
    vectors = embedder.embed(task_texts + grip_texts)
    n = len(task_texts)
    return KnowledgeBase(
        impedance=impedance,
        gripper=gripper,
        task_index=EntryIndex.build(vectors[:n], task_owners),
        gripper_index=EntryIndex.build(vectors[n:], grip_owners),
        embedder_identity=embedder.identity,
        key=index_key(impedance, gripper, embedder.identity),
    )
