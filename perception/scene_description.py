"""The simulator's ground-truth scene description, as perception reads it.

The type and its JSON live in the contract package (:mod:`lcm_types.scene_description`: the sim
bridge builds it, perception and the evaluation parse it); this module re-exports it and turns a
parse failure into perception's own :class:`~perception.errors.SceneDescriptionError`. The scene
oracle answers only from objects and hands (:meth:`SceneDescription.held_kind`,
:meth:`SceneDescription.on_table`), never from the scene's task text.
"""

from __future__ import annotations

from typing import Any

from lcm_types import scene_description as _contract
from lcm_types.scene_description import HANDS, SceneDescription, SceneObject
from perception.errors import SceneDescriptionError

__all__ = ["HANDS", "SceneDescription", "SceneObject", "parse_scene_description"]


def parse_scene_description(doc: str | dict[str, Any]) -> SceneDescription:
    """:meth:`SceneDescription.from_json`, raising perception's error.

    Args:
        doc: the JSON string from ``sim_ground_truth_t.scene_description``, or the decoded dict.

    Raises:
        SceneDescriptionError: see :meth:`SceneDescription.from_json`.
    """
    try:
        return SceneDescription.from_json(doc)
    except _contract.SceneDescriptionError as exc:
        raise SceneDescriptionError(str(exc)) from None
