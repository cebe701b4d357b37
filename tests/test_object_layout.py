"""Tasks laid out from their objects: the anchor from the START's estimates, and every refusal's reason."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lcm_types.joints import Arm
from lcm_types.tasks import TASK_TRAJECTORY
from rt_controller.config import ControllerConfig
from rt_controller.object_layout import object_anchor, task_legs, waypoint_outside
from rt_controller.testing import object_estimate
from rt_controller.trajectories import TRAJECTORIES
from sim_bridge.scenes import NOMINAL_ARM_Q, SCENES, TABLE_TOP_Z, _robot_kinematics

CFG = ControllerConfig()
ANCHOR = np.array([[0.42, 0.174, 0.878], [0.42, -0.174, 0.878]])
KW = {"uncertainty_max_m": CFG.object_uncertainty_max, "shift_max_m": CFG.object_shift_max,
      "region_lo": CFG.object_region_lo, "region_hi": CFG.object_region_hi}


def _tuned(traj_name: str, arm: Arm) -> np.ndarray:
    """Where the task's object stood, in the world, when its offsets were tuned from ANCHOR."""
    return ANCHOR[arm] + np.asarray(TRAJECTORIES[traj_name].object_at[arm])


def test_object_at_is_the_scenes_tuned_placement_relative_to_the_nominal_hand_start() -> None:
    """Each trajectory's object_at is its scene's tuned object xy (table height) minus the nominal TCP."""
    nominal_tcp = _robot_kinematics()[4]
    assert NOMINAL_ARM_Q  # the pose the TCPs above are computed at
    for scene, tpl in SCENES.items():
        traj = TRAJECTORIES[TASK_TRAJECTORY[scene]]
        slots = list(tpl.table)
        assert sorted(traj.object_at) == sorted({Arm.RIGHT} if len(slots) == 1 else {Arm.LEFT, Arm.RIGHT}), scene
        for arm in traj.object_at:
            slot = slots[0] if len(slots) == 1 else next(s for s in slots if (s.xy[1] > 0) == (arm == Arm.LEFT))
            want = np.array([slot.xy[0], slot.xy[1], TABLE_TOP_Z]) - nominal_tcp[arm]
            assert np.allclose(traj.object_at[arm], want, atol=5e-4), (scene, arm)


def test_no_objects_keeps_the_anchor_and_an_object_shifts_only_its_arm() -> None:
    traj = TRAJECTORIES["grasp_lift"]
    anchor, reason = object_anchor(traj, [], ANCHOR, **KW)
    assert reason is None and np.array_equal(anchor, ANCHOR)
    shift = np.array([-0.04, 0.05, 0.0])
    at = _tuned("grasp_lift", Arm.RIGHT) + shift
    anchor, reason = object_anchor(traj, [object_estimate(Arm.RIGHT, at, obj="cup")], ANCHOR, **KW)
    assert reason is None
    assert np.allclose(anchor[Arm.RIGHT], ANCHOR[Arm.RIGHT] + shift)
    assert np.array_equal(anchor[Arm.LEFT], ANCHOR[Arm.LEFT])


def test_every_segment_keeps_its_tuned_relation_to_the_object() -> None:
    """Laid out from an object 4 cm back and 5 cm left, every waypoint moves by exactly that."""
    for name, traj in TRAJECTORIES.items():
        shift = np.array([-0.04, 0.05, 0.0])
        objs = [object_estimate(arm, _tuned(name, arm) + shift) for arm in traj.object_at]
        anchor, reason = object_anchor(traj, objs, ANCHOR, **KW)
        assert reason is None, name
        tuned, moved = task_legs(traj, ANCHOR), task_legs(traj, anchor)
        for a, b in zip(tuned, moved, strict=True):
            for arm in traj.arms:
                assert np.allclose(b.x_to_world[arm] - a.x_to_world[arm], shift), (name, arm)


@pytest.mark.parametrize(("change", "words"), [
    ({"uncertainty": 0.03}, "too uncertain"),
    ({"position": (0.9, -0.15, TABLE_TOP_Z)}, "off the table"),
    ({"position": (0.30, -0.15, 0.40)}, "off the table"),
    ({"position": (math.nan, -0.15, TABLE_TOP_Z)}, "not finite"),
    ({"uncertainty": math.inf}, "not finite"),
    ({"arm": Arm.LEFT}, "does not lay out"),
    ({"position": (0.20, -0.40, TABLE_TOP_Z)}, "object_shift_max"),
])
def test_a_bad_estimate_is_refused_with_its_reason(change: dict, words: str) -> None:
    traj = TRAJECTORIES["grasp_lift"]
    kw = {"position": tuple(_tuned("grasp_lift", Arm.RIGHT)), "uncertainty": 0.005, "arm": Arm.RIGHT}
    kw.update(change)
    est = object_estimate(kw["arm"], kw["position"], uncertainty=kw["uncertainty"], obj="egg")
    anchor, reason = object_anchor(traj, [est], ANCHOR, **KW)
    assert reason is not None and words in reason, reason
    assert np.array_equal(anchor, ANCHOR)


def test_the_bimanual_task_needs_both_plates_once() -> None:
    traj = TRAJECTORIES["dual_placement"]
    left = object_estimate(Arm.LEFT, _tuned("dual_placement", Arm.LEFT), obj="plate")
    right = object_estimate(Arm.RIGHT, _tuned("dual_placement", Arm.RIGHT), obj="plate")
    assert object_anchor(traj, [left, right], ANCHOR, **KW)[1] is None
    reason = object_anchor(traj, [left], ANCHOR, **KW)[1]
    assert reason is not None and "no position for the right arm" in reason
    reason = object_anchor(traj, [left, left], ANCHOR, **KW)[1]
    assert reason is not None and "two object estimates" in reason
    reason = object_anchor(traj, [left, right, right], ANCHOR, **KW)[1]
    assert reason is not None and "at most 2" in reason


def test_a_waypoint_outside_the_workspace_box_is_named() -> None:
    traj = TRAJECTORIES["grasp_lift"]
    lo, hi = np.array(CFG.workspace_lo), np.array(CFG.workspace_hi)
    assert waypoint_outside(task_legs(traj, ANCHOR), [Arm.RIGHT], lo, hi) is None
    low = ANCHOR.copy()
    low[Arm.RIGHT, 2] = 0.60  # the grasp 13 cm below this is under the box's floor (0.55 m)
    reason = waypoint_outside(task_legs(traj, low), [Arm.RIGHT], lo, hi)
    assert reason is not None and "axis z" in reason


@pytest.mark.physics
@pytest.mark.parametrize(("shift", "uncertainty", "words"), [
    ((0.06, 0.0, 0.0), 0.005, "out of reach"),  # a cup 6 cm farther forward than tuned: the arm cannot reach it
    ((0.0, 0.0, 0.0), 0.05, "too uncertain"),
    ((0.40, 0.0, 0.0), 0.005, "off the table"),
])
def test_the_controller_refuses_a_start_it_cannot_lay_out_and_publishes_why(shift: tuple, uncertainty: float,
                                                                            words: str) -> None:
    """The real controller and simulator: the START is refused at its tick, the reason is in the status's
    last rejection, and the task never runs."""
    from launcher.sim_episode import run_task_episode

    scene = "grasp_rigid"
    tuned = SCENES[scene].table[0].xy  # the shift is from where the task was tuned with the cup
    at = (tuned[0] + shift[0], tuned[1] + shift[1], TABLE_TOP_Z + shift[2])
    rec = run_task_episode(scene, 0, objects=[object_estimate(Arm.RIGHT, at, uncertainty=uncertainty, obj="cup")],
                           settle_ticks=5, max_ticks=40)
    assert not rec.ran and not rec.samples
    assert any(words in r for r in rec.rejections), rec.rejections


@pytest.mark.physics
def test_a_start_with_the_objects_position_connects_to_its_anchor_first() -> None:
    """An object away from its tuned spot: the START runs a connecting move ("connect" segments) to the
    object's anchor, then the task's own segments."""
    from launcher.sim_episode import ground_truth_objects, run_task_episode
    from sim_bridge.sim import G1Sim

    scene, seed = "grasp_fragile", 1
    objs = ground_truth_objects(G1Sim(scene, seed))
    assert len(objs) == 1 and objs[0].is_oracle and objs[0].object == "egg"
    rec = run_task_episode(scene, seed, objects=objs, max_ticks=200)
    segments = [s.segment for s in rec.samples]
    assert segments and segments[0] == "connect" and "clear" in segments, sorted(set(segments))
    assert not rec.rejections and not rec.faults
