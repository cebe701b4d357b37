"""The simcnn backend: the tree walk with probabilities, the uncertainty band, a real (tiny) training run,
the committed weights on a fixed validation batch, fine-tuning, and the batch CLI's JSON lines.

Behaviour only: no wall-clock assertion. The fixed batch (``tests/data/simcnn_batch``: 192x144
head-camera renders of seeds 3000-3001 of every scene, a range no training uses, with their
ground-truth answers in the fine-tuning format and, in ``keypoints.json``, the projected footprint
centres of the task objects) is what the committed model must get right; its keypoints:
``tests/test_localise.py``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from perception.answer_parsing import Answer
from perception.backends import make_backend
from perception.backends.base import Observation
from perception.backends.simcnn import SimCnnBackend
from perception.errors import BackendUnavailableError, PerceptionError
from perception.infer import infer_task
from perception.simcnn.band import UncertaintyBand
from perception.simcnn.dataset import answer_arrays, load_image_array, load_labelled_folder, render_sim_dataset
from perception.simcnn.labels import question_ids
from perception.simcnn.metrics import predict, task_outcomes
from perception.simcnn.model_card import read_card
from perception.simcnn.network import SimCnn
from perception.simcnn.train import ArraySet, TrainConfig, train_model
from perception.simcnn.weights import DEFAULT_WEIGHTS, content_hash, load_weights, save_weights
from perception.tree import load_question_tree

ROOT = Path(__file__).resolve().parent.parent
BATCH = ROOT / "tests" / "data" / "simcnn_batch"


@pytest.fixture(scope="module")
def tree():  # type: ignore[no-untyped-def]
    return load_question_tree()


def _constant_model(tree, p: dict[str, float], path: Path, default: float = 0.02) -> Path:  # type: ignore[no-untyped-def]
    """A weights file whose network ignores the image and outputs p(yes) = ``p`` (else ``default``)."""
    qids = question_ids(tree)
    model = SimCnn(len(qids))
    last = model.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor([math.log(v / (1 - v)) for v in (p.get(q, default) for q in qids)]))
    model.eval()
    save_weights(model, qids, tree.version, path)
    return path


def _image() -> Image.Image:
    return Image.fromarray(np.full((480, 640, 3), 128, np.uint8))


# -- the band -------------------------------------------------------------------------------------
def test_the_band_answers_yes_no_and_unknown_inside_it() -> None:
    band = UncertaintyBand(0.2, 0.8)
    assert [band.answer(p) for p in (0.0, 0.2, 0.21, 0.5, 0.79, 0.8, 1.0)] == [
        Answer.NO, Answer.NO, Answer.UNKNOWN, Answer.UNKNOWN, Answer.UNKNOWN, Answer.YES, Answer.YES]
    assert band.answer(float("nan")) == Answer.UNKNOWN
    hard = UncertaintyBand(0.5, 0.5)
    assert hard.answer(0.49) == Answer.NO and hard.answer(0.51) == Answer.YES
    for low, high in ((0.8, 0.2), (-0.1, 0.5), (0.5, 1.1)):
        with pytest.raises(ValueError, match="uncertainty band"):
            UncertaintyBand(low, high)


# -- the tree walk with probabilities ---------------------------------------------------------------
def test_the_walk_carries_each_questions_probability_and_names_the_model(tree, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    weights = _constant_model(tree, {"left_hand_holds_object": 0.95, "left_hand_holds_bottle": 0.9,
                                     "right_hand_holds_egg": 0.97}, tmp_path / "m.pt")
    backend = make_backend(f"simcnn:{weights}")
    assert isinstance(backend, SimCnnBackend) and not backend.is_oracle
    assert backend.name == f"simcnn:{content_hash(weights.read_bytes())}"
    result = infer_task(tree, backend, Observation(_image()))
    assert result.task_id == "dual_placement" and not result.is_oracle and result.backend == backend.name
    assert [s.question_id for s in result.trace] == ["left_hand_holds_object", "left_hand_holds_bottle", "right_hand_holds_egg"]
    assert [round(s.probability, 3) for s in result.trace] == [0.95, 0.9, 0.97]
    assert all(s.answer == Answer.YES and s.raw_answer.startswith("yes (p=") for s in result.trace)
    msg = result.to_message(1)
    assert msg.backend == backend.name and not msg.is_oracle and [round(s.probability, 2) for s in msg.trace] == [0.95, 0.9, 0.97]


def test_a_probability_in_the_band_ends_in_unknown_never_a_guess(tree, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    weights = _constant_model(tree, {"left_hand_holds_object": 0.55}, tmp_path / "m.pt")
    result = infer_task(tree, SimCnnBackend(weights), Observation(_image()))
    assert result.label == "unknown" and result.task_id is None and len(result.trace) == 1
    step = result.trace[0]
    assert step.answer == Answer.UNKNOWN and round(step.probability, 2) == 0.55 and "uncertainty band" in step.raw_answer
    # The band is configurable: with a hard threshold the same image walks on.
    hard = infer_task(tree, make_backend(f"simcnn:{weights}", uncertainty_band=(0.5, 0.5)), Observation(_image()))
    assert hard.trace[0].answer == Answer.YES and len(hard.trace) > 1


def test_two_yes_in_a_choice_is_unknown_and_no_image_is_a_backend_error(tree, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    weights = _constant_model(tree, {"egg_on_table": 0.9, "cup_on_table": 0.9}, tmp_path / "m.pt")
    backend = SimCnnBackend(weights)
    result = infer_task(tree, backend, Observation(_image()))
    assert result.label == "unknown" and "ambiguous choice 'object_on_table'" in result.unknown_reason
    no_image = infer_task(tree, backend, Observation(None))
    assert no_image.label == "unknown" and "no image" in no_image.unknown_reason


def test_bad_weights_and_specs_are_refused_at_start(tmp_path: Path) -> None:
    with pytest.raises(BackendUnavailableError, match="cannot read weights"):
        make_backend(f"simcnn:{tmp_path / 'missing.pt'}")
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(BackendUnavailableError, match="not a loadable weights file"):
        make_backend(f"simcnn:{tmp_path / 'junk.pt'}")
    with pytest.raises(BackendUnavailableError, match="CPU only"):
        make_backend("simcnn", device="cuda")
    with pytest.raises(BackendUnavailableError, match="uncertainty band"):
        make_backend("simcnn", uncertainty_band=(0.9, 0.1))


# -- training through the real code ---------------------------------------------------------------
@pytest.mark.slow
def test_a_tiny_training_run_renders_labels_trains_and_round_trips(tree, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    items = render_sim_dataset(["grasp_fragile", "ood_empty_table"], [1000, 1001], tmp_path / "cache")
    assert [(i.scene, i.seed) for i in items] == [("grasp_fragile", 1000), ("grasp_fragile", 1001),
                                                 ("ood_empty_table", 1000), ("ood_empty_table", 1001)]
    assert items[0].answers["egg_on_table"] and not items[2].answers["egg_on_table"]
    assert Image.open(items[0].path).size == (192, 144)
    again = render_sim_dataset(["grasp_fragile"], [1000], tmp_path / "cache")  # cached: same file, not re-rendered
    assert again[0].path == items[0].path
    qids = question_ids(tree)
    target, mask = answer_arrays(items, qids)
    data = ArraySet(load_image_array(items), target, mask)
    result = train_model(data, TrainConfig(epochs=1, batch_size=2), val=data, progress=False, log=lambda _: None)
    assert len(result.history) == 1 and math.isfinite(result.history[0]["train_loss"]) and result.best_epoch == 1
    h = save_weights(result.model, qids, tree.version, tmp_path / "w" / "simcnn.pt")
    loaded = load_weights(tmp_path / "w")
    assert loaded.content_hash == h and loaded.question_ids == tuple(qids)
    assert np.allclose(predict(loaded.model, data.images), predict(result.model, data.images), atol=1e-6)


def test_the_train_cli_refuses_overlapping_or_evaluation_seeds(tmp_path: Path) -> None:
    from perception.simcnn.__main__ import main

    assert main(["train", "--train-seeds", "1000:1010", "--val-seeds", "1005:1015", "--out", str(tmp_path)]) == 2
    assert main(["train", "--train-seeds", "0:10", "--val-seeds", "2000:2010", "--out", str(tmp_path)]) == 2


# -- the committed model --------------------------------------------------------------------------
def test_the_committed_weights_load_and_match_their_model_card() -> None:
    loaded = load_weights()
    card = read_card(DEFAULT_WEIGHTS.parent)
    assert card["content_hash"] == loaded.content_hash and card["question_ids"] == list(loaded.question_ids)
    assert DEFAULT_WEIGHTS.stat().st_size < 4 * 2**20  # a few MB at most
    train_seeds = range(*map(int, card["training"]["train_seeds"].split(":")))
    val_seeds = range(*map(int, card["training"]["val_seeds"].split(":")))
    assert not set(train_seeds) & set(val_seeds) and min(train_seeds) >= 1000 and min(val_seeds) >= 1000
    assert "simulator" in card["note"] and "real" in card["note"]


def test_the_committed_model_gets_the_fixed_validation_batch_right(tree) -> None:  # type: ignore[no-untyped-def]
    loaded = load_weights()
    items = load_labelled_folder(BATCH, BATCH / "answers.json", loaded.question_ids)
    assert len(items) == 22
    p = predict(loaded.model, load_image_array(items))
    target, mask = answer_arrays(items, loaded.question_ids)
    answers_right = float((((p > 0.5) == (target > 0.5)) * mask).sum() / mask.sum())
    assert answers_right >= 0.97, answers_right
    scenes = [i.path.name.rsplit("_seed", 1)[0] for i in items]
    outcomes = task_outcomes(p, scenes, [None] * len(items), tree, question_ids=loaded.question_ids, band=UncertaintyBand())
    right = sum(o.correct for o in outcomes)
    assert right >= 20, [(o.scene, o.label) for o in outcomes if not o.correct]


# -- fine-tuning on a labelled folder -------------------------------------------------------------
def test_finetune_reads_a_folder_and_partial_answers(tmp_path: Path) -> None:
    from perception.simcnn.__main__ import main

    qids = list(load_weights().question_ids)
    answers = json.loads((BATCH / "answers.json").read_text())
    names = sorted(answers)[:4]
    partial = {n: dict(list(answers[n].items())[:5]) for n in names}  # only some questions answered
    (tmp_path / "answers.json").write_text(json.dumps(partial))
    items = load_labelled_folder(BATCH, tmp_path / "answers.json", qids)
    _, mask = answer_arrays(items, qids)
    assert mask.sum() == 4 * 5
    out = tmp_path / "tuned"
    assert main(["finetune", "--images", str(BATCH), "--answers", str(tmp_path / "answers.json"), "--out", str(out),
                 "--epochs", "1", "--batch-size", "2", "--val-fraction", "0.25", "--no-progress"]) == 0
    tuned = load_weights(out)
    assert tuned.content_hash != load_weights().content_hash
    assert read_card(out)["training"]["init"] == f"simcnn:{load_weights().content_hash}"
    (tmp_path / "bad.json").write_text(json.dumps({names[0]: {"no_such_question": "yes"}}))
    with pytest.raises(PerceptionError, match="unknown question ids"):
        load_labelled_folder(BATCH, tmp_path / "bad.json", qids)
    (tmp_path / "bad.json").write_text(json.dumps({names[0]: {qids[0]: "maybe"}}))
    with pytest.raises(PerceptionError, match="yes"):
        load_labelled_folder(BATCH, tmp_path / "bad.json", qids)


# -- the batch CLI --------------------------------------------------------------------------------
def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "perception", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, check=False, env={**os.environ})


@pytest.mark.process
def test_batch_infer_prints_one_json_line_per_image_of_files_and_folders(tmp_path: Path) -> None:
    one = BATCH / "tool_poke_seed3000.png"
    out = _run("infer", str(one), str(BATCH), "--backend", "simcnn", "--json", "--log-level", "ERROR")
    assert out.returncode == 0, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]
    assert len(lines) == 1 + 22
    assert lines[0]["image"] == str(one) and lines[1]["image"] == str(BATCH / "apply_pressure_seed3000.png")
    for r in lines:
        assert {"image", "label", "task_id", "trace", "backend", "is_oracle", "unknown_reason"} <= set(r)
        assert r["backend"].startswith("simcnn:") and r["is_oracle"] is False
        assert r["trace"] and all({"question_id", "answer", "probability"} <= set(s) for s in r["trace"])
        assert all(0.0 <= s["probability"] <= 1.0 for s in r["trace"])
        assert (r["task_id"] is None) == (r["label"] == "unknown")
    # The text form shows each question's probability.
    text = _run("infer", str(one), "--backend", "simcnn")
    assert text.returncode == 0 and "p(yes)=0." in text.stdout and "ORACLE" not in text.stdout
    empty = tmp_path / "empty"
    empty.mkdir()
    none = _run("infer", str(empty), "--backend", "simcnn")
    assert none.returncode == 2 and "no image files" in none.stderr
