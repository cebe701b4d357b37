"""The real VLM path on a tiny random LLaVA built offline: save_pretrained -> AutoProcessor /
AutoModelForImageTextToText.from_pretrained -> prompt -> generate -> decode new tokens -> parse.

The weights are random: these tests check that the path runs and parses, not accuracy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("transformers", reason="transformers is not installed (pip install '.[vlm]')")

from perception.answer_parsing import Answer
from perception.backends import make_backend
from perception.backends.base import Observation
from perception.backends.local_vlm import LocalVlmBackend, build_prompt
from perception.errors import BackendError, BackendUnavailableError
from perception.infer import infer_task
from perception.tiny_vlm import build_tiny_vlm
from perception.tree import load_question_tree


@pytest.fixture(scope="module")
def tiny_dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny_vlm")
    return {"chat": build_tiny_vlm(root / "chat", chat_template=True),
            "plain": build_tiny_vlm(root / "plain", chat_template=False)}


@pytest.fixture(scope="module")
def image() -> Image.Image:
    return Image.fromarray(np.random.default_rng(0).integers(0, 256, size=(48, 64, 3), dtype=np.uint8))


@pytest.mark.parametrize("flavour", ["chat", "plain"])
def test_tiny_model_runs_the_whole_tree_through_from_pretrained_and_generate(tiny_dirs: dict[str, Path], image: Image.Image,
                                                                               flavour: str) -> None:
    backend = make_backend(f"local:{tiny_dirs[flavour]}", device="cpu")
    assert isinstance(backend, LocalVlmBackend) and not backend.is_oracle
    assert backend.name == f"local-vlm:{tiny_dirs[flavour]}"
    prompt = build_prompt(backend.processor, "Is there an egg on the table? Answer with yes or no.")
    assert "<image>" in prompt and prompt.rstrip().endswith("ASSISTANT:")
    tree = load_question_tree()
    result = infer_task(tree, backend, Observation(image))
    assert result.trace, "at least the root question was asked"
    assert result.label == "unknown" or result.task_id in tree.task_ids
    for step in result.trace:
        assert step.answer in (Answer.YES, Answer.NO, Answer.UNKNOWN)
        assert 0.0 <= step.probability <= 1.0, "the tiny vocabulary has yes/no tokens, so P(yes) is exposed"
        assert step.elapsed_ms > 0.0
        assert "ASSISTANT" not in step.raw_answer and "<image>" not in step.raw_answer, "only the new tokens are decoded"


def test_batch_of_independent_questions_is_one_generate_call(tiny_dirs: dict[str, Path], image: Image.Image,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    backend = LocalVlmBackend(tiny_dirs["chat"], device="cpu", max_new_tokens=3)
    calls: list[int] = []
    real = backend.model.generate

    def counting(**kwargs):  # type: ignore[no-untyped-def]
        calls.append(int(kwargs["input_ids"].shape[0]))
        assert kwargs["do_sample"] is False and kwargs["max_new_tokens"] == 3
        return real(**kwargs)

    monkeypatch.setattr(backend.model, "generate", counting)
    questions = list(load_question_tree().questions())[-4:]
    answers = backend.ask_batch(Observation(image), questions, "Answer with yes or no.")
    assert calls == [4] and len(answers) == 4
    single = backend.ask(Observation(image), questions[0], "Answer with yes or no.")
    assert single.raw_text == answers[0].raw_text, "left padding: a batched row answers like the question alone"


def test_missing_folder_and_missing_image_fail_clearly(tmp_path: Path, tiny_dirs: dict[str, Path]) -> None:
    with pytest.raises(BackendUnavailableError, match=r"no config\.json"):
        LocalVlmBackend(tmp_path / "nothing")
    backend = LocalVlmBackend(tiny_dirs["plain"], device="cpu")
    with pytest.raises(BackendError, match="needs an image"):
        backend.ask(Observation(None), next(load_question_tree().questions()))
