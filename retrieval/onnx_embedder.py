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

The texts of one :meth:`OnnxEmbedder.embed` call run as **one batch**, each padded to the longest
of its batch and pooled over its own tokens only (a query's label and masked label; the two arms'
stage-2 texts). A model run of a short text is bound by streaming the ~42 MB of transformer weights
through the core, not by arithmetic, so one run of two texts costs ~1.4 runs of one instead of two,
and leaves the other core free. Texts whose lengths differ by more than a run's fixed cost (in
padded token rows, :data:`PAD_BUDGET`) go into separate runs. Padding does not change a text's
vector: attention masks the padded keys (their softmax weight is exactly 0), every other operator
is row-wise and pooling reads the text's own rows, so a text's vector is the same bits alone, in
any batch and on any number of intra-op threads (tested), and an embedding cache
(:mod:`retrieval.embedding_cache`) and a batch build of the index give the same bits for the same text.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from retrieval.embedder import normalize_rows
from retrieval.errors import EmbedderError
from retrieval.st_embedder import default_model_path, model_fingerprint

__all__ = ["DEFAULT_ONNX_DIR", "EXPORT_MANIFEST", "MAX_BATCH", "ONNX_DATA_FILE", "ONNX_FILE", "OPSET", "PAD_BUDGET",
           "OnnxEmbedder", "batches", "mean_pool", "onnx_available"]

#: Where ``scripts/export_onnx.py`` writes the graph (an ignored build folder of the repository).
DEFAULT_ONNX_DIR: Final = Path(__file__).resolve().parent.parent / "build" / "onnx" / "all-MiniLM-L6-v2"
ONNX_FILE: Final = "model.onnx"
ONNX_DATA_FILE: Final = "model.onnx.data"  # the weights, as ONNX external data (mapped, not copied)
EXPORT_MANIFEST: Final = "export.json"
OPSET: Final = 17
_DEFAULT_MAX_SEQ = 256  # [tokens] sentence-transformers' max_seq_length for all-MiniLM-L6-v2
#: [padded token rows] what a batch may spend on padding before a separate run is cheaper: a run
#: costs ~2 ms fixed (the weights) + ~0.25 ms per token row on this project's CPUs (one thread).
PAD_BUDGET: Final = 8
MAX_BATCH: Final = 32  # texts per model run (an index build embeds hundreds)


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


def batches(lengths: Sequence[int], pad_budget: int = PAD_BUDGET, max_batch: int = MAX_BATCH) -> list[list[int]]:
    """Group texts into model runs: shortest first, a text joins the current run while the padding
    it adds (its length over the run's longest, times the run's texts) stays within ``pad_budget``.

    Args:
        lengths: token count of each text.
        pad_budget: padded token rows a text may add to a run [tokens].
        max_batch: texts per run at most.

    Returns:
        Indices into ``lengths`` per run, every index exactly once.
    """
    runs: list[list[int]] = []
    width = 0
    for i in sorted(range(len(lengths)), key=lambda j: (lengths[j], j)):
        if runs and len(runs[-1]) < max_batch and (lengths[i] - width) * len(runs[-1]) <= pad_budget:
            runs[-1].append(i)
        else:
            runs.append([i])
        width = lengths[i]
    return runs


class OnnxEmbedder:
    """The exported MiniLM on ONNX Runtime's CPU provider.

    Args:
        model_path: the sentence-transformers folder the graph was exported from (tokenizer and
            pooling config are read from it); ``None`` = the offline all-MiniLM-L6-v2.
        onnx_dir: folder with ``model.onnx`` and ``export.json``.
        num_threads: ONNX Runtime intra-op threads: one run's matrix products are split over
            them. The threads never spin (a spinning pool on a shared machine steals the cores it
            waits for), and a work item a late thread has not started is taken back by the caller,
            so a busy core delays a run little.

    Raises:
        EmbedderError: a file is missing, the export was made from other weights, or the session
            cannot be created.
    """

    def __init__(self, model_path: str | Path | None = None, onnx_dir: str | Path = DEFAULT_ONNX_DIR,
                 num_threads: int = 1) -> None:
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

    def _run(self, encodings: Sequence[Any]) -> npt.NDArray[np.float32]:
        """One model run over ``encodings`` padded to the longest; mean-pooled rows, shape (n, dim)."""
        width = max(len(e.ids) for e in encodings)
        ids = np.zeros((len(encodings), width), dtype=np.int64)
        mask = np.zeros_like(ids)
        for r, e in enumerate(encodings):
            ids[r, :len(e.ids)] = e.ids
            mask[r, :len(e.ids)] = 1
        feed = {"input_ids": ids, "attention_mask": mask, "token_type_ids": np.zeros_like(ids)}
        hidden = np.asarray(self._session.run(None, {k: v for k, v in feed.items() if k in self._inputs})[0],
                            dtype=np.float32)
        # each text pooled over its own rows only, as a batch of one (the same arithmetic)
        return np.stack([mean_pool(hidden[r:r + 1, :len(e.ids)], mask[r:r + 1, :len(e.ids)])[0]
                         for r, e in enumerate(encodings)])

    def embed(self, texts: Sequence[str]) -> npt.NDArray[np.float32]:
        """Embed ``texts`` (see :meth:`retrieval.embedder.Embedder.embed`), in as few model runs as :func:`batches` allows."""
        if not texts:
            return np.zeros((0, self.dim), dtype=np.float32)
        encodings = [self._tokenizer.encode(t) for t in texts]
        rows = np.empty((len(texts), self.dim), dtype=np.float32)
        for run in batches([len(e.ids) for e in encodings]):
            rows[run] = self._run([encodings[i] for i in run])
        return normalize_rows(rows)
