"""Export all-MiniLM-L6-v2 to ONNX at set-up, offline, from the installed weights (idempotent).

    .venv/bin/python scripts/export_onnx.py [--model DIR] [--out build/onnx/all-MiniLM-L6-v2] [--force]

torch + transformers are the exporter here (set-up only); the retrieval process then runs the
exported graph with ONNX Runtime and never imports torch (:mod:`retrieval.onnx_embedder`). The
graph is the transformer only (input_ids, attention_mask, token_type_ids -> last_hidden_state);
mean pooling and normalisation are done in numpy exactly as sentence-transformers does them.

The graph is exported with eager attention (not torch's fused SDPA, whose exported pattern ONNX
Runtime cannot fuse) and then fused by ONNX Runtime's transformer optimizer (``bert``: one
EmbedLayerNormalization, one Attention and one SkipLayerNormalization op per layer; 46 nodes
instead of 338 after ONNX Runtime's own optimisations): the same arithmetic in fewer, larger
kernels, so a short query spends less time between operators (cosine to the unfused graph
0.9999998 on the 378 evaluation texts).

Output folder: ``model.onnx`` (graph), ``model.onnx.data`` (weights) and ``export.json`` (the
source model's fingerprint, the graph format, the exporter versions). A re-run whose ``export.json``
names the same source fingerprint and :data:`GRAPH_FORMAT` does nothing.
After export the graph is checked against sentence-transformers on a few texts (cosine >= 0.9999),
so a broken export fails the set-up, not the first query.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from retrieval.onnx_embedder import DEFAULT_ONNX_DIR, EXPORT_MANIFEST, ONNX_DATA_FILE, ONNX_FILE, OPSET  # noqa: E402
from retrieval.st_embedder import default_model_path, model_fingerprint  # noqa: E402

__all__ = ["export", "main"]

_CHECK_TEXTS = ("grasp a cup from the table", "apply pressure with a massage ball", "unknown")
GRAPH_FORMAT = "eager-attention+ort-bert-fusion"  # what export() writes; another value is re-exported


def export(model_dir: Path, out_dir: Path) -> Path:
    """Export ``model_dir``'s transformer to ``out_dir / model.onnx``; returns that path."""
    import torch
    from transformers import AutoModel

    class _LastHidden(torch.nn.Module):
        def __init__(self, model: torch.nn.Module) -> None:
            super().__init__()
            self.model = model

        def forward(self, input_ids: torch.Tensor, attention_mask: torch.Tensor,
                    token_type_ids: torch.Tensor) -> torch.Tensor:
            out = self.model(input_ids=input_ids, attention_mask=attention_mask, token_type_ids=token_type_ids)
            return out.last_hidden_state

    model = AutoModel.from_pretrained(str(model_dir), attn_implementation="eager").eval()
    ids = torch.ones(1, 8, dtype=torch.int64)
    axes = {0: "batch", 1: "tokens"}
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = out_dir / (ONNX_FILE + ".tmp")
    with torch.no_grad():
        torch.onnx.export(
            _LastHidden(model), (ids, torch.ones_like(ids), torch.zeros_like(ids)), str(tmp),
            input_names=["input_ids", "attention_mask", "token_type_ids"], output_names=["last_hidden_state"],
            dynamic_axes={"input_ids": axes, "attention_mask": axes, "token_type_ids": axes,
                          "last_hidden_state": axes},
            opset_version=OPSET, dynamo=False,
        )
    # Fuse embeddings + layer norms, attention, bias + GELU and residual + layer norm (basic,
    # portable graph optimisations only: no hardware-specific kernels in the file).
    from onnxruntime.transformers import optimizer

    cfg = model.config
    fused = optimizer.optimize_model(str(tmp), model_type="bert", num_heads=int(cfg.num_attention_heads),
                                     hidden_size=int(cfg.hidden_size), opt_level=1, use_gpu=False)
    # Weights as external data: ONNX Runtime maps that file instead of parsing and copying the
    # initializers out of the protobuf, which halves the retrieval process's resident memory.
    import onnx

    target = out_dir / ONNX_FILE
    (out_dir / ONNX_DATA_FILE).unlink(missing_ok=True)  # onnx appends to an existing data file
    onnx.save_model(fused.model, str(target), save_as_external_data=True, all_tensors_to_one_file=True,
                    location=ONNX_DATA_FILE, size_threshold=1024)
    tmp.unlink()
    return target


def check(model_dir: Path, out_dir: Path, min_cosine: float = 0.9999) -> float:
    """Smallest cosine between the ONNX and the sentence-transformers embeddings of a few texts."""
    import numpy as np

    from retrieval.onnx_embedder import OnnxEmbedder
    from retrieval.st_embedder import SentenceTransformerEmbedder

    ref = SentenceTransformerEmbedder(model_dir, num_threads=1).embed(_CHECK_TEXTS)
    got = OnnxEmbedder(model_dir, out_dir).embed(_CHECK_TEXTS)
    worst = float(np.min(np.sum(ref * got, axis=1)))
    if worst < min_cosine:
        raise SystemExit(f"ONNX export at {out_dir} disagrees with sentence-transformers: cosine {worst:.6f}")
    return worst


def main(argv: list[str] | None = None) -> int:
    """Export unless the output is current; returns the exit code."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, default=None, help="sentence-transformers folder (default: offline MiniLM)")
    p.add_argument("--out", type=Path, default=ROOT / DEFAULT_ONNX_DIR, help="output folder")
    p.add_argument("--force", action="store_true", help="export even when current")
    args = p.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
    model_dir = args.model or default_model_path()
    fingerprint = model_fingerprint(model_dir)
    manifest = args.out / EXPORT_MANIFEST
    current = (args.out / ONNX_FILE).is_file() and manifest.is_file() and \
        json.loads(manifest.read_text()).get("source_fingerprint") == fingerprint and \
        json.loads(manifest.read_text()).get("graph_format") == GRAPH_FORMAT
    if current and not args.force:
        print(f"[export_onnx] {args.out / ONNX_FILE} is current")
        return 0
    t0 = time.perf_counter()
    path = export(model_dir, args.out)
    import onnxruntime
    import torch

    info = {"source": str(model_dir), "source_fingerprint": fingerprint, "graph_format": GRAPH_FORMAT, "opset": OPSET,
            "torch": torch.__version__,
            "onnxruntime": onnxruntime.__version__}
    manifest.write_text(json.dumps(info, indent=1) + "\n")
    try:
        worst = check(model_dir, args.out)
    except BaseException:
        manifest.unlink(missing_ok=True)  # a failed check leaves no usable export behind
        raise
    manifest.write_text(json.dumps({**info, "check_min_cosine": worst}, indent=1) + "\n")
    print(f"[export_onnx] wrote {path} in {time.perf_counter() - t0:.1f} s (min cosine vs sentence-transformers {worst:.6f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
