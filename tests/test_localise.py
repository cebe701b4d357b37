"""Where the objects are: deprojection against known geometry, each backend's localisation, the label's positions.

Real renders (MuJoCo, the sim bridge's head camera and its aligned depth): a point rendered at a
known position comes back within a few mm; the scene oracle returns the ground truth flagged as an
oracle; a pointing backend's answer goes through the depth; ``simcnn``'s keypoint head finds the
objects of the committed renders (``tests/data/simcnn_batch``) within a few pixels; the published
``task_label_t`` carries the positions, and "unknown" carries none.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

os.environ.setdefault("MUJOCO_GL", "egl")

from launcher.placement import first_frame
from perception.backends.base import POINTING_SIGMA_M, Backend, BackendAnswer, Observation
from perception.backends.oracle import SceneOracleBackend
from perception.errors import PointingError
from perception.infer import infer_task
from perception.localise import CameraView, from_footprint_pixel
from perception.pointing import PointAnswer, parse_points
from perception.simcnn.labels import oracle_leaf
from perception.simcnn.weights import load_weights
from perception.tree import Leaf, Locate, Question, load_question_tree
from runtime.scene_description import SceneDescription
from sim_bridge.scenes import TABLE_TOP_Z
from sim_bridge.sim import G1Sim

BATCH = Path(__file__).resolve().parent / "data" / "simcnn_batch"


def _frame(scene: str, seed: int) -> tuple[G1Sim, Image.Image, CameraView]:
    """The sim bridge's first frame of (scene, seed): colour and the camera with its aligned depth."""
    sim = G1Sim(scene, seed)
    return (sim, *first_frame(sim, scene, seed))


def _footprint(sim: G1Sim, name: str) -> np.ndarray:
    p = sim.truth.object_position(name)
    return np.array([p[0], p[1], TABLE_TOP_Z])


@pytest.mark.parametrize(("scene", "seed", "name"), [
    ("grasp_rigid", 4100, None), ("grasp_fragile", 4101, "egg"), ("tool_poke", 4102, "tomato"),
    ("place_single", 4103, "plate"), ("dual_placement", 4104, "left_plate"), ("apply_pressure", 4105, "cushion"),
])
def test_a_footprint_pixel_comes_back_as_its_point_within_a_few_mm(scene: str, seed: int, name: str | None) -> None:
    """Project the ground-truth footprint centre, deproject its pixel: the table height comes from the
    depth around it (a plate or cushion under the pixel is not the table) and the point is within 2 mm."""
    sim, _, view = _frame(scene, seed)
    obj = next(o for o in sim.variation.objects if o.held_by is None and (name is None or o.name == name))
    truth = _footprint(sim, obj.name)
    u, v = view.project(truth)
    est, why = from_footprint_pixel(Locate(1, obj.kind), float(u), float(v), view, confidence=1.0, sigma_px=2.0,
                                    method="test")
    assert est is not None, why
    assert abs(est.position[2] - TABLE_TOP_Z) < 0.002
    assert np.linalg.norm(np.array(est.position) - truth) < 0.002
    assert 0.001 < est.uncertainty < 0.01  # 2 px at ~0.5 m: a few mm


def test_the_top_of_a_cup_is_measured_from_the_depth() -> None:
    sim, _, view = _frame("grasp_rigid", 4110)
    cup = next(o for o in sim.variation.objects if o.kind in ("cup", "sauce_bottle"))
    assert cup.kind == "cup", "seed 4110 must show a cup (pick another seed if the scene changed)"
    top = view.top_height(_footprint(sim, cup.name))
    body = sim.truth.object_position(cup.name)
    assert abs(top - (TABLE_TOP_Z + 2 * (body[2] - TABLE_TOP_Z))) < 0.01  # the body origin is at half height


def test_a_pixel_off_the_image_or_without_depth_gives_a_reason_not_a_position() -> None:
    _, _, view = _frame("grasp_rigid", 4100)
    est, why = from_footprint_pixel(Locate(1, "cup"), 900.0, 100.0, view, confidence=1.0, sigma_px=1.0, method="t")
    assert est is None and "off the image" in why
    blind = CameraView(view.width, view.height, view.pinhole, view.position, view.rotation, None)
    est, why = from_footprint_pixel(Locate(1, "cup"), 320.0, 400.0, blind, confidence=1.0, sigma_px=1.0, method="t")
    assert est is None and "no depth" in why
    est, why = from_footprint_pixel(Locate(1, "cup"), 320.0, 400.0, blind, confidence=1.0, sigma_px=1.0, method="t",
                                    table_z=TABLE_TOP_Z)
    assert est is not None and est.position[2] == TABLE_TOP_Z


def test_the_oracle_locates_the_ground_truth_flagged_as_an_oracle() -> None:
    sim, image, view = _frame("dual_placement", 4120)
    desc = SceneDescription.from_json(sim.truth.message().scene_description)
    result = infer_task(load_question_tree(), SceneOracleBackend(), Observation(image, desc, camera=view))
    assert result.task_id == "dual_placement" and not result.localisation_reason
    by_arm = {e.arm: e for e in result.objects}
    assert sorted(by_arm) == [0, 1]
    for arm, name in ((0, "left_plate"), (1, "right_plate")):
        e = by_arm[arm]
        assert e.is_oracle and e.method == "scene-oracle" and e.uncertainty == 0.0 and e.object == "plate"
        assert np.allclose(e.position, _footprint(sim, name), atol=1e-3)
        assert np.allclose(e.pixel, view.project(_footprint(sim, name)), atol=0.1)  # the description rounds to 0.1 mm
    msg = result.to_message(1)
    assert msg.num_objects == 2 and msg.objects[0].is_oracle and msg.localisation_reason == ""


class _Pointer(Backend):
    """A pointing backend that answers from a fixed text (what a VLM's generate returned)."""

    name = "test-pointer"

    def __init__(self, text: str) -> None:
        self.text = text

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        raise NotImplementedError

    def point(self, image: Image.Image, object_words: str) -> PointAnswer:
        return parse_points(self.text)


def test_a_pointing_answer_goes_through_the_depth_and_a_malformed_one_gives_a_reason() -> None:
    sim, image, view = _frame("tool_poke", 4130)
    truth = _footprint(sim, "tomato")
    body = np.array(sim.truth.object_position("tomato"))
    u, v = view.project(body)  # the visible middle of the tomato, as a VLM points at it
    pct = (100 * (u + 0.5) / view.width, 100 * (v + 0.5) / view.height)
    leaf = Leaf("leaf", "poke", "tool_poke", (Locate(1, "tomato"),))
    where = _Pointer(f'<point x="{pct[0]:.1f}" y="{pct[1]:.1f}" alt="tomato">tomato</point>').locate(
        Observation(image, camera=view), leaf)
    assert not where.reason and len(where.estimates) == 1
    e = where.estimates[0]
    assert e.method == "test-pointer-point+depth" and e.uncertainty == POINTING_SIGMA_M and not e.is_oracle
    # on the visible surface: within the tomato's radius of its centre, on the table's height
    assert math.hypot(e.position[0] - truth[0], e.position[1] - truth[1]) < 0.035
    assert abs(e.position[2] - TABLE_TOP_Z) < 0.002
    where = _Pointer("There is no tomato in the image.").locate(Observation(image, camera=view), leaf)
    assert not where.estimates and "tomato" in where.reason and "no <point>" in where.reason
    with pytest.raises(PointingError):
        parse_points("There is no tomato in the image.")
    where = _Pointer('<point x="50" y="50">x</point>').locate(Observation(image), leaf)
    assert not where.estimates and "HEAD_CAMERA_DEPTH" in where.reason


def test_an_unknown_label_carries_no_positions() -> None:
    sim, image, view = _frame("ood_empty_table", 4140)
    desc = SceneDescription.from_json(sim.truth.message().scene_description)
    assert oracle_leaf(load_question_tree(), desc) is None
    result = infer_task(load_question_tree(), SceneOracleBackend(), Observation(image, desc, camera=view))
    assert result.label == "unknown" and result.objects == () and result.to_message(1).num_objects == 0


def test_the_keypoint_head_finds_the_committed_renders_objects_within_a_few_pixels() -> None:
    """The committed model's keypoint head on the fixed batch (seeds no training used): median error
    within 1.5 px, every keypoint within 6 px at the 192 x 144 input (a pixel there is ~5 mm on the table)."""
    import torch

    from perception.simcnn.augment import normalise_batch
    from perception.simcnn.dataset import load_image_array, load_labelled_folder
    from perception.simcnn.network import decode_keypoints

    loaded = load_weights()
    assert loaded.model.num_keypoints == 2 and loaded.keypoint_error_px
    kps = json.loads((BATCH / "keypoints.json").read_text())
    items = load_labelled_folder(BATCH, BATCH / "answers.json", loaded.question_ids)
    with torch.inference_mode():
        _, kmap = loaded.model.forward_all(normalise_batch(torch.from_numpy(load_image_array(items))))
        uv, conf = decode_keypoints(kmap, 2)
    errors = []
    for i, it in enumerate(items):
        for arm, want in kps.get(it.path.name, {}).items():
            k = 0 if arm == "left" else 1
            errors.append(float(np.linalg.norm(uv[i, k].numpy() - np.asarray(want))))
            assert float(conf[i, k]) > 0.3, (it.path.name, arm)
    assert len(errors) >= 20
    assert float(np.median(errors)) < 1.5 and max(errors) < 6.0, sorted(errors)[-5:]
