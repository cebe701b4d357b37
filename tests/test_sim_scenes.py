"""Every scene compiles and runs 1 s cleanly; variations are deterministic per seed and differ across seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sim_bridge.camera import HeadCamera
from sim_bridge.scenes import TABLE_TOP_Z, sample_variation, scene_names
from sim_bridge.sim import G1Sim

DB_TASKS = ["follow_surface", "apply_pressure", "dual_placement", "tool_poke", "grasp_rigid", "grasp_soft",
            "grasp_deformable", "grasp_fragile", "place_single"]


def test_scene_names_match_database_task_ids() -> None:
    assert scene_names() == DB_TASKS


@pytest.mark.parametrize("scene", DB_TASKS)
def test_scene_steps_one_second_without_warnings(scene: str) -> None:
    sim = G1Sim(scene, 0)
    for _ in range(50):
        sim.advance()
    assert all(w.number == 0 for w in sim.data.warning), [w.number for w in sim.data.warning]
    assert np.all(np.isfinite(sim.data.qpos))
    gt = sim.ground_truth()
    assert not gt.egg_broken
    desc = json.loads(gt.scene_description)
    assert desc["scene"] == scene and desc["objects"]
    for arm, held in zip(("left", "right"), (sim.variation.held_by(0), sim.variation.held_by(1)), strict=True):
        assert desc["hands"][arm] == (held.name if held else None)
    for o in sim.variation.objects:
        if o.held_by is None:  # nothing fell off the table or jumped
            assert sim.object_position(o.name)[2] > TABLE_TOP_Z - 0.01


def test_variation_is_deterministic_and_seeds_differ() -> None:
    a, b, c = sample_variation("grasp_rigid", 5), sample_variation("grasp_rigid", 5), sample_variation("grasp_rigid", 6)
    assert a.objects == b.objects and np.array_equal(a.arm_q_start, b.arm_q_start) and a.camera_pos_offset == b.camera_pos_offset
    assert a.objects[0].pos != c.objects[0].pos and not np.array_equal(a.arm_q_start, c.arm_q_start)


@pytest.mark.slow
@pytest.mark.parametrize("scene", DB_TASKS)
def test_head_camera_sees_the_task_objects(scene: str) -> None:
    sim = G1Sim(scene, 0)
    cam = HeadCamera(sim.model, 320, 240)
    try:
        seg = cam.render_segmentation(sim.data)
        rgb = cam.render(sim.data)
    finally:
        cam.close()
    assert rgb.shape == (240, 320, 3) and rgb.std() > 10
    seen_geoms = set(np.unique(seg[..., 0][seg[..., 1] == 5]).tolist())  # mjOBJ_GEOM
    for o in sim.variation.objects:
        if o.kind.startswith(("block", "can", "box")):
            continue
        geoms = set(np.flatnonzero(sim.model.geom_bodyid == sim.model.body(o.name).id).tolist())
        assert geoms & seen_geoms, f"{o.name} not visible from the head camera"


@pytest.mark.parametrize("scene", DB_TASKS)
def test_scene_description_parses_with_the_perception_oracle(scene: str) -> None:
    parser = pytest.importorskip("perception.scene_description")
    sim = G1Sim(scene, 1)
    parsed = parser.parse_scene_description(sim.ground_truth().scene_description)
    assert parsed.scene == scene
    for arm, hand in ((0, "left"), (1, "right")):
        held = sim.variation.held_by(arm)
        assert parsed.held_kind(hand) == (held.kind if held else None)
    for o in sim.variation.objects:
        if o.held_by is None:
            assert parsed.on_table(o.kind)
