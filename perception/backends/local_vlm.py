"""Generic local VLM backend: any image-text-to-text model folder that transformers can load.

The folder must load with ``AutoProcessor`` + ``AutoModelForImageTextToText`` (LLaVA, Idefics,
Qwen-VL, PaliGemma, ... saved with ``save_pretrained``). Nothing is fetched from a hub
(``local_files_only=True``). Per question:

1. **prompt**: the processor's chat template when it has one (a user turn of image + question +
   answer instruction, with the generation prompt), else a plain ``"USER: <image>\\n... ASSISTANT:"``
   prompt with the processor's image token;
2. **generate**: greedy, ``max_new_tokens`` (few: the answer is one word), scores of each step kept;
3. **decode** only the new tokens, then :func:`perception.answer_parsing.parse_answer`;
4. **probability**: P(yes) from the first generated token's logits where the tokenizer has single
   "yes"/"no" tokens (:mod:`perception.backends.token_probability`), else -1.

Independent questions (a choice node) go through one padded ``generate`` call
(:meth:`LocalVlmBackend.ask_batch`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from perception.answer_parsing import parse_answer
from perception.backends.base import NO_PROBABILITY, Backend, BackendAnswer, Observation
from perception.backends.token_probability import yes_no_token_ids, yes_probability
from perception.errors import BackendError, BackendUnavailableError
from perception.tree import Question

__all__ = ["LocalVlmBackend", "build_prompt", "question_prompt"]

_log = logging.getLogger(__name__)


def question_prompt(question: Question, instruction: str) -> str:
    """The text asked: the tree question followed by its answer instruction."""
    return f"{question.text} {instruction}".strip()


def build_prompt(processor: Any, text: str) -> str:
    """The full prompt for one image + ``text``.

    Uses ``processor.apply_chat_template`` when the processor (or its tokenizer) has a chat
    template; otherwise a plain ``USER: <image>\\n{text} ASSISTANT:`` prompt with the processor's
    image token (``processor.image_token``, default ``"<image>"``).
    """
    if getattr(processor, "chat_template", None):
        messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": text}]}]
        return str(processor.apply_chat_template(messages, add_generation_prompt=True, tokenize=False))
    image_token = getattr(processor, "image_token", None) or "<image>"
    return f"USER: {image_token}\n{text} ASSISTANT:"


class LocalVlmBackend(Backend):
    """A local image-text-to-text model folder behind the :class:`Backend` interface.

    Args:
        model_dir: folder written by ``save_pretrained`` (model + processor).
        device: ``"cpu"``, ``"cuda"``, ``"cuda:1"``, or ``"auto"`` (CUDA when available).
        max_new_tokens: generation length (the answer is one word; a few tokens leave room for "Yes.").
        load_kwargs: extra keyword arguments for ``from_pretrained`` (e.g. a ``quantization_config``).

    Raises:
        BackendUnavailableError: the folder is missing or not loadable, or transformers is absent.
    """

    def __init__(self, model_dir: str | Path, *, device: str = "auto", max_new_tokens: int = 4,
                 load_kwargs: dict[str, Any] | None = None) -> None:
        path = Path(model_dir).expanduser()
        if not (path / "config.json").is_file():
            raise BackendUnavailableError(f"local VLM: {path} is not a model folder (no config.json); "
                                          "pass a folder written by save_pretrained (model + processor)")
        try:
            import torch
            from transformers import AutoModelForImageTextToText, AutoProcessor
        except ImportError as exc:
            raise BackendUnavailableError(f"local VLM needs torch + transformers (pip install '.[vlm]'): {exc}") from exc
        if device == "auto":
            device = "cuda" if torch.cuda.is_available() else "cpu"
        t0 = time.perf_counter()
        try:
            self.processor = AutoProcessor.from_pretrained(str(path), local_files_only=True)
            self.model: Any = AutoModelForImageTextToText.from_pretrained(str(path), local_files_only=True, **(load_kwargs or {}))
        except (OSError, ValueError, KeyError) as exc:
            raise BackendUnavailableError(
                f"local VLM: cannot load {path} with AutoProcessor + AutoModelForImageTextToText: {exc}") from exc
        model: Any = self.model
        if not (load_kwargs or {}).get("device_map"):
            model.to(device)
        model.eval()
        self.device = device
        tokenizer = getattr(self.processor, "tokenizer", None)
        if tokenizer is None:
            raise BackendUnavailableError(f"local VLM: the processor of {path} has no tokenizer")
        self.tokenizer: Any = tokenizer
        self.tokenizer.padding_side = "left"  # generation continues at the end of every row
        self.max_new_tokens = int(max_new_tokens)
        self.yes_ids, self.no_ids = yes_no_token_ids(self.tokenizer)
        self.name = f"local-vlm:{path}"
        _log.info("loaded %s on %s in %.0f ms (yes/no tokens: %d/%d)", self.name, device,
                  (time.perf_counter() - t0) * 1e3, len(self.yes_ids), len(self.no_ids))

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        """Answer one question (a batch of one)."""
        return self.ask_batch(observation, [question], instruction)[0]

    def ask_batch(self, observation: Observation, questions: Sequence[Question], instruction: str = "") -> list[BackendAnswer]:
        """Answer independent questions about one image in a single padded ``generate`` call.

        Raises:
            BackendError: no image, or the processor/model failed.
        """
        if observation.image is None:
            raise BackendError(f"{self.name}: needs an image")
        if not questions:
            return []
        import torch

        t0 = time.perf_counter()
        prompts = [build_prompt(self.processor, question_prompt(q, instruction)) for q in questions]
        image = observation.image.convert("RGB")
        try:
            inputs = self.processor(images=[image] * len(prompts), text=prompts, return_tensors="pt", padding=True)
            inputs = inputs.to(self.device)
            if "pixel_values" in inputs and inputs["pixel_values"].is_floating_point():
                inputs["pixel_values"] = inputs["pixel_values"].to(self.model.dtype)  # fp16/bf16 models
            with torch.inference_mode():
                out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False,
                                          output_scores=True, return_dict_in_generate=True,
                                          pad_token_id=self.tokenizer.pad_token_id)
        except (RuntimeError, ValueError, TypeError, IndexError) as exc:
            raise BackendError(f"{self.name}: generation failed: {exc}") from exc
        n_prompt = inputs["input_ids"].shape[1]
        new_tokens = out.sequences[:, n_prompt:]
        texts = self.tokenizer.batch_decode(new_tokens, skip_special_tokens=True)
        per_question_ms = (time.perf_counter() - t0) * 1e3 / len(questions)
        answers = []
        for i, raw in enumerate(texts):
            p = yes_probability(out.scores[0][i], self.yes_ids, self.no_ids) if out.scores else NO_PROBABILITY
            answers.append(BackendAnswer(parse_answer(raw), raw, p, per_question_ms))
        return answers

    def close(self) -> None:
        """Drop the model (frees GPU memory when nothing else holds it)."""
        self.model = None
