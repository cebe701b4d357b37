"""Task trajectories: minimum-jerk segments relative to the start pose, rest at every boundary."""

from __future__ import annotations

import numpy as np
import pytest

from lcm_types.joints import Arm
from rt_controller.trajectories import TRAJECTORIES, min_jerk, sample

START = np.array([[0.3, 0.2, 0.95], [0.3, -0.2, 0.95]])
G_OPEN = np.array([0.1, 0.2])
G_CLOSE = np.array([0.8, 0.9])
DATABASE_NAMES = {"follow_surface", "apply_pressure", "dual_placement", "tool_poke", "grasp_lift", "place_single"}


def at(name: str, t: float, start: np.ndarray = START):
    return sample(TRAJECTORIES[name], t, start=start, gripper_start=np.zeros(2), gripper_open=G_OPEN,
                  gripper_close=G_CLOSE)


def test_every_database_trajectory_exists() -> None:
    assert set(TRAJECTORIES) == DATABASE_NAMES
    for traj in TRAJECTORIES.values():
        assert len(traj.segments) >= 3 and traj.segments[0].name in {"approach", "pregrasp", "clear"}


def test_min_jerk_profile() -> None:
    assert min_jerk(0.0) == (0.0, 0.0, 0.0)
    s, ds, dds = min_jerk(1.0)
    assert (s, ds, dds) == (1.0, 0.0, 0.0)
    assert min_jerk(0.5)[0] == pytest.approx(0.5)


@pytest.mark.parametrize("name", sorted(DATABASE_NAMES))
def test_starts_at_the_start_pose_and_is_smooth(name: str) -> None:
    traj = TRAJECTORIES[name]
    s0 = at(name, 0.0)
    np.testing.assert_allclose(s0.x, START)
    np.testing.assert_allclose(s0.v, 0.0)
    dt = 0.02
    times = np.arange(0.0, traj.duration() + 0.1, dt)
    xs = np.array([at(name, t).x for t in times])
    vs = np.array([at(name, t).v for t in times])
    # Continuous position; velocity consistent with position (no hidden jumps).
    assert np.max(np.abs(np.diff(xs, axis=0))) < 0.003
    np.testing.assert_allclose(np.diff(xs, axis=0) / dt, 0.5 * (vs[1:] + vs[:-1]), atol=2e-3)
    assert at(name, traj.duration() + 1.0).done


@pytest.mark.parametrize("name", sorted(DATABASE_NAMES))
def test_every_segment_end_is_a_rest_point(name: str) -> None:
    traj = TRAJECTORIES[name]
    t = 0.0
    for index, seg in enumerate(traj.segments):
        t += seg.duration
        s = at(name, t - 1e-9)
        assert s.segment_index == index
        np.testing.assert_allclose(s.v, 0.0, atol=1e-6)
        np.testing.assert_allclose(s.a, 0.0, atol=1e-4)


def test_relative_to_the_start_pose() -> None:
    other = START + np.array([0.05, -0.1, 0.1])
    for t in (0.5, 3.0, 6.0):
        np.testing.assert_allclose(at("follow_surface", t, other).x - other, at("follow_surface", t).x - START, atol=1e-12)


def test_arms_the_task_does_not_use_hold_still() -> None:
    for t in np.linspace(0, TRAJECTORIES["grasp_lift"].duration(), 40):
        np.testing.assert_allclose(at("grasp_lift", t).x[Arm.LEFT], START[Arm.LEFT])
    moved = max(np.abs(at("dual_placement", t).x[Arm.LEFT] - START[Arm.LEFT]).max() for t in (2.0, 4.0))
    assert moved > 0.02


def test_grasp_phases_use_the_gain_sets_gripper_targets() -> None:
    traj = TRAJECTORIES["grasp_lift"]
    ends = np.cumsum([s.duration for s in traj.segments])
    names = [s.name for s in traj.segments]
    # closed (narrow) while passing over the objects, open behind them before descending, closed on the object
    assert at("grasp_lift", ends[names.index("clear")]).gripper[Arm.RIGHT] == pytest.approx(G_CLOSE[Arm.RIGHT])
    assert at("grasp_lift", ends[names.index("align")]).gripper[Arm.RIGHT] == pytest.approx(G_OPEN[Arm.RIGHT])
    assert at("grasp_lift", ends[names.index("grasp")]).gripper[Arm.RIGHT] == pytest.approx(G_CLOSE[Arm.RIGHT])
    assert at("place_single", 100.0).gripper[Arm.RIGHT] == pytest.approx(G_OPEN[Arm.RIGHT])
    done = at("dual_placement", 100.0).gripper
    np.testing.assert_allclose(done, G_OPEN)


@pytest.mark.parametrize("name", sorted(TRAJECTORIES))
def test_plan_end_points_are_the_start_plus_each_offset_exactly(name: str) -> None:
    # Every segment's end is start + offset for the arms it moves (one float addition, the same bits
    # as numpy's), where the segment before ended for the others; the grippers are the gain set's
    # open / close targets from the segment that sets them on; durations scale.
    from rt_controller.trajectories import plan

    rng = np.random.default_rng(7)
    traj = TRAJECTORIES[name]
    start, g0 = rng.uniform(-1.0, 1.0, (2, 3)), rng.uniform(0.0, 1.0, 2)
    p = plan(traj, start=start, gripper_start=g0, gripper_open=G_OPEN, gripper_close=G_CLOSE, time_scale=1.7)
    x, g = start.copy(), g0.copy()
    for k, seg in enumerate(traj.segments):
        assert p.x_from[k].tobytes() == x.tobytes() and p.g_from[k].tobytes() == g.tobytes()
        for arm, off in seg.offset.items():
            x[arm] = start[arm] + np.asarray(off)
        for arm, how in seg.gripper.items():
            g[arm] = G_OPEN[arm] if how == "open" else G_CLOSE[arm]
        assert p.x_to[k].tobytes() == x.tobytes() and p.g_to[k].tobytes() == g.tobytes()
        assert p.duration[k] == seg.duration * 1.7
    assert p.t_end.tobytes() == np.cumsum(p.duration).tobytes()
    assert p.x_from.dtype == p.x_to.dtype == p.g_from.dtype == p.g_to.dtype == np.float64
