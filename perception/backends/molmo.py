"""Molmo-7B-O in 4-bit (the paper's VLM) through transformers remote code on a CUDA GPU.

Weights: ``cyan2k/molmo-7B-O-bnb-4bit`` (pre-quantized bitsandbytes NF4) or any local folder of
Molmo (a full-precision one is quantized at load by the same :class:`BitsAndBytesConfig`). They are
never fetched implicitly: the default source is the folder in ``$HVLM_MOLMO_PATH``; a hub repo id is
used only with ``allow_hub=True`` (``--allow-hub``), and under ``HF_HUB_OFFLINE=1`` only when it is
already in the local Hugging Face cache. Everything that can be checked is checked in the
constructor, together, before any weight is read: a missing CUDA GPU, missing weights or a missing
package raise :class:`BackendUnavailableError` at start with what to do, never mid-task.

Molmo's remote processor builds one example at a time (``processor.process``), so
:meth:`MolmoBackend.ask_batch` runs its questions one after the other (batched Molmo generation
needs padded image crops that its remote code does not provide); each question is timed and logged.
:meth:`MolmoBackend.point` asks Molmo to point to an object through the same generation path and
parses its ``<point>`` answer (:mod:`perception.pointing`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from perception.answer_parsing import parse_answer
from perception.backends.base import NO_PROBABILITY, Backend, BackendAnswer, Observation
from perception.backends.local_vlm import question_prompt
from perception.backends.token_probability import yes_no_token_ids, yes_probability
from perception.errors import BackendError, BackendUnavailableError
from perception.pointing import PointAnswer, parse_points, point_prompt
from perception.tree import Question

if TYPE_CHECKING:
    from PIL import Image

__all__ = [
    "MOLMO_NAME",
    "MOLMO_PATH_ENV",
    "MOLMO_REPO",
    "POINT_MAX_NEW_TOKENS",
    "MolmoBackend",
    "check_cuda",
    "molmo_load_kwargs",
    "resolve_molmo_weights",
]

MOLMO_REPO: Final = "cyan2k/molmo-7B-O-bnb-4bit"
MOLMO_PATH_ENV: Final = "HVLM_MOLMO_PATH"
MOLMO_NAME: Final = "molmo-7b-o-bnb-4bit"
POINT_MAX_NEW_TOKENS: Final = 48  # generation length of a pointing answer (a <point> element; a few <points>)
_STOP: Final = "<|endoftext|>"
_log = logging.getLogger(__name__)


def molmo_load_kwargs(*, compute_dtype: str = "float16", device: str = "cuda:0") -> dict[str, Any]:
    """Keyword arguments for ``AutoModelForCausalLM.from_pretrained`` of Molmo (pure: loads nothing).

    Args:
        compute_dtype: ``"float16"`` or ``"bfloat16"``: bitsandbytes compute dtype and the dtype of
            the non-quantized layers.
        device: the CUDA device every module is placed on (no CPU offload: a 4-bit 7B model needs
            ~5-6 GB of GPU memory).

    Returns:
        ``trust_remote_code=True``, a 4-bit NF4 ``BitsAndBytesConfig`` (double quantization, the
        given compute dtype), ``device_map={"": device}`` and ``dtype``.

    Raises:
        BackendUnavailableError: torch/transformers/bitsandbytes missing, unknown dtype or non-CUDA device.
    """
    if compute_dtype not in ("float16", "bfloat16"):
        raise BackendUnavailableError(f"molmo: compute dtype must be float16 or bfloat16, got {compute_dtype!r}")
    if not device.startswith("cuda"):
        raise BackendUnavailableError(f"molmo: 4-bit bitsandbytes inference needs a CUDA device, got {device!r}")
    try:
        import torch
        from transformers import BitsAndBytesConfig
    except ImportError as exc:
        raise BackendUnavailableError(f"molmo needs torch + transformers + bitsandbytes (pip install '.[vlm]'): {exc}") from exc
    dtype = getattr(torch, compute_dtype)
    quantization = BitsAndBytesConfig(load_in_4bit=True, bnb_4bit_quant_type="nf4", bnb_4bit_compute_dtype=dtype,
                                      bnb_4bit_use_double_quant=True)
    return {"trust_remote_code": True, "quantization_config": quantization, "device_map": {"": device}, "dtype": dtype}


def _hub_offline() -> bool:
    return os.environ.get("HF_HUB_OFFLINE", "0").lower() in ("1", "true", "yes", "on")


def resolve_molmo_weights(source: str | None, *, allow_hub: bool = False) -> tuple[str, bool]:
    """Where the Molmo weights come from, checked without touching the network.

    Args:
        source: a local folder, a hub repo id, or None (= ``$HVLM_MOLMO_PATH``).
        allow_hub: a repo id may be used (downloaded unless ``HF_HUB_OFFLINE=1``, then only from cache).

    Returns:
        ``(source, local_files_only)`` for ``from_pretrained``.

    Raises:
        BackendUnavailableError: no source, a folder without ``config.json``, a repo id without
            ``allow_hub``, or a repo id that is not cached while the hub is offline.
    """
    source = source or os.environ.get(MOLMO_PATH_ENV) or None
    if source is None:
        raise BackendUnavailableError(
            f"molmo: no weights. Put a local copy of {MOLMO_REPO} in a folder and set {MOLMO_PATH_ENV}=FOLDER "
            f"(or pass --backend molmo:FOLDER); or allow the hub: --backend molmo:{MOLMO_REPO} --allow-hub")
    path = Path(source).expanduser()
    if path.exists() or source.startswith((".", "/", "~")):
        if not (path / "config.json").is_file():
            raise BackendUnavailableError(f"molmo: {path} is not a model folder (no config.json)")
        return str(path), True
    if not allow_hub:
        raise BackendUnavailableError(f"molmo: {source!r} is not a local folder; to use it as a hub repo id pass --allow-hub")
    if _hub_offline():
        try:
            from huggingface_hub import try_to_load_from_cache
        except ImportError as exc:
            raise BackendUnavailableError(f"molmo: huggingface_hub missing: {exc}") from exc
        cached = try_to_load_from_cache(source, "config.json")
        if not isinstance(cached, str):
            raise BackendUnavailableError(f"molmo: HF_HUB_OFFLINE=1 and {source!r} is not in the local Hugging Face cache; "
                                          f"download it where the hub is reachable, or point {MOLMO_PATH_ENV} at a folder")
        return source, True
    return source, False


def check_cuda() -> str:
    """The name of CUDA device 0.

    Raises:
        BackendUnavailableError: torch is missing, is a CPU build, or sees no CUDA GPU.
    """
    try:
        import torch
    except ImportError as exc:
        raise BackendUnavailableError(f"molmo needs torch: {exc}") from exc
    if not torch.cuda.is_available():
        build = "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda} build"
        raise BackendUnavailableError(f"molmo: no CUDA GPU (torch {torch.__version__}, {build}); Molmo-7B-O 4-bit needs one. "
                                      "Use --backend oracle in sim/CI, or --backend local:FOLDER for a small CPU model")
    return str(torch.cuda.get_device_name(0))


class MolmoBackend(Backend):
    """Molmo-7B-O (bitsandbytes 4-bit) behind the :class:`Backend` interface.

    Args:
        source: local folder or (with ``allow_hub``) hub repo id; None = ``$HVLM_MOLMO_PATH``.
        allow_hub: permit a hub repo id (see :func:`resolve_molmo_weights`).
        compute_dtype: ``"float16"`` or ``"bfloat16"``.
        device: CUDA device.
        max_new_tokens: generation length (a one-word answer needs few).
        point_max_new_tokens: generation length of :meth:`point` (a ``<point>`` element needs more).

    Raises:
        BackendUnavailableError: at construction, naming every problem found (GPU, weights, packages).
    """

    name = MOLMO_NAME

    def __init__(self, source: str | None = None, *, allow_hub: bool = False, compute_dtype: str = "float16",
                 device: str = "cuda:0", max_new_tokens: int = 8, point_max_new_tokens: int = POINT_MAX_NEW_TOKENS) -> None:
        problems: list[str] = []
        resolved: tuple[str, bool] | None = None
        gpu = ""
        kwargs: dict[str, Any] = {}
        for check in ("weights", "cuda", "kwargs"):
            try:
                if check == "weights":
                    resolved = resolve_molmo_weights(source, allow_hub=allow_hub)
                elif check == "cuda":
                    gpu = check_cuda()
                else:
                    kwargs = molmo_load_kwargs(compute_dtype=compute_dtype, device=device)
            except BackendUnavailableError as exc:
                problems.append(str(exc))
        if problems or resolved is None:
            raise BackendUnavailableError("cannot start the Molmo backend:\n  - " + "\n  - ".join(problems))
        try:
            import bitsandbytes  # noqa: F401 - fail here, not inside from_pretrained
            from transformers import AutoModelForCausalLM, AutoProcessor, GenerationConfig
        except ImportError as exc:
            raise BackendUnavailableError(f"molmo needs transformers + bitsandbytes (pip install '.[vlm]'): {exc}") from exc
        where, local_only = resolved
        t0 = time.perf_counter()
        self.processor = AutoProcessor.from_pretrained(where, trust_remote_code=True, local_files_only=local_only)
        self.model = AutoModelForCausalLM.from_pretrained(where, local_files_only=local_only, **kwargs).eval()
        self._generation = GenerationConfig(max_new_tokens=int(max_new_tokens), stop_strings=_STOP, do_sample=False,
                                            output_scores=True, return_dict_in_generate=True)
        self._point_generation = GenerationConfig(max_new_tokens=int(point_max_new_tokens), stop_strings=_STOP,
                                                  do_sample=False, return_dict_in_generate=True)
        self.device = device
        self.dtype = kwargs["dtype"]
        self.yes_ids, self.no_ids = yes_no_token_ids(self.processor.tokenizer)
        _log.info("loaded Molmo from %s on %s (%s) in %.1f s", where, device, gpu, time.perf_counter() - t0)

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        """Ask Molmo one question about the image (its processor adds the "User: ... Assistant:" turn).

        Raises:
            BackendError: no image, or Molmo's processor/generation failed.
        """
        if observation.image is None:
            raise BackendError(f"{self.name}: needs an image")
        t0 = time.perf_counter()
        raw, out = self._generate(observation.image, question_prompt(question, instruction), self._generation)
        scores = getattr(out, "scores", None)
        p = yes_probability(scores[0][0], self.yes_ids, self.no_ids) if scores else NO_PROBABILITY
        return BackendAnswer(parse_answer(raw), raw, p, (time.perf_counter() - t0) * 1e3)

    def point(self, image: Image.Image, object_words: str) -> PointAnswer:
        """Ask Molmo to point to an object ("Point to the {object}.") and parse its ``<point>`` answer.

        Args:
            image: the camera image.
            object_words: what to point to, e.g. ``"red cup"`` (sanitised by :func:`point_prompt`).

        Returns:
            The point(s), percentages of the image width and height (:func:`perception.pointing.to_pixel`).

        Raises:
            ValueError: no object words are left after sanitising.
            BackendError: Molmo's processor/generation failed.
            PointingError: the answer is not exactly one well-formed point element (e.g. a prose
                refusal such as "There are no cups in the image.").
        """
        raw, _ = self._generate(image, point_prompt(object_words), self._point_generation)
        return parse_points(raw)

    def _generate(self, image: Image.Image, prompt: str, generation: Any) -> tuple[str, Any]:
        """Run one prompt about one image through Molmo (its processor adds the "User: ... Assistant:" turn).

        Returns:
            The new tokens decoded, and ``generate_from_batch``'s output (for its scores).

        Raises:
            BackendError: Molmo's processor/generation failed.
        """
        import torch

        try:
            rgb = image.convert("RGB")
            raw_inputs = self.processor.process(images=[rgb], text=prompt)
            inputs = {k: v.to(self.device).unsqueeze(0) for k, v in raw_inputs.items()}
            if "images" in inputs:
                inputs["images"] = inputs["images"].to(self.dtype)
            autocast = torch.autocast("cuda", dtype=self.dtype) if self.device.startswith("cuda") else contextlib.nullcontext()
            with torch.inference_mode(), autocast:
                out = self.model.generate_from_batch(inputs, generation, tokenizer=self.processor.tokenizer)
        except (RuntimeError, ValueError, TypeError, KeyError) as exc:
            raise BackendError(f"{self.name}: generation failed: {exc}") from exc
        sequences = out.sequences if hasattr(out, "sequences") else out
        raw = self.processor.tokenizer.decode(sequences[0, inputs["input_ids"].shape[1]:], skip_special_tokens=True)
        return raw, out

    def close(self) -> None:
        """Free the GPU memory held by the model."""
        self.model = None
        try:
            import torch

            torch.cuda.empty_cache()
        except ImportError:
            pass
