"""The Molmo backend's loading configuration and its failures at start, without downloading anything.

No test here reads a weight: the load kwargs come from a pure function, and the constructor is
checked with ``from_pretrained`` replaced by recorders (and refused outright where it must not run).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

transformers = pytest.importorskip("transformers", reason="transformers is not installed (pip install '.[vlm]')")
torch = pytest.importorskip("torch")

from perception.backends import make_backend, molmo  # noqa: E402
from perception.backends.molmo import (  # noqa: E402
    MOLMO_PATH_ENV,
    MOLMO_REPO,
    MolmoBackend,
    molmo_load_kwargs,
    resolve_molmo_weights,
)
from perception.errors import BackendUnavailableError  # noqa: E402


def _refuse(*args: Any, **kwargs: Any) -> None:
    raise AssertionError(f"from_pretrained must not run: {args} {kwargs}")


@pytest.fixture
def no_loading(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transformers.AutoModelForCausalLM, "from_pretrained", _refuse)
    monkeypatch.setattr(transformers.AutoProcessor, "from_pretrained", _refuse)


@pytest.fixture
def weights_dir(tmp_path: Path) -> Path:
    (tmp_path / "config.json").write_text("{}")
    return tmp_path


def test_load_kwargs_are_4bit_nf4_remote_code_on_one_cuda_device() -> None:
    kw = molmo_load_kwargs()
    assert kw["trust_remote_code"] is True
    q = kw["quantization_config"]
    assert isinstance(q, transformers.BitsAndBytesConfig)
    assert q.load_in_4bit is True and q.load_in_8bit is False
    assert q.bnb_4bit_quant_type == "nf4" and q.bnb_4bit_use_double_quant is True
    assert q.bnb_4bit_compute_dtype == torch.float16 and kw["dtype"] == torch.float16
    assert kw["device_map"] == {"": "cuda:0"}, "everything on the GPU: no silent CPU offload"
    bf = molmo_load_kwargs(compute_dtype="bfloat16", device="cuda:1")
    assert bf["quantization_config"].bnb_4bit_compute_dtype == torch.bfloat16 and bf["device_map"] == {"": "cuda:1"}


@pytest.mark.parametrize(("kwargs", "fragment"), [({"device": "cpu"}, "needs a CUDA device"),
                                                  ({"compute_dtype": "float32"}, "float16 or bfloat16")])
def test_load_kwargs_refuse_what_4bit_molmo_cannot_do(kwargs: dict[str, str], fragment: str) -> None:
    with pytest.raises(BackendUnavailableError, match=fragment):
        molmo_load_kwargs(**kwargs)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA GPU")
def test_without_a_gpu_it_fails_at_start_naming_every_problem(no_loading: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(MOLMO_PATH_ENV, raising=False)
    with pytest.raises(BackendUnavailableError) as info:
        make_backend("molmo")
    msg = str(info.value)
    assert "cannot start the Molmo backend" in msg
    assert "no CUDA GPU" in msg and "--backend oracle" in msg
    assert f"no weights. Put a local copy of {MOLMO_REPO}" in msg and MOLMO_PATH_ENV in msg


def test_weights_resolution_never_reaches_for_the_hub_by_default(weights_dir: Path, tmp_path_factory: pytest.TempPathFactory,
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(MOLMO_PATH_ENV, raising=False)
    with pytest.raises(BackendUnavailableError, match=MOLMO_PATH_ENV):
        resolve_molmo_weights(None)
    with pytest.raises(BackendUnavailableError, match="pass --allow-hub"):
        resolve_molmo_weights(MOLMO_REPO)
    with pytest.raises(BackendUnavailableError, match=r"no config\.json"):
        resolve_molmo_weights(str(tmp_path_factory.mktemp("empty")))
    assert resolve_molmo_weights(str(weights_dir)) == (str(weights_dir), True)
    monkeypatch.setenv(MOLMO_PATH_ENV, str(weights_dir))
    assert resolve_molmo_weights(None) == (str(weights_dir), True)
    # Offline hub + a repo that is not in the (empty) cache: refused at once, no network attempt.
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path_factory.mktemp("hf_cache")))
    import huggingface_hub.constants as hf_constants

    monkeypatch.setattr(hf_constants, "HF_HUB_CACHE", str(tmp_path_factory.mktemp("hf_cache2")))
    with pytest.raises(BackendUnavailableError, match="not in the local Hugging Face cache"):
        resolve_molmo_weights(MOLMO_REPO, allow_hub=True)


def test_with_a_gpu_and_weights_it_loads_with_exactly_that_configuration(weights_dir: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    calls: dict[str, tuple[tuple[Any, ...], dict[str, Any]]] = {}

    class FakeTokenizer:
        unk_token_id = None

        def encode(self, text: str, add_special_tokens: bool = False) -> list[int]:
            return {"yes": [1], " Yes": [2], "no": [3], " No": [4]}.get(text, [5, 6])

    class FakeProcessor:
        tokenizer = FakeTokenizer()

    class FakeModel:
        def eval(self) -> FakeModel:
            return self

    def fake_processor(*args: Any, **kwargs: Any) -> FakeProcessor:
        calls["processor"] = (args, kwargs)
        return FakeProcessor()

    def fake_model(*args: Any, **kwargs: Any) -> FakeModel:
        calls["model"] = (args, kwargs)
        return FakeModel()

    monkeypatch.setattr(molmo, "check_cuda", lambda: "Fake GPU")
    monkeypatch.setattr(transformers.AutoProcessor, "from_pretrained", fake_processor)
    monkeypatch.setattr(transformers.AutoModelForCausalLM, "from_pretrained", fake_model)
    backend = MolmoBackend(str(weights_dir))
    assert backend.name == "molmo-7b-o-bnb-4bit" and not backend.is_oracle
    (p_args, p_kw), (m_args, m_kw) = calls["processor"], calls["model"]
    assert p_args == (str(weights_dir),) and p_kw == {"trust_remote_code": True, "local_files_only": True}
    assert m_args == (str(weights_dir),) and m_kw["local_files_only"] is True and m_kw["trust_remote_code"] is True
    assert m_kw["quantization_config"].load_in_4bit and m_kw["device_map"] == {"": "cuda:0"}
    assert backend.yes_ids == {1, 2} and backend.no_ids == {3, 4}


def test_ask_decodes_only_the_new_tokens_and_reads_p_yes(weights_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Molmo's remote-code calling convention (processor.process + model.generate_from_batch), faked on CPU."""
    from types import SimpleNamespace

    from PIL import Image

    from perception.answer_parsing import Answer
    from perception.backends.base import Observation
    from perception.tree import load_question_tree

    words = {1: "Yes", 2: ".", 3: "No", 9: "User:", 10: "<prompt>"}

    class FakeTokenizer:
        unk_token_id = None

        def encode(self, text: str, add_special_tokens: bool = False) -> list[int]:
            return {"Yes": [1], "No": [3]}.get(text, [7, 8])

        def decode(self, ids: Any, skip_special_tokens: bool = True) -> str:
            return " ".join(words[int(i)] for i in ids)

    seen: dict[str, Any] = {}

    class FakeProcessor:
        tokenizer = FakeTokenizer()

        def process(self, images: list[Image.Image], text: str) -> dict[str, Any]:
            seen["text"] = text
            return {"input_ids": torch.tensor([9, 10, 10]), "images": torch.zeros(1, 4)}

    class FakeModel:
        def eval(self) -> FakeModel:
            return self

        def generate_from_batch(self, inputs: dict[str, Any], generation_config: Any, tokenizer: Any) -> Any:
            seen["inputs"], seen["config"] = inputs, generation_config
            scores = torch.full((1, 12), -10.0)
            scores[0, 1], scores[0, 3] = 2.0, 0.0  # P(yes) / (P(yes) + P(no)) = e^2 / (e^2 + 1)
            return SimpleNamespace(sequences=torch.tensor([[9, 10, 10, 1, 2]]), scores=(scores,))

    monkeypatch.setattr(molmo, "check_cuda", lambda: "Fake GPU")
    monkeypatch.setattr(transformers.AutoProcessor, "from_pretrained", lambda *a, **k: FakeProcessor())
    monkeypatch.setattr(transformers.AutoModelForCausalLM, "from_pretrained", lambda *a, **k: FakeModel())
    backend = MolmoBackend(str(weights_dir), max_new_tokens=5)
    backend.device = "cpu"  # the fakes live on the CPU; the real backend refuses anything but CUDA
    tree = load_question_tree()
    question = next(tree.questions())
    answer = backend.ask(Observation(Image.new("RGB", (8, 8))), question, tree.answer_instruction)
    assert seen["text"] == f"{question.text} {tree.answer_instruction}", "Molmo's processor adds the chat turn itself"
    assert seen["inputs"]["input_ids"].shape == (1, 3) and seen["inputs"]["images"].dtype == torch.float16
    assert seen["config"].max_new_tokens == 5 and seen["config"].do_sample is False
    assert seen["config"].stop_strings == "<|endoftext|>"
    assert answer.raw_text == "Yes ." and answer.answer == Answer.YES
    assert answer.probability == pytest.approx(float(torch.sigmoid(torch.tensor(2.0))), rel=1e-4)


@pytest.mark.slow
def test_the_molmo_quantization_config_really_quantizes_a_model_to_4bit(tmp_path: Path) -> None:
    """The exact BitsAndBytesConfig of molmo_load_kwargs, through from_pretrained, on a tiny LLaVA
    (hidden size 64: bitsandbytes' CPU 4-bit needs >= 64) on the CPU: linear layers become Linear4bit."""
    from PIL import Image

    from perception.backends.base import Observation
    from perception.backends.local_vlm import LocalVlmBackend
    from perception.tiny_vlm import build_tiny_vlm
    from perception.tree import load_question_tree

    quantization = molmo_load_kwargs()["quantization_config"]
    folder = build_tiny_vlm(tmp_path / "tiny64", hidden_size=64)
    load_kwargs = {"quantization_config": quantization, "device_map": {"": "cpu"}, "dtype": torch.float32}
    backend = LocalVlmBackend(folder, device="cpu", load_kwargs=load_kwargs)
    kinds = {type(m).__name__ for m in backend.model.modules()}
    assert "Linear4bit" in kinds
    assert backend.model.config.quantization_config.bnb_4bit_quant_type == "nf4"
    tree = load_question_tree()
    answer = backend.ask(Observation(Image.new("RGB", (64, 48))), next(tree.questions()), tree.answer_instruction)
    assert answer.answer in (0, 1, 2) and 0.0 <= answer.probability <= 1.0
