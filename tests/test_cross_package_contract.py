"""Names that two packages must agree on, checked against each other (no package imports the other)."""

from __future__ import annotations

from lcm_types.tasks import TaskId
from perception.tree import load_question_tree
from retrieval import schema as retrieval_schema
from retrieval.database import load_gripper_db, load_impedance_db
from rt_controller.trajectories import TRAJECTORIES
from sim_bridge.scenes import scene_names


def test_database_trajectories_are_the_controllers() -> None:
    assert set(retrieval_schema.TRAJECTORIES) == set(TRAJECTORIES)
    for entry in load_impedance_db().entries:
        assert entry.trajectory in TRAJECTORIES, entry.id


def test_scenes_tasks_and_tree_leaves_name_the_catalogue_tasks() -> None:
    task_ids = {e.id for e in load_impedance_db().entries}
    assert task_ids == set(TaskId)
    assert set(scene_names()) == task_ids
    assert set(load_question_tree().task_ids) == task_ids


def test_gripper_entries_are_the_nine_objects() -> None:
    ids = {e.id for e in load_gripper_db().entries}
    assert ids == {"egg", "sauce_bottle", "massage_ball", "fork", "tomato", "banana", "sponge", "cup", "tennis_ball"}
