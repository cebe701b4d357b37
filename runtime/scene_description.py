"""The simulator's ground-truth scene description: one typed value, to and from its JSON.

The sim bridge builds a :class:`SceneDescription` (``sim_bridge.ground_truth.GroundTruth.scene_description``) and
puts :meth:`SceneDescription.to_json` in ``sim_ground_truth_t.scene_description``; perception's
scene oracle and the evaluation read it back with :meth:`SceneDescription.from_json`, checked once.
The JSON (keys sorted)::

    {
      "scene": "tool_poke",                      # scene name (= task id of the scene template)
      "seed": 3,                                 # optional: variation seed
      "task": "poke the tomato ...",             # optional: the scene's task text
      "description": "right hand holds ...",     # optional: the scene's description text
      "target": "tomato",                        # optional: kind of the task's target object ("" none)
      "objects": [                               # every object instance in the scene
        {"name": "fork", "kind": "fork",         # body name; kind = catalogue key (optional, default name)
         "category": "tool",                     # optional: object category ("distractor" for distractors)
         "position": [0.41, -0.18, 0.89],        # [m] world frame (optional)
         "held_by": "right"},                    # optional: "left" | "right" | null
        {"name": "tomato", "kind": "tomato", "position": [0.47, -0.2, 0.748], "held_by": null}
      ],
      "hands": {"left": null, "right": "fork"},  # object name held by each hand, or null
      "egg_broken": false                        # optional
    }

``"held"`` is accepted as another name for ``"hands"`` (the minimal schema perception documented
before the sim published one); when both, and ``held_by``, are given they must agree.

An object is *held* when ``hands`` names it (or its ``held_by`` says so); every other object is
*on the table*. Perception answers by object **kind** only, from objects and hands, never from the
task text, so ``"left_plate"`` (kind ``"plate"``) answers "Is there a plate on the table?".
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from lcm_types.errors import ContractError
from runtime.bounded_json import SCENE_LIMITS, BoundedInputError, loads_bounded
from runtime.text_limits import clip_text

__all__ = ["HANDS", "SceneDescription", "SceneDescriptionError", "SceneObject"]

HANDS = ("left", "right")


class SceneDescriptionError(ContractError):
    """A ``scene_description`` JSON string does not follow the schema (the message says where)."""


@dataclass(frozen=True)
class SceneObject:
    """One object of the scene.

    Attributes:
        name: unique body name, e.g. ``"left_plate"``.
        kind: catalogue kind, e.g. ``"plate"`` (= ``name`` when the description gives none).
        position: [m] world position (NaN when unknown, e.g. a held object before reset).
        held_by: ``"left"``, ``"right"`` or None.
        category: object category (``"distractor"`` for a distractor), None when not given.
    """

    name: str
    kind: str
    position: tuple[float, float, float]
    held_by: str | None
    category: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of this object."""
        return {"name": self.name, "kind": self.kind, "category": self.category, "position": list(self.position),
                "held_by": self.held_by}


@dataclass(frozen=True)
class SceneDescription:
    """A scene description (see the module docstring for the JSON).

    Attributes:
        scene: scene name.
        seed: variation seed, None when not given.
        objects: every object instance.
        task, description: the scene's texts ("" when not given).
        target: kind of the task's target object ("" when none).
        egg_broken: the scene's egg has broken.
        table_top_z: [m] world z of the table top the objects stand on (NaN when not given).
    """

    scene: str
    seed: int | None
    objects: tuple[SceneObject, ...]
    task: str = ""
    description: str = ""
    target: str = ""
    egg_broken: bool = False
    table_top_z: float = math.nan

    def held_name(self, hand: str) -> str | None:
        """Name of the object ``hand`` (``"left"``/``"right"``) holds, or None."""
        return next((o.name for o in self.objects if o.held_by == hand), None)

    def held_kind(self, hand: str) -> str | None:
        """Kind of the object ``hand`` (``"left"``/``"right"``) holds, or None."""
        return next((o.kind for o in self.objects if o.held_by == hand), None)

    def on_table(self, kind: str) -> bool:
        """True when an object of ``kind`` is in the scene and not held by a hand."""
        return any(o.kind == kind and o.held_by is None for o in self.objects)

    def to_json(self) -> str:
        """The JSON string (keys sorted) that :meth:`from_json` reads back to an equal value."""
        doc: dict[str, Any] = {"scene": self.scene, "seed": self.seed, "task": self.task,
                               "description": self.description, "target": self.target,
                               "objects": [o.to_dict() for o in self.objects],
                               "hands": {hand: self.held_name(hand) for hand in HANDS}, "egg_broken": self.egg_broken}
        if math.isfinite(self.table_top_z):
            doc["table_top_z"] = self.table_top_z
        return json.dumps(doc, sort_keys=True)

    @staticmethod
    def from_json(doc: str | dict[str, Any]) -> SceneDescription:
        """Parse and check a scene description.

        Args:
            doc: the JSON string from ``sim_ground_truth_t.scene_description``, or the decoded dict.

        Returns:
            The scene with each object's ``held_by`` resolved from ``hands`` and ``held_by``.

        Raises:
            SceneDescriptionError: not JSON, missing/ill-typed field, a held object that is not in
                ``objects``, or two hands/objects that disagree about who holds what.
        """
        if isinstance(doc, str):
            try:  # bounded: size, nesting, numbers, duplicate keys (runtime.bounded_json.SCENE_LIMITS)
                doc = loads_bounded(doc, source="scene_description", limits=SCENE_LIMITS)
            except BoundedInputError as exc:
                raise SceneDescriptionError(str(exc)) from None
        if not isinstance(doc, dict):
            raise _fail(f"expected a JSON object, got {type(doc).__name__}")
        scene = doc.get("scene")
        if not isinstance(scene, str) or not scene:
            raise _fail("missing or empty 'scene' (string)")
        seed = doc.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise _fail(f"'seed' must be an integer or absent, got {seed!r}")
        raw_objects = doc.get("objects")
        if not isinstance(raw_objects, list):
            raise _fail("missing 'objects' (list)")
        objects = _objects(raw_objects, _held_by_name(doc))
        texts = {key: _optional_text(doc, key) for key in ("task", "description", "target")}
        egg_broken = doc.get("egg_broken", False)
        if not isinstance(egg_broken, bool):
            raise _fail(f"'egg_broken' must be true, false or absent, got {egg_broken!r}")
        table_z = doc.get("table_top_z")
        if table_z is not None and (isinstance(table_z, bool) or not isinstance(table_z, int | float)
                                    or not math.isfinite(float(table_z))):
            raise _fail(f"'table_top_z' must be a finite number (m) or absent, got {table_z!r}")
        return SceneDescription(scene, seed, objects, egg_broken=egg_broken,
                                table_top_z=math.nan if table_z is None else float(table_z), **texts)


def _fail(problem: str) -> SceneDescriptionError:
    return SceneDescriptionError(clip_text(f"scene_description: {problem}"))


def _optional_text(doc: dict[str, Any], key: str) -> str:
    value = doc.get(key, "")
    if not isinstance(value, str):
        raise _fail(f"{key!r} must be a string or absent, got {value!r}")
    return value


def _position(raw: Any, where: str) -> tuple[float, float, float]:
    if raw is None:
        return (math.nan, math.nan, math.nan)
    if not isinstance(raw, list | tuple) or len(raw) != 3:
        raise _fail(f"{where}.position must be [x, y, z] in m, got {raw!r}")
    try:
        x, y, z = (float(v) if v is not None else math.nan for v in raw)
    except (TypeError, ValueError):
        raise _fail(f"{where}.position must hold numbers, got {raw!r}") from None
    return (x, y, z)


def _held_by_name(doc: dict[str, Any]) -> dict[str, str]:
    """``hands`` (or ``held``): object name -> the hand holding it."""
    if "hands" in doc and "held" in doc and doc["hands"] != doc["held"]:
        raise _fail(f"'hands' {doc['hands']!r} and 'held' {doc['held']!r} disagree")
    held_raw = doc.get("hands", doc.get("held", {}))
    if held_raw is None:
        held_raw = {}
    if not isinstance(held_raw, dict) or set(held_raw) - set(HANDS):
        raise _fail(f"'hands' must be an object with keys among {HANDS}, got {held_raw!r}")
    held_by_name: dict[str, str] = {}
    for hand in HANDS:
        name = held_raw.get(hand)
        if name is None:
            continue
        if not isinstance(name, str) or not name:
            raise _fail(f"hands.{hand} must be an object name or null, got {name!r}")
        held_by_name[name] = hand
    return held_by_name


def _object(raw: Any, where: str, held_by_name: dict[str, str]) -> SceneObject:
    if not isinstance(raw, dict):
        raise _fail(f"{where} must be an object, got {raw!r}")
    name = raw.get("name")
    if not isinstance(name, str) or not name:
        raise _fail(f"{where}.name must be a non-empty string")
    kind = raw.get("kind", name)
    if not isinstance(kind, str) or not kind:
        raise _fail(f"{where}.kind must be a non-empty string")
    category = raw.get("category")
    if category is not None and not isinstance(category, str):
        raise _fail(f"{where}.category must be a string or null, got {category!r}")
    held_by = raw.get("held_by")
    if held_by is not None and held_by not in HANDS:
        raise _fail(f"{where}.held_by must be 'left', 'right' or null, got {held_by!r}")
    from_held = held_by_name.get(name)
    if held_by is not None and from_held is not None and held_by != from_held:
        raise _fail(f"{where}: held_by {held_by!r} contradicts hands.{from_held} = {name!r}")
    return SceneObject(name, kind, _position(raw.get("position"), where), held_by or from_held, category)


def _objects(raw_objects: list[Any], held_by_name: dict[str, str]) -> tuple[SceneObject, ...]:
    objects: list[SceneObject] = []
    seen: set[str] = set()
    for i, raw in enumerate(raw_objects):
        obj = _object(raw, f"objects[{i}]", held_by_name)
        if obj.name in seen:
            raise _fail(f"objects[{i}]: duplicate object name {obj.name!r}")
        seen.add(obj.name)
        objects.append(obj)
    for name, hand in held_by_name.items():
        if name not in seen:
            raise _fail(f"hands.{hand} = {name!r} is not among the objects")
    for hand in HANDS:
        holders = [o.name for o in objects if o.held_by == hand]
        if len(holders) > 1:
            raise _fail(f"the {hand} hand holds more than one object: {holders}")
    return tuple(objects)
