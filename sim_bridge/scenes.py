"""Scene templates (one per task id of the catalogue, :class:`lcm_types.tasks.TaskId`, plus ``ood_*``
scenes with no task) and their seeded variations, as pure data.

:func:`sample_variation` turns ``(scene, seed)`` into a :class:`SceneVariation`: object placements,
distractors, arm start pose, camera jitter, what each hand starts holding, and the purely visual
randomisation (:class:`VisualVariation`: lighting, table / floor / wall colour, object colour
shade). It is a pure function of its arguments (``numpy`` ``SeedSequence([seed, crc32(scene)])``
for everything that affects physics, a second stream ``[seed, crc32(scene), 1]`` for the visual
draws), so the same pair always gives the same scene, on any machine, and the visual
randomisation never moves an object or a joint.

The ``ood_*`` scenes (:data:`OOD_SCENES`) hold no task: an empty table, or a table with only
distractor objects that no database entry covers. Perception must end in ``"unknown"`` there and
retrieval then publishes its flagged default gain set.

Frames: world = the simulator's world (pelvis at ``PELVIS_POS_WORLD``, x forward, z up).
"""

from __future__ import annotations

import functools
import math
import zlib
from dataclasses import dataclass
from typing import Final

import mujoco
import numpy as np

from g1_description import TCP_SITE, WRIST_BODY, robot_mjcf_path
from g1_description.robot import JOINTS_PER_ARM, NUM_ARM_JOINTS
from lcm_types.joints import ARM_JOINT_NAMES, Arm
from lcm_types.tasks import TaskId
from sim_bridge.errors import SimBridgeError
from sim_bridge.objects import CATALOGUE, DISTRACTORS

__all__ = [
    "LIFT_HEIGHT_M",
    "NOMINAL_ARM_Q",
    "OOD_SCENES",
    "SCENES",
    "TABLE_CENTER_XY",
    "TABLE_HALF_SIZE",
    "TABLE_TOP_Z",
    "PlacedObject",
    "SceneTemplate",
    "SceneVariation",
    "TableSlot",
    "VisualVariation",
    "all_scene_names",
    "nominal_wrist_rotation",
    "ood_scene_names",
    "sample_variation",
    "scene_names",
    "template",
]

TABLE_TOP_Z: Final = 0.72  # [m] world z of the table top (pelvis at 0.793)
TABLE_CENTER_XY: Final = (0.52, 0.0)  # [m]
TABLE_HALF_SIZE: Final = (0.32, 0.55)  # [m] half extents of the top in x, y
LIFT_HEIGHT_M: Final = 0.05  # [m] target object counts as lifted this far above its start height

# [rad] Arm start pose per side (ArmJoint order, 7 joints): TCPs ~15 cm above the table at about
# (0.42, +-0.17, 0.87) m, hands pointing forward and 0.3 rad down. Shoulder roll is mirrored.
NOMINAL_ARM_Q: Final = {
    Arm.LEFT: np.array([-0.8, 0.2, 0.0, 1.1, 0.0, 0.0, 0.0]),
    Arm.RIGHT: np.array([-0.8, -0.2, 0.0, 1.1, 0.0, 0.0, 0.0]),
}
# [rad] uniform +- per joint. The jitter varies the arm posture (elbow, shoulder, wrist angles, so the
# camera sees different arm poses) but is then corrected so that each TCP starts at its nominal
# position (:func:`_keep_tcp_positions`): the task trajectories are offsets from the held hand pose
# (latched from the measured one), so a raw joint jitter would move every contact and grasp height by
# up to +-3 cm, far more than the tasks (egg grasp: +-3 mm) absorb. The hand orientation still
# varies by a few degrees.
_ARM_Q_JITTER: Final = np.array([0.04, 0.04, 0.05, 0.04, 0.05, 0.05, 0.05])
_CAMERA_POS_JITTER: Final = 0.01  # [m] uniform +- per axis
_CAMERA_ANGLE_JITTER: Final = 0.05  # [rad] uniform +- on pitch and yaw


@dataclass(frozen=True)
class TableSlot:
    """Where a task object goes: nominal xy [m] (world), its placement region, yaw jitter [rad].

    ``xy`` is where the task was tuned with the object; ``region`` the uniform placement region as
    offsets from it, (x_lo, x_hi, y_lo, y_hi) [m] (where a person would put the object in front of
    the robot, within the arm's reach). ``alternatives``:
    other catalogue kinds the seed may put in this slot instead of ``obj`` (e.g. a rigid-grasp scene
    shows a cup or a sauce bottle), for more distinct images per task.
    """

    obj: str
    xy: tuple[float, float]
    region: tuple[float, float, float, float] = (-0.065, -0.01, -0.06, 0.06)
    yaw_jitter: float = 0.3
    instance: str = ""  # body name when one scene holds two of the same object ("" = the kind)
    alternatives: tuple[str, ...] = ()


@dataclass(frozen=True)
class SceneTemplate:
    """A task scene: what is on the table, what each hand holds at start, which object is the target.

    ``task`` and ``description`` may contain ``{target}``: the target's kind, in words.
    ``target`` names the slot kind (or held kind) whose object is the task's target.
    """

    name: str
    task: str
    description: str
    table: tuple[TableSlot, ...]
    held: tuple[tuple[Arm, str], ...] = ()
    target: str = ""
    max_distractors: int = 2
    min_distractors: int = 0


_GRASP_XY: Final = (0.29, -0.14)  # [m] in front of the right shoulder, reachable with a level, forward hand
# [m] The task objects' placement regions, offsets (x_lo, x_hi, y_lo, y_hi) from the tuned position
# (the tasks are laid out from the perceived objects). Measured limits, with the controller and
# physics in the loop (the tasks laid out from the ground-truth positions):
# - forward: none of them reaches farther forward than 1 cm short of the tuned spot: the hands
#   start near the front of their reach with the tasks' fixed hand orientation, and a task laid out
#   from an object farther forward (with 6-7 cm sideways) is out of the IK's reach at the start pose
#   or at its contact height (the START is refused);
# - toward the robot's midline (+y for the right arm): the arm meets the torso (the shoulder-yaw link
#   when the surface is followed 0.7 cm in or more, the wrist when the grasps' pre-grasp pose behind
#   the object is 2.3 cm in and 4 cm back, the wrist when the tomato is poked 4 cm in, the
#   shoulder when the ball is placed 2.3 cm in, the left elbow when the left plate is 2.2 cm in):
#   a self-contact the force estimate reads as several N at the hand, and a robot must not bump itself;
# - back: an object more than 5 cm behind its grasp spot meets the forearm while the hand moves back
#   over it (a 13 cm bottle is knocked over); the left hand's retreat beside the bottle meets the
#   torso for a plate 5 cm back and 4.6 cm in;
# - outward: the plates 1 cm less far out than the others (the arm reaches less there).
_SURFACE_REGION: Final = (-0.065, -0.01, -0.06, 0.0)
_CUSHION_REGION: Final = (-0.065, -0.01, -0.06, 0.04)
_POKE_REGION: Final = (-0.065, -0.01, -0.06, 0.03)
_PLACE_REGION: Final = (-0.065, -0.01, -0.06, 0.015)
_GRASP_REGION: Final = (-0.05, -0.01, -0.06, 0.015)
_PLATE_REGION: Final = {"left": (-0.05, -0.01, -0.015, 0.05), "right": (-0.05, -0.01, -0.05, 0.03)}

# One template per catalogue task id (lcm_types.tasks.TaskId), keyed on it.
SCENES: Final[dict[str, SceneTemplate]] = {t.name: t for t in (
    SceneTemplate(TaskId.FOLLOW_SURFACE, "follow an irregular curved surface with the right hand",
                  "a curved dome on the table in front of the right hand",
                  (TableSlot("curved_surface", (0.34, -0.14), _SURFACE_REGION, 0.2),), target="curved_surface"),
    SceneTemplate(TaskId.APPLY_PRESSURE, "press the massage ball held in the right hand onto the cushion",
                  "right hand holds a massage ball above a cushion",
                  (TableSlot("cushion", (0.30, -0.15), _CUSHION_REGION, 0.3),), held=((Arm.RIGHT, "massage_ball"),),
                  target="cushion"),
    SceneTemplate(TaskId.DUAL_PLACEMENT, "place the sauce bottle (left hand) and the egg (right hand) on the plates",
                  "left hand holds a sauce bottle, right hand holds an egg, two plates on the table",
                  (TableSlot("plate", (0.31, 0.18), _PLATE_REGION["left"], 0.0, "left_plate"),
                   TableSlot("plate", (0.31, -0.18), _PLATE_REGION["right"], 0.0, "right_plate")),
                  held=((Arm.LEFT, "sauce_bottle"), (Arm.RIGHT, "egg")), target="egg", max_distractors=1),
    SceneTemplate(TaskId.TOOL_POKE, "poke the tomato with the fork held in the right hand",
                  "right hand holds a fork above a tomato",
                  (TableSlot("tomato", (0.36, -0.15), _POKE_REGION, 0.5),), held=((Arm.RIGHT, "fork"),), target="tomato"),
    SceneTemplate(TaskId.GRASP_RIGID, "grasp the {target} from the table and lift it", "a rigid {target} on the table",
                  (TableSlot("cup", _GRASP_XY, _GRASP_REGION, 3.1, alternatives=("sauce_bottle",)),), target="cup"),
    SceneTemplate(TaskId.GRASP_SOFT, "grasp the {target} from the table and lift it without crushing it",
                  "a soft {target} on the table",
                  (TableSlot("tomato", _GRASP_XY, _GRASP_REGION, 0.5, alternatives=("banana",)),), target="tomato"),
    SceneTemplate(TaskId.GRASP_DEFORMABLE, "grasp the {target} from the table and lift it", "a squeezable {target} on the table",
                  (TableSlot("sponge", _GRASP_XY, _GRASP_REGION, 0.3, alternatives=("massage_ball",)),), target="sponge"),
    SceneTemplate(TaskId.GRASP_FRAGILE, "grasp the egg from the table gently and lift it", "an egg on the table",
                  (TableSlot("egg", _GRASP_XY, _GRASP_REGION, 0.3),), target="egg"),
    SceneTemplate(TaskId.PLACE_SINGLE, "place the tennis ball held in the right hand on the plate",
                  "right hand holds a tennis ball, a plate on the table",
                  (TableSlot("plate", (0.30, -0.13), _PLACE_REGION, 0.0),), held=((Arm.RIGHT, "tennis_ball"),),
                  target="tennis_ball"),
)}


# Scenes with no task (out of distribution for the databases): the perception tree must end in
# "unknown" and retrieval must publish its flagged default. Never part of :func:`scene_names`.
OOD_SCENES: Final[dict[str, SceneTemplate]] = {t.name: t for t in (
    SceneTemplate("ood_empty_table", "no task (an empty table)", "an empty table, hands empty", (), max_distractors=0),
    SceneTemplate("ood_distractors", "no task (only objects that no database entry covers)",
                  "blocks, cans and boxes on the table, hands empty", (), min_distractors=2, max_distractors=4),
)}


def template(scene: str) -> SceneTemplate:
    """The template of a task scene or an ``ood_*`` scene.

    Raises:
        SimBridgeError: unknown scene.
    """
    tpl = SCENES.get(scene) or OOD_SCENES.get(scene)
    if tpl is None:
        raise SimBridgeError(f"unknown scene {scene!r}; known: {', '.join(all_scene_names())}")
    return tpl


@dataclass(frozen=True)
class VisualVariation:
    """What a seed changes in the image only (never in the physics).

    Attributes:
        light_dir: unit vector (3,), world frame, direction the extra directional light shines in.
        light_diffuse: [0, 1] diffuse intensity of that light (grey).
        headlight_ambient, headlight_diffuse: [0, 1] grey levels of the camera headlight.
        table_rgba, floor_rgba, backdrop_rgba: colours of the table top, the floor and the back wall.
        shade: per-object multiplicative colour shade, name -> (r, g, b) factors around 1.
    """

    light_dir: tuple[float, float, float]
    light_diffuse: float
    headlight_ambient: float
    headlight_diffuse: float
    table_rgba: tuple[float, float, float, float]
    floor_rgba: tuple[float, float, float, float]
    backdrop_rgba: tuple[float, float, float, float]
    shade: tuple[tuple[str, tuple[float, float, float]], ...] = ()

    def shade_of(self, name: str) -> tuple[float, float, float]:
        """The colour factors of object ``name`` ((1, 1, 1) when it has none)."""
        return next((f for n, f in self.shade if n == name), (1.0, 1.0, 1.0))


# The nominal look (what every scene looked like before visual randomisation).
_TABLE_RGBA: Final = (0.62, 0.48, 0.33)
_FLOOR_RGBA: Final = (0.45, 0.45, 0.48)
_BACKDROP_RGBA: Final = (0.78, 0.76, 0.72)
_SHADE_JITTER: Final = 0.12  # uniform +- per channel on an object's colour (a shade, not a new colour)


def _sample_visual(rng: np.random.Generator, object_names: list[str]) -> VisualVariation:
    """Lighting, surroundings and object shades (see :class:`VisualVariation`)."""
    az = rng.uniform(-math.pi, math.pi)
    el = rng.uniform(0.5, 1.4)  # [rad] below the horizon: light from above, any side
    light_dir = (math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el))

    def tint(base: tuple[float, float, float], spread: float) -> tuple[float, float, float, float]:
        scale = rng.uniform(0.7, 1.25)
        rgb = np.clip(np.asarray(base) * scale + rng.uniform(-spread, spread, size=3), 0.05, 0.95)
        return (*rgb.tolist(), 1.0)

    table = tint(_TABLE_RGBA, 0.10)
    floor = tint(_FLOOR_RGBA, 0.08)
    backdrop = tint(_BACKDROP_RGBA, 0.08)
    shade = tuple((n, tuple((1.0 + rng.uniform(-_SHADE_JITTER, _SHADE_JITTER, size=3)).tolist())) for n in object_names)
    return VisualVariation(light_dir, float(rng.uniform(0.1, 0.6)), float(rng.uniform(0.2, 0.5)),
                           float(rng.uniform(0.35, 0.75)), table, floor, backdrop, shade)  # type: ignore[arg-type]


@dataclass(frozen=True)
class PlacedObject:
    """One object instance of a variation.

    Attributes:
        name: body name (unique in the scene), e.g. ``"egg"``, ``"left_plate"``, ``"block_0"``.
        kind: catalogue key (``CATALOGUE`` or ``DISTRACTORS``).
        pos: [m] world position of the body origin (for held objects: filled at reset from FK; here NaN).
        yaw: [rad] rotation about world z.
        held_by: the arm whose gripper starts holding it, or None.
        rgba: colour override for distractors, else None.
    """

    name: str
    kind: str
    pos: tuple[float, float, float]
    yaw: float
    held_by: Arm | None = None
    rgba: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class SceneVariation:
    """A fully specified scene instance (pure data, deterministic per ``(scene, seed)``).

    Attributes:
        scene, seed: what it was sampled from.
        objects: every object instance, task objects first.
        arm_q_start: [rad] shape (14,), ArmJoint order.
        camera_pos_offset: [m] added to the head camera position (torso frame).
        camera_pitch_offset, camera_yaw_offset: [rad] added to its pitch (down positive) and yaw.
        target: name of the task's target object in this variation (e.g. "cup" or "sauce_bottle"; "" for ood).
        task, description: the template's texts with the target filled in.
        visual: the image-only randomisation (lighting, colours).
    """

    scene: str
    seed: int
    objects: tuple[PlacedObject, ...]
    arm_q_start: np.ndarray
    camera_pos_offset: tuple[float, float, float]
    camera_pitch_offset: float
    camera_yaw_offset: float
    target: str
    task: str
    description: str
    visual: VisualVariation | None = None

    @property
    def template(self) -> SceneTemplate:
        """The scene's template."""
        return template(self.scene)

    @property
    def is_ood(self) -> bool:
        """True for an ``ood_*`` scene (no task)."""
        return self.scene in OOD_SCENES

    def held_by(self, arm: Arm) -> PlacedObject | None:
        """The object ``arm`` starts holding, or None."""
        return next((o for o in self.objects if o.held_by == arm), None)


def scene_names() -> list[str]:
    """The task scene names (one per database task id), in definition order; no ``ood_*`` scene."""
    return list(SCENES)


def ood_scene_names() -> list[str]:
    """The scenes with no task (``ood_*``), in definition order."""
    return list(OOD_SCENES)


def all_scene_names() -> list[str]:
    """Task scenes, then ``ood_*`` scenes."""
    return [*SCENES, *OOD_SCENES]


def _footprint(kind: str) -> float:
    spec = CATALOGUE.get(kind) or DISTRACTORS[kind]
    if kind == "curved_surface":
        return 0.2
    return max(0.04, spec.nominal_width_m / 2 + 0.02)


@functools.cache
def _robot_kinematics() -> tuple[mujoco.MjModel, np.ndarray, np.ndarray, tuple[int, int], np.ndarray]:
    """Robot-only model, arm qpos/dof addresses, TCP site ids and the nominal TCP positions (2, 3)."""
    m = mujoco.MjModel.from_xml_path(str(robot_mjcf_path()))
    qadr = np.array([m.joint(n).qposadr[0] for n in ARM_JOINT_NAMES])
    dadr = np.array([m.joint(n).dofadr[0] for n in ARM_JOINT_NAMES])
    sites = (m.site(TCP_SITE[Arm.LEFT]).id, m.site(TCP_SITE[Arm.RIGHT]).id)
    d = mujoco.MjData(m)
    d.qpos[qadr] = np.concatenate([NOMINAL_ARM_Q[Arm.LEFT], NOMINAL_ARM_Q[Arm.RIGHT]])
    mujoco.mj_kinematics(m, d)
    nominal = np.array([d.site_xpos[s].copy() for s in sites])
    return m, qadr, dadr, sites, nominal


@functools.cache
def nominal_wrist_rotation(arm: Arm) -> np.ndarray:
    """World rotation (3, 3) of ``arm``'s wrist-yaw link at :data:`NOMINAL_ARM_Q` (read-only)."""
    m, qadr, _, _, _ = _robot_kinematics()
    d = mujoco.MjData(m)
    d.qpos[qadr] = np.concatenate([NOMINAL_ARM_Q[Arm.LEFT], NOMINAL_ARM_Q[Arm.RIGHT]])
    mujoco.mj_kinematics(m, d)
    rot = d.xmat[m.body(WRIST_BODY[arm]).id].reshape(3, 3).copy()
    rot.setflags(write=False)
    return rot


def _keep_tcp_positions(arm_q: np.ndarray) -> np.ndarray:
    """``arm_q`` (14,) moved by the minimum-norm joint correction that puts both TCPs back at their
    nominal positions (Gauss-Newton on the 3 x 7 position Jacobian of each arm, to < 0.1 mm): the
    posture jitter stays in the arms' null space."""
    m, qadr, dadr, sites, nominal = _robot_kinematics()
    d = mujoco.MjData(m)
    q = np.array(arm_q, dtype=float)
    jp = np.zeros((3, m.nv))
    for _ in range(20):
        d.qpos[qadr] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        worst = 0.0
        for arm, site in zip((Arm.LEFT, Arm.RIGHT), sites, strict=True):
            err = nominal[arm] - d.site_xpos[site]
            worst = max(worst, float(np.abs(err).max()))
            mujoco.mj_jacSite(m, d, jp, None, site)
            cols = slice(JOINTS_PER_ARM * arm, JOINTS_PER_ARM * arm + JOINTS_PER_ARM)
            q[cols] += np.linalg.pinv(jp[:, dadr[cols]]) @ err
        if worst < 1e-5:
            break
    return q


def sample_variation(scene: str, seed: int) -> SceneVariation:
    """The seeded variation ``seed`` of ``scene`` (see the module docstring).

    Raises:
        SimBridgeError: unknown scene.
    """
    tpl = template(scene)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, zlib.crc32(scene.encode())]))
    objects: list[PlacedObject] = []
    taken: list[tuple[float, float, float]] = []  # (x, y, radius)
    for arm, kind in tpl.held:
        objects.append(PlacedObject(kind, kind, (math.nan,) * 3, 0.0, held_by=arm))
    target = tpl.target
    for slot in tpl.table:
        choices = (slot.obj, *slot.alternatives)
        kind = choices[int(rng.integers(len(choices)))] if slot.alternatives else slot.obj
        if slot.obj == tpl.target:
            target = kind
        spec = CATALOGUE[kind]
        x = slot.xy[0] + rng.uniform(slot.region[0], slot.region[1])
        y = slot.xy[1] + rng.uniform(slot.region[2], slot.region[3])
        yaw = rng.uniform(-slot.yaw_jitter, slot.yaw_jitter)
        objects.append(PlacedObject(slot.instance or kind, kind, (x, y, TABLE_TOP_Z + spec.rest_height_m), yaw))
        taken.append((x, y, _footprint(kind)))
    n_distractors = int(rng.integers(tpl.min_distractors, tpl.max_distractors + 1))
    stems = sorted(DISTRACTORS)
    for i in range(n_distractors):
        kind = stems[int(rng.integers(len(stems)))]
        r = _footprint(kind)
        for _ in range(50):  # rejection sampling; bounded so it always terminates
            x, y = rng.uniform(0.27, 0.50), rng.uniform(-0.35, 0.35)
            if all(math.hypot(x - tx, y - ty) > r + tr for tx, ty, tr in taken):
                break
        else:
            continue
        taken.append((x, y, r))
        rgba = (*rng.uniform(0.15, 0.9, size=3).tolist(), 1.0)
        objects.append(PlacedObject(f"{kind}_{i}", kind, (x, y, TABLE_TOP_Z + DISTRACTORS[kind].rest_height_m),
                                    rng.uniform(-math.pi, math.pi), rgba=rgba))
    arm_q = np.concatenate([NOMINAL_ARM_Q[Arm.LEFT], NOMINAL_ARM_Q[Arm.RIGHT]])
    jitter = rng.uniform(-1.0, 1.0, size=NUM_ARM_JOINTS) * np.concatenate([_ARM_Q_JITTER, _ARM_Q_JITTER])
    arm_q = _keep_tcp_positions(arm_q + jitter)
    cam = tuple(rng.uniform(-_CAMERA_POS_JITTER, _CAMERA_POS_JITTER, size=3).tolist())
    pitch, yaw = rng.uniform(-_CAMERA_ANGLE_JITTER, _CAMERA_ANGLE_JITTER, size=2).tolist()
    arm_q.setflags(write=False)
    words = target.replace("_", " ")
    # A separate stream: the visual draws never shift a physics draw (placements, arm pose) of a seed.
    visual_rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, zlib.crc32(scene.encode()), 1]))
    visual = _sample_visual(visual_rng, [o.name for o in objects])
    return SceneVariation(scene, int(seed), tuple(objects), arm_q, cam, pitch, yaw,  # type: ignore[arg-type]
                          target, tpl.task.format(target=words), tpl.description.format(target=words), visual)
