"""all-MiniLM-L6-v2 through ONNX Runtime, without torch (implements :class:`retrieval.embedder.Embedder`).

The graph (``build/onnx/all-MiniLM-L6-v2/model.onnx`` + its weights ``model.onnx.data``) is exported at set-up from the installed
weights by ``scripts/export_onnx.py`` (torch is the exporter there, never here). At run time this
module needs only ``onnxruntime``, the ``tokenizers`` package (Rust, no torch) and numpy, so the
retrieval process starts in well under a second and a fraction of torch's memory.

What it computes is exactly sentence-transformers' pipeline for all-MiniLM-L6-v2 (``modules.json``:
Transformer -> Pooling(mean) -> Normalize):

* tokenise with the model's own ``tokenizer.json``, truncated at ``max_seq_length`` (256, from
  ``sentence_bert_config.json``; sentence-transformers overrides the file's 128);
* last hidden state -> mean over the tokens whose attention mask is 1 (sum / max(count, 1e-9));
* L2 normalisation.

Each text runs as its own batch of one (no padding), so a text's vector does not depend on which
other texts it was embedded with: an embedding cache (:mod:`retrieval.embedding_cache`) and a
batch build of the index give the same bits for the same text. The texts of one call run
concurrently on ``parallel`` threads (ONNX Runtime releases the GIL in ``run``; one session serves
concurrent runs): a query's two stage-1 texts (the label and the label with its objects masked)
cost one model run of wall time instead of two on a two-core machine, with the same vectors.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from retrieval.embedder import normalize_rows
from retrieval.errors import EmbedderError
from retrieval.st_embedder import default_model_path, model_fingerprint

__all__ = ["DEFAULT_ONNX_DIR", "EXPORT_MANIFEST", "ONNX_DATA_FILE", "ONNX_FILE", "OPSET", "OnnxEmbedder", "mean_pool",
           "onnx_available"]

#: Where ``scripts/export_onnx.py`` writes the graph (an ignored build folder of the repository).
DEFAULT_ONNX_DIR: Final = Path(__file__).resolve().parent.parent / "build" / "onnx" / "all-MiniLM-L6-v2"
ONNX_FILE: Final = "model.onnx"
ONNX_DATA_FILE: Final = "model.onnx.data"  # the weights, as ONNX external data (mapped, not copied)
EXPORT_MANIFEST: Final = "export.json"
OPSET: Final = 17
_DEFAULT_MAX_SEQ = 256  # [tokens] sentence-transformers' max_seq_length for all-MiniLM-L6-v2


def onnx_available(onnx_dir: Path = DEFAULT_ONNX_DIR) -> bool:
    """True when an exported graph and its manifest are present and onnxruntime is importable."""
    if not ((onnx_dir / ONNX_FILE).is_file() and (onnx_dir / EXPORT_MANIFEST).is_file()):
        return False
    try:
        import onnxruntime  # noqa: F401
        import tokenizers  # noqa: F401
    except ImportError:
        return False
    return True


def mean_pool(hidden: npt.NDArray[np.float32], mask: npt.NDArray[np.int64]) -> npt.NDArray[np.float32]:
    """sentence-transformers' mean pooling.

    Args:
        hidden: token embeddings, shape (batch, tokens, dim).
        mask: attention mask, shape (batch, tokens), 1 for real tokens.

    Returns:
        Shape (batch, dim): sum of the masked token vectors / max(number of tokens, 1e-9).
    """
    m = mask.astype(np.float32)[:, :, None]
    return np.asarray((hidden * m).sum(axis=1) / np.maximum(m.sum(axis=1), 1e-9), dtype=np.float32)


class OnnxEmbedder:
    """The exported MiniLM on ONNX Runtime's CPU provider.

    Args:
        model_path: the sentence-transformers folder the graph was exported from (tokenizer and
            pooling config are read from it); ``None`` = the offline all-MiniLM-L6-v2.
        onnx_dir: folder with ``model.onnx`` and ``export.json``.
        num_threads: ONNX Runtime intra-op threads (1: single queries gain little from more and a
            shared machine makes multi-threaded tails long; threads do not spin between queries).
        parallel: texts of one :meth:`embed` call run concurrently on this many threads (each text
            still its own batch of one, so the vectors do not change).

    Raises:
        EmbedderError: a file is missing, the export was made from other weights, or the session
            cannot be created.
    """

    def __init__(self, model_path: str | Path | None = None, onnx_dir: str | Path = DEFAULT_ONNX_DIR,
                 num_threads: int = 1, parallel: int = 2) -> None:
        path = Path(model_path) if model_path is not None else default_model_path()
        onnx_dir = Path(onnx_dir)
        graph, manifest = onnx_dir / ONNX_FILE, onnx_dir / EXPORT_MANIFEST
        if not graph.is_file() or not manifest.is_file():
            raise EmbedderError(f"no exported ONNX model at {onnx_dir} (run `make setup` / scripts/export_onnx.py)")
        fingerprint = model_fingerprint(path)
        exported_from = json.loads(manifest.read_text()).get("source_fingerprint")
        if exported_from != fingerprint:
            raise EmbedderError(f"{graph} was exported from other weights ({exported_from}, model folder {fingerprint}):"
                                " re-run scripts/export_onnx.py")
        try:
            import onnxruntime as ort
            from tokenizers import Tokenizer

            max_seq = _DEFAULT_MAX_SEQ
            st_config = path / "sentence_bert_config.json"
            if st_config.is_file():
                max_seq = int(json.loads(st_config.read_text()).get("max_seq_length", max_seq))
            self._tokenizer = Tokenizer.from_file(str(path / "tokenizer.json"))
            self._tokenizer.no_padding()
            self._tokenizer.enable_truncation(max_length=max_seq)
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = max(1, int(num_threads))
            opts.inter_op_num_threads = 1
            opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
            opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
            opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
            self._session: Any = ort.InferenceSession(str(graph), sess_options=opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # any loader failure is one error to us
            raise EmbedderError(f"cannot load the ONNX model {graph}: {exc!r}") from exc
        self._inputs = {i.name for i in self._session.get_inputs()}
        self.dim = int(self._session.get_outputs()[0].shape[-1])
        graph_hash = hashlib.sha256(graph.read_bytes()).hexdigest()[:8]  # the graph; the weights are in `fingerprint`
        self.model_path = path
        self.identity = f"onnx:{path.name}:{fingerprint}:{graph_hash}"
        self._parallel = max(1, int(parallel))
        self._pool = ThreadPoolExecutor(self._parallel - 1, thread_name_prefix="onnx") if self._parallel > 1 else None

    def _embed_one(self, text: str) -> npt.NDArray[np.float32]:
        enc = self._tokenizer.encode(text)
        ids = np.asarray([enc.ids], dtype=np.int64)
        mask = np.asarray([enc.attention_mask], dtype=np.int64)
        feed = {"input_ids": ids, "attention_mask": mask, "token_type_ids": np.zeros_like(ids)}
        hidden = self._session.run(None, {k: v for k, v in feed.items() if k in self._inputs})[0]
        return mean_pool(np.asarray(hidden, dtype=np.float32), mask)[0]

    def embed(self, texts: Sequence[str]) -> npt.NDArray[np.float32]:
        """Embed ``texts`` (see :meth:`retrieval.embedder.Embedder.embed`)."""
        if not texts:
            return np.zeros((0, self.dim), dtype=np.float32)
        if self._pool is None or len(texts) == 1:
            return normalize_rows(np.stack([self._embed_one(t) for t in texts]))
        # this thread takes every parallel-th text, the pool the others (in order, same vectors)
        rows: list[npt.NDArray[np.float32] | None] = [None] * len(texts)
        step = self._parallel
        futures = [self._pool.submit(self._embed_range, texts, rows, j, step) for j in range(1, step)]
        self._embed_range(texts, rows, 0, step)
        for f in futures:
            f.result()
        return normalize_rows(np.stack(rows))  # type: ignore[arg-type]

    def _embed_range(self, texts: Sequence[str], rows: list[npt.NDArray[np.float32] | None], start: int,
                     step: int) -> None:
        for i in range(start, len(texts), step):
            rows[i] = self._embed_one(texts[i])
