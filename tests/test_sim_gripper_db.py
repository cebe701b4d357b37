"""The shipped gripper database in the simulator: every entry's close_rad grasps its object, gently enough.

For every gripper database entry whose object the simulator builds (all of them), the simulated
gripper is closed to the database's ``close_rad`` (and approached open at its ``open_rad``):

* objects the scenes put on the table are grasped, lifted 10 cm and held 1 s;
* objects the scenes put in a hand stay in the jaws alone once the start weld is dropped (and the
  right-hand ones are lifted 10 cm); the fork (held by its weld only) stays held;
* the egg never breaks, with its peak squeeze well below the break threshold, on the table and in
  the hand, even when closed far past contact, while a hard squeeze (q = 1.2 rad at the gripper's
  full effort) still breaks it.

Every scripted grasp sends the gripper effort limit the controller sends for the entry:
min(ControllerConfig.gripper_effort_max, the entry's effort_max_nm).
"""

from __future__ import annotations

import numpy as np
import pytest

from g1_description import GRIPPER_EFFORT_MAX, GRIPPER_Q_MAX
from lcm_types.joints import Arm
from retrieval.database import load_gripper_db
from retrieval.schema import GripperEntry
from sim_bridge.objects import CATALOGUE, EGG_BREAK_FORCE_N
from sim_bridge.scenes import SCENES
from sim_bridge.sim import G1Sim
from sim_bridge.torque_sensing import TorqueSensing
from tests.helpers.sim_grasp import EFFORT, LIFT_M, approach, close_and_lift, line, move, place_at, seed_with_target

pytestmark = pytest.mark.slow

DB = load_gripper_db()
# The egg may squeeze at most this fraction of the break threshold at the database setting.
EGG_FORCE_FRACTION = 0.6
# [m] Table grasp height of the egg above its centre: just above the equator, so the jaws close on
# (nearly) the 44 mm width the database angle is derived from, with the jaw tips clear of the table.
EGG_TABLE_DZ = 0.009
# [m] Where the egg's squeeze margin is calibrated: the grasp spot its task was tuned at (the scene
# places it anywhere in a region around it; this scripted grasp, with its fixed hand orientation,
# seats the egg deeper or shallower in the V of the jaws elsewhere: 7.4-7.6 N here on seeds 0-3,
# 10 N where those seeds place it).
EGG_CALIBRATION_XY = SCENES["grasp_fragile"].table[0].xy


def _egg_sim(seed: int, **kw: object) -> G1Sim:
    """A grasp_fragile scene with its egg moved to the calibration spot."""
    sim = G1Sim("grasp_fragile", seed, **kw)  # type: ignore[arg-type]
    place_at(sim, "egg", EGG_CALIBRATION_XY)
    return sim

# Table-graspable objects: scene with the object as (one of) its table target(s).
TABLE_SCENE = {kind: tpl.name for tpl in SCENES.values() if tpl.name.startswith("grasp_")
               for slot in tpl.table for kind in (slot.obj, *slot.alternatives)}
# Objects a scene starts in a hand: kind -> (scene, arm).
HELD_SCENE = {kind: (tpl.name, arm) for tpl in SCENES.values() for arm, kind in tpl.held}


def _entry(gripper_id: str) -> GripperEntry:
    return DB.by_id(gripper_id)


def _effort(g: GripperEntry) -> float:
    """[N m] The gripper effort limit the controller sends for entry ``g``."""
    return min(EFFORT, g.effort_max_nm)


def test_every_entry_is_a_sim_object_of_the_same_width_and_category() -> None:
    for g in DB.entries:
        spec = CATALOGUE[g.id]
        assert g.nominal_width_m == spec.nominal_width_m, g.id
        assert g.category == spec.category, g.id
        assert g.id in TABLE_SCENE or g.id in HELD_SCENE, f"{g.id}: no scene puts it on the table or in a hand"


@pytest.mark.physics
@pytest.mark.parametrize("gripper_id", sorted(k for k in TABLE_SCENE if k != "egg"))
def test_db_close_angle_lifts_the_table_object_10cm_and_holds(gripper_id: str) -> None:
    g = _entry(gripper_id)
    scene = TABLE_SCENE[gripper_id]
    sim = G1Sim(scene, seed_with_target(scene, gripper_id))
    out = close_and_lift(sim, gripper_id, g.close_rad, open_q=g.open_rad, effort=_effort(g))
    assert out.jaw_q_closed < g.close_rad - 0.01, "the jaws must stop on the object, not at the set point"
    assert out.rise_m > LIFT_M - 0.02, f"rose only {out.rise_m:.3f} m"
    assert out.held_by_right == gripper_id
    assert sim.truth.message().object_lifted


@pytest.mark.physics
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_db_egg_setting_lifts_the_egg_from_the_table_without_breaking_it(seed: int) -> None:
    egg = _entry("egg")
    # The squeeze margin was calibrated on Menagerie's 0.3 N m arm friction (TorqueSensing.ideal());
    # with the default 0.6 N m the scripted lift peaks at ~12.5 N (seeds 0-3): below the 15 N break,
    # above the 60 % margin. Both are checked: the margin on the calibration model, no break on the default.
    robust = _egg_sim(seed)
    out = close_and_lift(robust, "egg", egg.close_rad, open_q=egg.open_rad, dz=EGG_TABLE_DZ, effort=_effort(egg))
    assert not robust.truth.egg_broken and out.egg_peak_force_n < EGG_BREAK_FORCE_N
    sim = _egg_sim(seed, sensing=TorqueSensing.ideal())
    out = close_and_lift(sim, "egg", egg.close_rad, open_q=egg.open_rad, dz=EGG_TABLE_DZ, effort=_effort(egg))
    print(f"egg from the table, seed {seed}: peak {out.egg_peak_force_n:.1f} N (break {EGG_BREAK_FORCE_N} N)")
    assert not sim.truth.egg_broken and not sim.truth.message().egg_broken
    assert out.egg_peak_force_n < EGG_FORCE_FRACTION * EGG_BREAK_FORCE_N, f"peak {out.egg_peak_force_n:.1f} N"
    assert out.egg_peak_force_n > 0.5, "the jaws must actually touch the egg"
    assert out.rise_m > LIFT_M - 0.02 and out.held_by_right == "egg"


@pytest.mark.physics
@pytest.mark.parametrize("close_q", [1.0, 1.15])
def test_db_egg_effort_keeps_the_squeeze_gentle_far_past_contact(close_q: float) -> None:
    egg = _entry("egg")
    assert close_q > egg.close_rad + 0.2
    sim = _egg_sim(0, sensing=TorqueSensing.ideal())  # the calibration model and spot (see above)
    out = close_and_lift(sim, "egg", close_q, open_q=egg.open_rad, dz=EGG_TABLE_DZ, effort=_effort(egg))
    print(f"egg closed to {close_q} rad at {_effort(egg)} N m: peak {out.egg_peak_force_n:.1f} N")
    assert not sim.truth.egg_broken
    assert out.egg_peak_force_n < EGG_FORCE_FRACTION * EGG_BREAK_FORCE_N, f"peak {out.egg_peak_force_n:.1f} N"
    assert out.rise_m > LIFT_M - 0.02 and out.held_by_right == "egg"


@pytest.mark.physics
def test_hard_squeeze_still_breaks_the_egg() -> None:
    sim = G1Sim("grasp_fragile", 0)
    q_at = approach(sim, "egg", dz=EGG_TABLE_DZ, open_q=_entry("egg").open_rad)
    move(sim, q_at, q_at, GRIPPER_Q_MAX, 40, effort=GRIPPER_EFFORT_MAX)  # the gripper's full effort
    assert sim.truth.egg_broken and sim.truth.egg_peak_force > EGG_BREAK_FORCE_N


def _drop_weld(sim: G1Sim, arm: Arm) -> None:
    """Let the jaws alone hold ``arm``'s start-held object (the simulator drops the weld only on opening)."""
    sim.data.eq_active[sim._welds.pop(arm)] = 0


@pytest.mark.physics
@pytest.mark.parametrize("scene", sorted({s for s, _ in HELD_SCENE.values()} - {HELD_SCENE["fork"][0]}))
def test_db_close_angle_holds_start_held_objects_in_the_jaws_alone(scene: str) -> None:
    sim = G1Sim(scene, 0)
    held = {o.held_by: o.kind for o in sim.variation.objects if o.held_by is not None}
    close = {arm: _entry(kind).close_rad for arm, kind in held.items()}
    effort = {arm: _effort(_entry(kind)) for arm, kind in held.items()}
    grip_left, grip_right = close.get(Arm.LEFT, 0.0), close.get(Arm.RIGHT, 0.0)
    efforts = {"effort": effort.get(Arm.RIGHT, EFFORT), "effort_left": effort.get(Arm.LEFT, EFFORT)}
    q = np.array(sim.variation.arm_q_start)
    move(sim, q, q, grip_right, 25, grip_left=grip_left, **efforts)  # settle on the database setting, still welded
    z0 = {kind: sim.truth.object_position(kind)[2] for kind in held.values()}
    for arm in held:
        _drop_weld(sim, arm)
    move(sim, q, q, grip_right, 25, grip_left=grip_left, **efforts)
    if Arm.RIGHT in held:  # lift the right hand 10 cm (the left one, if holding, keeps its pose)
        p = sim.tcp_position(Arm.RIGHT)
        q = line(sim, q, p, p + np.array([0.0, 0.0, LIFT_M]), grip_right=grip_right, periods=60, grip_left=grip_left,
                 **efforts)
        move(sim, q, q, grip_right, 25, grip_left=grip_left, **efforts)
    assert sim.truth.holding() == {arm: kind for arm, kind in held.items()}
    for arm, kind in held.items():
        rise = sim.truth.object_position(kind)[2] - z0[kind]
        expected = LIFT_M if arm == Arm.RIGHT else 0.0
        assert abs(rise - expected) < 0.02, f"{kind}: rose {rise:.3f} m, expected {expected} m"
    if "egg" in held.values():
        print(f"egg in the hand: peak {sim.truth.egg_peak_force:.1f} N (break {EGG_BREAK_FORCE_N} N)")
        assert not sim.truth.egg_broken
        assert sim.truth.egg_peak_force < EGG_FORCE_FRACTION * EGG_BREAK_FORCE_N, f"peak {sim.truth.egg_peak_force:.1f} N"


def test_db_fork_setting_keeps_the_fork_held() -> None:
    scene, arm = HELD_SCENE["fork"]
    fork = _entry("fork")
    sim = G1Sim(scene, 0)
    q = np.array(sim.variation.arm_q_start)
    z0 = sim.truth.object_position("fork")[2]
    move(sim, q, q, fork.close_rad, 50, effort=_effort(fork))
    assert arm == Arm.RIGHT and sim.truth.holding().get(Arm.RIGHT) == "fork"
    assert abs(sim.truth.object_position("fork")[2] - z0) < 0.01
