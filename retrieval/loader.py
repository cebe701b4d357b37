"""Load databases, model and index in one call (what the CLI and the process do at start)."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import faiss

from retrieval.database import DEFAULT_GRIPPER_DB, DEFAULT_IMPEDANCE_DB, load_gripper_db, load_impedance_db
from retrieval.defaults import GRIPPER_FLOOR, INTERP_FLOOR, OOD_FLOOR
from retrieval.embedder import Embedder
from retrieval.embedding_cache import CachingEmbedder
from retrieval.onnx_embedder import DEFAULT_ONNX_DIR, OnnxEmbedder, onnx_available
from retrieval.retriever import RetrievalOptions, Retriever
from retrieval.store import DEFAULT_INDEX_DIR, load_or_build

__all__ = ["EMBEDDER_CHOICES", "WARM_UP_LABEL", "LoadReport", "RetrieverConfig", "load_embedder", "load_retriever",
           "warm_up"]

log = logging.getLogger(__name__)

EMBEDDER_CHOICES = ("auto", "onnx", "sentence-transformers")
#: What :func:`warm_up` asks: both stages, two arms (so both batch shapes of the model run once).
WARM_UP_LABEL = "place the sauce bottle with the left hand and the egg with the right hand"


@dataclass(frozen=True, kw_only=True)
class RetrieverConfig:
    """Where everything comes from.

    Attributes:
        impedance_db: impedance database file.
        gripper_db: gripper database file.
        model_path: sentence-transformers model folder; ``None`` = offline all-MiniLM-L6-v2.
        index_dir: persisted index folder.
        ood_floor: stage-1 floor [fused action score].
        gripper_floor: stage-2 floor [fused score]: below it an arm gets no gripper entry.
        interpolate: blend validated entries when no task passes the floor (off by default).
        interp_floor: lowest stage-1 score that takes part in a blend.
        force_rebuild: rebuild the index even if it is current.
        threads: CPU threads for the embedding model and FAISS (search), process-wide; ``None`` keeps
            the libraries' defaults. 1 by default: single queries gain little from more, and a
            shared machine makes multi-threaded tails long (see ``SentenceTransformerEmbedder``).
        model_threads: ONNX Runtime intra-op threads of the embedding model (one batched run per
            call, its matrix products split over them; threads never spin). ``threads`` still sets
            FAISS, and sentence-transformers uses ``threads``.
        embedder: ``"onnx"`` (ONNX Runtime, no torch: :mod:`retrieval.onnx_embedder`),
            ``"sentence-transformers"`` (torch, the reference) or ``"auto"``: ONNX when the exported
            graph is present, else sentence-transformers with a warning.
        onnx_dir: folder of the exported graph.
        cache_entries: embedding cache size [texts] (:mod:`retrieval.embedding_cache`); 0 = no cache.
    """

    impedance_db: Path = DEFAULT_IMPEDANCE_DB
    gripper_db: Path = DEFAULT_GRIPPER_DB
    model_path: Path | None = None
    index_dir: Path = DEFAULT_INDEX_DIR
    ood_floor: float = OOD_FLOOR
    gripper_floor: float = GRIPPER_FLOOR
    interpolate: bool = False
    interp_floor: float = INTERP_FLOOR
    force_rebuild: bool = False
    threads: int | None = 1
    model_threads: int = 2
    embedder: str = "auto"
    onnx_dir: Path = DEFAULT_ONNX_DIR
    cache_entries: int = 4096

    def __post_init__(self) -> None:
        if self.embedder not in EMBEDDER_CHOICES:
            raise ValueError(f"embedder must be one of {EMBEDDER_CHOICES}, got {self.embedder!r}")
        if self.cache_entries < 0:
            raise ValueError(f"cache_entries must be >= 0, got {self.cache_entries}")
        if self.model_threads < 1:
            raise ValueError(f"model_threads must be >= 1, got {self.model_threads}")


@dataclass(frozen=True)
class LoadReport:
    """What loading did.

    Attributes:
        rebuilt: the index was (re)built rather than loaded.
        model_s: [s] time to import and load the model.
        index_s: [s] time to validate databases and load/build the index.
    """

    rebuilt: bool
    model_s: float
    index_s: float


def load_embedder(config: RetrieverConfig) -> Embedder:
    """The embedder ``config`` selects, behind the embedding cache (unless ``cache_entries`` is 0).

    Raises:
        EmbedderError: the model (or the exported graph, for ``"onnx"``) cannot be loaded.
    """
    kind = config.embedder
    if kind == "auto":
        kind = "onnx" if onnx_available(config.onnx_dir) else "sentence-transformers"
        if kind != "onnx":
            log.warning("no exported ONNX model at %s (make setup): falling back to sentence-transformers (torch)",
                        config.onnx_dir)
    embedder: Embedder
    if kind == "onnx":
        embedder = OnnxEmbedder(config.model_path, config.onnx_dir, num_threads=config.model_threads)
    else:
        from retrieval.st_embedder import SentenceTransformerEmbedder  # slow import (torch), on use

        embedder = SentenceTransformerEmbedder(config.model_path, num_threads=config.threads)
    return CachingEmbedder(embedder, config.cache_entries) if config.cache_entries > 0 else embedder


def load_retriever(config: RetrieverConfig, embedder: Embedder | None = None) -> tuple[Retriever, LoadReport]:
    """Validate the databases, load the model (unless ``embedder`` is given) and the index.

    The databases are validated before the slow model load, so a bad database fails in
    milliseconds.

    Raises:
        DatabaseError: a database is invalid.
        EmbedderError: the model cannot be loaded.
        IndexStoreError: a rebuilt index cannot be written.
    """
    t0 = time.perf_counter()
    impedance = load_impedance_db(config.impedance_db)
    gripper = load_gripper_db(config.gripper_db)
    t1 = time.perf_counter()
    if config.threads is not None:
        faiss.omp_set_num_threads(config.threads)
    if embedder is None:
        embedder = load_embedder(config)
    t2 = time.perf_counter()
    kb, rebuilt = load_or_build(impedance, gripper, embedder, config.index_dir, force=config.force_rebuild)
    t3 = time.perf_counter()
    log.info(
        "knowledge base %s (%s index at %s), model %s",
        kb.version,
        "rebuilt" if rebuilt else "loaded",
        config.index_dir,
        embedder.identity,
    )
    options = RetrievalOptions(ood_floor=config.ood_floor, gripper_floor=config.gripper_floor,
                               interpolate=config.interpolate, interp_floor=config.interp_floor)
    return Retriever(embedder, kb, options=options), LoadReport(rebuilt, t2 - t1, (t1 - t0) + (t3 - t2))


def warm_up(retriever: Retriever) -> float:
    """Answer :data:`WARM_UP_LABEL` once and forget its texts; returns the seconds it took.

    The first label a fresh process answers otherwise pays for first-use work (ONNX Runtime's
    first runs allocate their buffers; the knowledge base builds its lexical indices and arrays
    on first use): ~70-150 ms instead of ~15 ms on a loaded 2-core machine. The answer is
    discarded and the embedding cache emptied, so no later result changes.
    """
    t0 = time.perf_counter()
    retriever.query(WARM_UP_LABEL)
    if isinstance(retriever.embedder, CachingEmbedder):
        retriever.embedder.clear()
    return time.perf_counter() - t0
