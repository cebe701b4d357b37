"""The task catalogue: every task id and trajectory name of the system, in one place.

A task id names one task of the paper end to end: the sim scene that stages it, the impedance
database entry that holds its gains, the question-tree leaf that infers it, and the success rule
that judges it. A trajectory name is what the controller runs (``task_command_t.trajectory``,
``gain_set_t.trajectory``); several tasks may share one (the four grasps run ``grasp_lift``).
Both travel on the bus as their plain string values, so they live here, in the contract package
that every other package may import.

Each package keys its own part of a task on these enums (one entry per package):

* ``sim_bridge.scenes.SCENES``: the scene template, by :class:`TaskId`;
* ``rt_controller.trajectories.TRAJECTORIES``: the trajectory, by :class:`TrajectoryName`;
* ``retrieval/data/impedance_db.json``: the database entry (``id`` a task id, ``trajectory`` the
  one :data:`TASK_TRAJECTORY` names); ``retrieval.schema.TRAJECTORIES`` is :class:`TrajectoryName`;
* ``perception/data/question_tree.json``: a leaf whose ``task_id`` is the task id;
* ``launcher.success.SUCCESS_RULES``: the success rule, by :class:`TaskId`.

``launcher.task_parts.missing_parts`` lists what a package still lacks for a catalogue entry.

The members are :class:`enum.StrEnum`: equal to (and hashing as) their string values, so a
registry keyed on them is looked up with the string a message carries; their ``repr`` is the
string's, so messages that quote a name read as before.
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import StrEnum
from types import MappingProxyType
from typing import Final

__all__ = ["TASK_TRAJECTORY", "TaskId", "TrajectoryName"]


class _Name(StrEnum):
    def __repr__(self) -> str:
        return repr(self.value)


class TaskId(_Name):
    """A task of the system (= its sim scene name and its impedance database entry id)."""

    FOLLOW_SURFACE = "follow_surface"
    APPLY_PRESSURE = "apply_pressure"
    DUAL_PLACEMENT = "dual_placement"
    TOOL_POKE = "tool_poke"
    GRASP_RIGID = "grasp_rigid"
    GRASP_SOFT = "grasp_soft"
    GRASP_DEFORMABLE = "grasp_deformable"
    GRASP_FRAGILE = "grasp_fragile"
    PLACE_SINGLE = "place_single"


class TrajectoryName(_Name):
    """A trajectory the controller implements."""

    FOLLOW_SURFACE = "follow_surface"
    APPLY_PRESSURE = "apply_pressure"
    DUAL_PLACEMENT = "dual_placement"
    TOOL_POKE = "tool_poke"
    GRASP_LIFT = "grasp_lift"
    PLACE_SINGLE = "place_single"


# The trajectory each task runs (its database entry's ``trajectory`` field must say the same).
TASK_TRAJECTORY: Final[Mapping[TaskId, TrajectoryName]] = MappingProxyType({
    TaskId.FOLLOW_SURFACE: TrajectoryName.FOLLOW_SURFACE,
    TaskId.APPLY_PRESSURE: TrajectoryName.APPLY_PRESSURE,
    TaskId.DUAL_PLACEMENT: TrajectoryName.DUAL_PLACEMENT,
    TaskId.TOOL_POKE: TrajectoryName.TOOL_POKE,
    TaskId.GRASP_RIGID: TrajectoryName.GRASP_LIFT,
    TaskId.GRASP_SOFT: TrajectoryName.GRASP_LIFT,
    TaskId.GRASP_DEFORMABLE: TrajectoryName.GRASP_LIFT,
    TaskId.GRASP_FRAGILE: TrajectoryName.GRASP_LIFT,
    TaskId.PLACE_SINGLE: TrajectoryName.PLACE_SINGLE,
})
