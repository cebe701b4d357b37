"""What each package still lacks for the tasks of the catalogue (:mod:`lcm_types.tasks`).

A task of the catalogue needs one part in each package, keyed on its :class:`~lcm_types.tasks.TaskId`
(or, for the controller, on its :class:`~lcm_types.tasks.TrajectoryName`):

=============  ====================  ==================================================================
package        part                  where
=============  ====================  ==================================================================
sim_bridge     scene template        ``sim_bridge/scenes.py`` ``SCENES``
rt_controller  trajectory            ``rt_controller/trajectories.py`` ``TRAJECTORIES``
retrieval      schema trajectory     ``retrieval/schema.py`` ``TRAJECTORIES`` (derived from the catalogue)
retrieval      impedance entry       ``retrieval/data/impedance_db.json`` (``trajectory`` as the catalogue)
retrieval      gripper entry         ``retrieval/data/gripper_db.json``: each object a hand holds or grasps
perception     question-tree leaf    ``perception/data/question_tree.json`` (``task_ids`` and a leaf)
launcher       success rule          ``launcher/success.py`` ``SUCCESS_RULES``
=============  ====================  ==================================================================

:func:`missing_parts` is a pure function of those registries (:class:`TaskParts`), so a test can
hand it a registry with a part removed; :func:`shipped_parts` loads the real ones. Parts that name
a task the catalogue does not know are reported too. ``python -m launcher.task_parts`` prints the
list (exit 1 when anything is missing).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

from lcm_types.joints import Arm
from lcm_types.tasks import TASK_TRAJECTORY, TaskId, TrajectoryName

__all__ = ["MissingPart", "TaskParts", "missing_parts", "shipped_parts"]


@dataclass(frozen=True)
class MissingPart:
    """One part a package lacks (or has in excess) for one task."""

    package: str
    part: str
    task: str
    problem: str

    def __str__(self) -> str:
        return f"{self.package}: {self.part} of task {self.task!r}: {self.problem}"


@dataclass(frozen=True)
class TaskParts:
    """Every package's task registry (what :func:`missing_parts` checks).

    Attributes:
        scenes: ``sim_bridge.scenes.SCENES`` (task id -> ``SceneTemplate``).
        trajectories: ``rt_controller.trajectories.TRAJECTORIES`` (name -> ``TaskTrajectory``).
        schema_trajectories: ``retrieval.schema.TRAJECTORIES``.
        impedance_trajectory: task id -> trajectory of each impedance database entry.
        gripper_ids: the gripper database's object ids.
        tree_task_ids: the question tree's ``task_ids``.
        tree_leaf_tasks: the ``task_id`` of every leaf of the question tree.
        success_rules: ``launcher.success.SUCCESS_RULES``.
    """

    scenes: Mapping[str, Any]
    trajectories: Mapping[str, Any]
    schema_trajectories: frozenset[str]
    impedance_trajectory: Mapping[str, str]
    gripper_ids: frozenset[str]
    tree_task_ids: tuple[str, ...]
    tree_leaf_tasks: tuple[str, ...]
    success_rules: Mapping[str, Any]


def shipped_parts() -> TaskParts:
    """The registries of the packages as shipped (databases and tree from their default files)."""
    from launcher.success import SUCCESS_RULES
    from perception.tree import load_question_tree
    from retrieval.database import load_gripper_db, load_impedance_db
    from retrieval.schema import TRAJECTORIES as SCHEMA_TRAJECTORIES
    from rt_controller.trajectories import TRAJECTORIES
    from sim_bridge.scenes import SCENES

    tree = load_question_tree()
    return TaskParts(
        scenes=SCENES, trajectories=TRAJECTORIES, schema_trajectories=frozenset(SCHEMA_TRAJECTORIES),
        impedance_trajectory={e.id: e.trajectory for e in load_impedance_db().entries},
        gripper_ids=frozenset(e.id for e in load_gripper_db().entries),
        tree_task_ids=tree.task_ids, tree_leaf_tasks=tuple(leaf.task_id for leaf in tree.leaves()),
        success_rules=SUCCESS_RULES)


def _gripper_objects(scene: Any, trajectory: Any) -> set[str]:
    """Object kinds a gripper entry must exist for: what a hand holds, else (a grasp) the target's kinds."""
    held = {kind for _arm, kind in scene.held}
    if held:
        return held
    from rt_controller.trajectories import closes_gripper

    if trajectory is None or not any(closes_gripper(trajectory, arm) for arm in Arm):
        return set()
    return {k for slot in scene.table if slot.obj == scene.target for k in (slot.obj, *slot.alternatives)}


def _task_missing(parts: TaskParts, task: str, trajectory: str) -> Iterator[MissingPart]:
    scene = parts.scenes.get(task)
    if scene is None:
        yield MissingPart("sim_bridge", "scene template", task, "no entry in sim_bridge/scenes.py SCENES")
    if trajectory not in parts.trajectories:
        yield MissingPart("rt_controller", "trajectory", task,
                          f"trajectory {trajectory!r} not in rt_controller/trajectories.py TRAJECTORIES")
    if trajectory not in parts.schema_trajectories:
        yield MissingPart("retrieval", "schema trajectory", task, f"trajectory {trajectory!r} not in retrieval/schema.py")
    if task not in parts.impedance_trajectory:
        yield MissingPart("retrieval", "impedance entry", task, "no entry in retrieval/data/impedance_db.json")
    elif parts.impedance_trajectory[task] != trajectory:
        yield MissingPart("retrieval", "impedance entry", task, f"trajectory {parts.impedance_trajectory[task]!r}, "
                          f"the catalogue says {trajectory!r}")
    if scene is not None:
        for kind in sorted(_gripper_objects(scene, parts.trajectories.get(trajectory)) - parts.gripper_ids):
            yield MissingPart("retrieval", "gripper entry", task, f"object {kind!r} not in retrieval/data/gripper_db.json")
    if task not in parts.tree_task_ids:
        yield MissingPart("perception", "question-tree leaf", task, "not in task_ids of perception/data/question_tree.json")
    if task not in parts.tree_leaf_tasks:
        yield MissingPart("perception", "question-tree leaf", task, "no leaf in perception/data/question_tree.json")
    if task not in parts.success_rules:
        yield MissingPart("launcher", "success rule", task, "no entry in launcher/success.py SUCCESS_RULES")


def _unknown(package: str, part: str, names: Iterable[str], known: Iterable[str]) -> Iterator[MissingPart]:
    for name in sorted(set(names) - set(known)):
        yield MissingPart(package, part, name, "names a task the catalogue (lcm_types/tasks.py TaskId) does not know")


def missing_parts(parts: TaskParts, task_trajectory: Mapping[TaskId, TrajectoryName] = TASK_TRAJECTORY) -> list[MissingPart]:
    """Every part a package lacks for a catalogue task, and every part that names an unknown task.

    Args:
        parts: the packages' registries (:func:`shipped_parts`).
        task_trajectory: the catalogue (task id -> trajectory); every :class:`TaskId` must be in it.

    Returns:
        The problems, catalogue order then package order; empty when every task is complete.
    """
    out = [MissingPart("lcm_types", "catalogue trajectory", t, "no entry in lcm_types/tasks.py TASK_TRAJECTORY")
           for t in TaskId if t not in task_trajectory]
    for task, trajectory in task_trajectory.items():
        out.extend(_task_missing(parts, task, trajectory))
    out.extend(_unknown("sim_bridge", "scene template", parts.scenes, task_trajectory))
    out.extend(_unknown("retrieval", "impedance entry", parts.impedance_trajectory, task_trajectory))
    out.extend(_unknown("perception", "question-tree leaf", [*parts.tree_task_ids, *parts.tree_leaf_tasks], task_trajectory))
    out.extend(_unknown("launcher", "success rule", parts.success_rules, task_trajectory))
    return out


def main() -> int:
    """Print what is missing per package; exit 1 when anything is."""
    problems = missing_parts(shipped_parts())
    for p in problems:
        print(p)
    if not problems:
        print(f"every package has every part of the {len(TaskId)} catalogue tasks")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
