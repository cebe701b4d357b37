"""The task catalogue (lcm_types.tasks) and what every package keys on it (launcher.task_parts)."""

from __future__ import annotations

import dataclasses
import json

import pytest

from launcher.task_parts import MissingPart, TaskParts, missing_parts, shipped_parts
from lcm_types.tasks import TASK_TRAJECTORY, TaskId, TrajectoryName


@pytest.fixture(scope="module")
def parts() -> TaskParts:
    return shipped_parts()


def _new_problems(parts: TaskParts, **changes: object) -> list[MissingPart]:
    """What ``changes`` to the shipped registries add to their problems (so these tests stay about the
    checker while a task is being added)."""
    before = set(missing_parts(parts))
    return [p for p in missing_parts(dataclasses.replace(parts, **changes)) if p not in before]  # type: ignore[arg-type]


def test_every_catalogue_task_has_its_part_in_every_package(parts: TaskParts) -> None:
    problems = missing_parts(parts)
    assert not problems, "parts missing per package:\n" + "\n".join(str(p) for p in problems)


def test_the_catalogue_names_each_task_and_trajectory_once() -> None:
    assert set(TASK_TRAJECTORY) == set(TaskId)
    assert set(TASK_TRAJECTORY.values()) == set(TrajectoryName)  # no trajectory without a task


def test_names_read_and_hash_as_their_wire_strings() -> None:
    assert TaskId.GRASP_FRAGILE == "grasp_fragile" and {TaskId.GRASP_FRAGILE: 1}["grasp_fragile"] == 1
    assert repr(TrajectoryName.GRASP_LIFT) == "'grasp_lift'" and f"{TrajectoryName.GRASP_LIFT}" == "grasp_lift"
    assert json.dumps({TaskId.TOOL_POKE: TrajectoryName.TOOL_POKE}) == '{"tool_poke": "tool_poke"}'
    assert type(str(TaskId.TOOL_POKE)) is str


@pytest.mark.parametrize(("field", "package", "part"), [
    ("scenes", "sim_bridge", "scene template"),
    ("impedance_trajectory", "retrieval", "impedance entry"),
    ("success_rules", "launcher", "success rule"),
])
def test_a_task_without_its_part_is_named_with_the_package_and_part(parts: TaskParts, field: str, package: str,
                                                                    part: str) -> None:
    registry = {k: v for k, v in getattr(parts, field).items() if k != TaskId.TOOL_POKE}
    problems = _new_problems(parts, **{field: registry})
    assert [(p.package, p.part, p.task) for p in problems] == [(package, part, "tool_poke")]


def test_a_tree_without_the_leaf_names_perception(parts: TaskParts) -> None:
    tree_ids = tuple(t for t in parts.tree_task_ids if t != TaskId.PLACE_SINGLE)
    leaves = tuple(t for t in parts.tree_leaf_tasks if t != TaskId.PLACE_SINGLE)
    problems = _new_problems(parts, tree_task_ids=tree_ids, tree_leaf_tasks=leaves)
    assert {(p.package, p.part, p.task) for p in problems} == {("perception", "question-tree leaf", "place_single")}


def test_a_missing_trajectory_names_the_controller_for_every_task_that_runs_it(parts: TaskParts) -> None:
    trajectories = {k: v for k, v in parts.trajectories.items() if k != TrajectoryName.GRASP_LIFT}
    problems = _new_problems(parts, trajectories=trajectories)
    grasps = sorted(t for t, traj in TASK_TRAJECTORY.items() if traj == TrajectoryName.GRASP_LIFT)
    assert sorted(p.task for p in problems) == grasps
    assert {(p.package, p.part) for p in problems} == {("rt_controller", "trajectory")}


def test_a_database_entry_on_another_trajectory_is_named(parts: TaskParts) -> None:
    impedance = {**parts.impedance_trajectory, "grasp_soft": "place_single"}
    (problem,) = _new_problems(parts, impedance_trajectory=impedance)
    assert problem == MissingPart("retrieval", "impedance entry", "grasp_soft",
                                  "trajectory 'place_single', the catalogue says 'grasp_lift'")


def test_a_grasped_object_without_a_gripper_entry_is_named(parts: TaskParts) -> None:
    (problem,) = _new_problems(parts, gripper_ids=parts.gripper_ids - {"banana"})
    assert (problem.package, problem.part, problem.task) == ("retrieval", "gripper entry", "grasp_soft")
    assert "'banana'" in problem.problem


def test_a_part_for_a_task_the_catalogue_lacks_is_named(parts: TaskParts) -> None:
    rules = {**parts.success_rules, "stack_cups": parts.success_rules[TaskId.GRASP_RIGID]}
    (problem,) = _new_problems(parts, success_rules=rules)
    assert (problem.package, problem.task) == ("launcher", "stack_cups") and "catalogue" in problem.problem
