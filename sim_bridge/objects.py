"""The scene object catalogue: primitive-geometry stand-ins for the paper's objects.

Each object is one MuJoCo body (name = object name) made of primitive geoms, with a mass, a
colour, a contact softness and the ``nominal_width_m`` the gripper closes across (the width the
gripper database records). Soft and deformable objects are approximated by softer contacts
(larger ``solref`` time constant, lower ``solimp``), not by flex bodies: cheap and stable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final

import mujoco

__all__ = ["CATALOGUE", "DISTRACTORS", "EGG_BREAK_FORCE_N", "GeomSpec", "ObjectSpec", "add_object"]

# [N] An egg "breaks" (flag in the ground truth) when one body pushes on it harder than this.
# Real hen eggs crack at roughly 25-40 N of quasi-static squeeze; 15 N keeps a safety margin
# between the gripper's hard squeeze (~25 N at full effort) and a just-past-contact grasp (< 5 N).
EGG_BREAK_FORCE_N: Final = 15.0

_BOX = mujoco.mjtGeom.mjGEOM_BOX
_SPHERE = mujoco.mjtGeom.mjGEOM_SPHERE
_CYL = mujoco.mjtGeom.mjGEOM_CYLINDER
_CAPS = mujoco.mjtGeom.mjGEOM_CAPSULE
_ELL = mujoco.mjtGeom.mjGEOM_ELLIPSOID


@dataclass(frozen=True)
class GeomSpec:
    """One primitive geom of an object, in the object body frame ([m], quaternion w x y z)."""

    type: mujoco.mjtGeom
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] | None = None


@dataclass(frozen=True)
class ObjectSpec:
    """A scene object.

    Attributes:
        name: body name and ground-truth name, e.g. ``"egg"``.
        category: rigid | soft | deformable | fragile | tool | fixture | distractor.
        geoms: primitive geoms in the body frame.
        mass: [kg] total, spread over the geoms by volume.
        rgba: default colour.
        nominal_width_m: [m] width across the grasp (what the gripper closes on).
        rest_height_m: [m] height of the body origin above the surface it rests on.
        solref: MuJoCo contact (timeconst [s], dampratio): larger timeconst = softer.
        solimp: MuJoCo contact impedance (d0, dwidth, width [m], ...).
        free: True for a movable body (free joint), False for one fixed to the world.
        held_contacts: False for a long tool whose handle would intersect the V of the jaws when held:
            its contacts with the holding hand are excluded and only the weld carries it.
        friction: (sliding, torsional, rolling).
        condim: MuJoCo contact dimensionality; None = 4 for free objects (sliding + torsional
            friction), 3 for fixtures. 6 adds rolling friction (``friction[2]``).
        priority: MuJoCo geom priority; > 0 makes this object's friction the contact's (MuJoCo otherwise
            takes the larger of the two geoms', i.e. the 1.5 of the gripper pads for every hand contact).
    """

    name: str
    category: str
    geoms: tuple[GeomSpec, ...]
    mass: float
    rgba: tuple[float, float, float, float]
    nominal_width_m: float
    rest_height_m: float
    solref: tuple[float, float] = (0.004, 1.0)
    solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    free: bool = True
    held_contacts: bool = True
    friction: tuple[float, float, float] = (1.0, 0.01, 0.001)
    priority: int = 0
    condim: int | None = None
    description: str = field(default="")


def _capsule_along(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion turning a capsule's z axis onto the horizontal direction (-sin yaw, cos yaw, 0)."""
    qz = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    qx = (math.cos(-math.pi / 4), math.sin(-math.pi / 4), 0.0, 0.0)
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qx
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


CATALOGUE: Final[dict[str, ObjectSpec]] = {o.name: o for o in (
    # Rolling friction (condim 6): a real egg's asymmetric shape and shell stop it within a few cm;
    # the sim's symmetric ellipsoid without it rolls off the plate (and off the table) when released.
    ObjectSpec("egg", "fragile", (GeomSpec(_ELL, (0.028, 0.022, 0.021)),), 0.06, (0.93, 0.86, 0.72, 1.0), 0.044, 0.021,
               friction=(1.2, 0.01, 0.003), condim=6, description="hen egg lying on its side, long axis forward"),
    ObjectSpec("sauce_bottle", "rigid", (GeomSpec(_CYL, (0.028, 0.065)), GeomSpec(_CYL, (0.012, 0.025), pos=(0, 0, 0.085)),
                                         GeomSpec(_CYL, (0.014, 0.008), pos=(0, 0, 0.112), rgba=(0.95, 0.95, 0.95, 1))),
               0.30, (0.80, 0.10, 0.08, 1.0), 0.056, 0.065, description="red sauce bottle, upright"),
    ObjectSpec("massage_ball", "deformable", (GeomSpec(_SPHERE, (0.035,)),), 0.10, (0.55, 0.20, 0.75, 1.0), 0.07, 0.035,
               solref=(0.02, 1.0), solimp=(0.8, 0.95, 0.01), description="purple massage ball"),
    ObjectSpec("fork", "tool", (GeomSpec(_BOX, (0.04, 0.008, 0.003), pos=(0.02, 0, 0)),
                                GeomSpec(_BOX, (0.01, 0.004, 0.002), pos=(0.07, 0, 0)),
                                GeomSpec(_BOX, (0.01, 0.012, 0.0015), pos=(0.09, 0, 0)),
                                *[GeomSpec(_BOX, (0.02, 0.0015, 0.0015), pos=(0.12, y, 0))
                                  for y in (-0.0105, -0.0035, 0.0035, 0.0105)]),
               0.05, (0.75, 0.75, 0.78, 1.0), 0.016, 0.003, held_contacts=False,
               description="metal fork; origin at the back of the handle, tines along +x"),
    ObjectSpec("tomato", "soft", (GeomSpec(_ELL, (0.032, 0.032, 0.028)),
                                  GeomSpec(_CYL, (0.008, 0.004), pos=(0, 0, 0.029), rgba=(0.2, 0.5, 0.1, 1))),
               0.10, (0.85, 0.12, 0.08, 1.0), 0.064, 0.028, solref=(0.015, 1.0), solimp=(0.85, 0.95, 0.005),
               description="ripe tomato"),
    ObjectSpec("banana", "soft", (GeomSpec(_CAPS, (0.017, 0.042), pos=(-0.04, 0.006, 0), quat=_capsule_along(0.2 - math.pi / 2)),
                                  GeomSpec(_CAPS, (0.017, 0.042), pos=(0.04, 0.006, 0), quat=_capsule_along(-0.2 - math.pi / 2))),
               0.12, (0.95, 0.82, 0.15, 1.0), 0.035, 0.017, solref=(0.01, 1.0),
               description="banana, slightly curved, lying along x (forward)"),
    ObjectSpec("sponge", "deformable", (GeomSpec(_BOX, (0.045, 0.03, 0.02)),), 0.02, (0.95, 0.85, 0.25, 1.0), 0.06, 0.02,
               solref=(0.03, 1.0), solimp=(0.7, 0.95, 0.01), description="kitchen sponge"),
    ObjectSpec("cup", "rigid", (GeomSpec(_CYL, (0.03, 0.045)),
                                GeomSpec(_CYL, (0.026, 0.002), pos=(0, 0, 0.045), rgba=(0.2, 0.15, 0.1, 1))),
               0.15, (0.20, 0.45, 0.85, 1.0), 0.06, 0.045, description="blue cup, upright"),
    ObjectSpec("tennis_ball", "rigid", (GeomSpec(_SPHERE, (0.0335,)),), 0.058, (0.80, 0.95, 0.20, 1.0), 0.067, 0.0335,
               solref=(0.01, 1.0), solimp=(0.9, 0.95, 0.003), friction=(1.2, 0.02, 0.005), condim=6,
               description="tennis ball"),  # condim 6: its rolling friction applies (felt; it rolled off the plate)
    # Smooth varnished wood: sliding friction 0.3 against the hand (priority 1 so it, not the
    # grippy 1.5 of the jaw pads, sets the contact); with the pads' 1.5 the hand sticks and drags
    # ~3 cm behind its target while sliding, and the contact is lost.
    ObjectSpec("curved_surface", "fixture", (GeomSpec(_ELL, (0.12, 0.20, 0.055)),), 1.0, (0.55, 0.45, 0.35, 1.0), 0.0, 0.0,
               free=False, friction=(0.3, 0.005, 0.0001), priority=1, solref=(0.01, 1.0),
               description="curved wooden dome to follow with the right hand"),
    ObjectSpec("cushion", "fixture", (GeomSpec(_BOX, (0.07, 0.07, 0.02)),), 0.5, (0.35, 0.55, 0.60, 1.0), 0.14, 0.02,
               solref=(0.03, 1.0), solimp=(0.7, 0.95, 0.01), description="soft cushion to press the ball onto"),
    ObjectSpec("plate", "fixture", (GeomSpec(_CYL, (0.07, 0.005)),), 0.3, (0.95, 0.95, 0.95, 1.0), 0.14, 0.005,
               description="white plate: placement target"),
)}

# Neutral distractors (not task objects): name stem -> spec; instances are named stem_<i>.
DISTRACTORS: Final[dict[str, ObjectSpec]] = {o.name: o for o in (
    ObjectSpec("block", "distractor", (GeomSpec(_BOX, (0.02, 0.02, 0.02)),), 0.05, (0.3, 0.7, 0.3, 1.0), 0.04, 0.02),
    ObjectSpec("can", "distractor", (GeomSpec(_CYL, (0.025, 0.04)),), 0.1, (0.7, 0.7, 0.2, 1.0), 0.05, 0.04),
    ObjectSpec("box", "distractor", (GeomSpec(_BOX, (0.03, 0.05, 0.015)),), 0.08, (0.6, 0.4, 0.7, 1.0), 0.06, 0.015),
)}


def add_object(parent: mujoco.MjsBody, spec: ObjectSpec, name: str, *, pos: tuple[float, float, float],
               quat: tuple[float, float, float, float], rgba: tuple[float, float, float, float] | None = None) -> mujoco.MjsBody:
    """Add ``spec`` as body ``name`` under ``parent`` at ``pos``/``quat`` ([m], w x y z, parent frame)."""
    body = parent.add_body(name=name, pos=list(pos), quat=list(quat))
    if spec.free:
        body.add_freejoint(name=f"{name}_free")
    volumes = [_volume(g) for g in spec.geoms]
    total = sum(volumes)
    for i, (g, vol) in enumerate(zip(spec.geoms, volumes, strict=True)):
        size = list(g.size) + [0.0] * (3 - len(g.size))
        body.add_geom(name=f"{name}_g{i}", type=g.type, size=size, pos=list(g.pos), quat=list(g.quat),
                      rgba=list(g.rgba or rgba or spec.rgba), mass=spec.mass * vol / total,
                      solref=list(spec.solref), solimp=[*spec.solimp, 0.5, 2.0], friction=list(spec.friction),
                      condim=spec.condim or (4 if spec.free else 3), priority=spec.priority)
    return body


def _volume(g: GeomSpec) -> float:
    s = g.size
    if g.type == _BOX:
        return 8 * s[0] * s[1] * s[2]
    if g.type == _SPHERE:
        return 4.19 * s[0] ** 3
    if g.type == _CYL:
        return 3.1416 * s[0] ** 2 * 2 * s[1]
    if g.type == _CAPS:
        return 3.1416 * s[0] ** 2 * 2 * s[1] + 4.19 * s[0] ** 3
    return 4.19 * s[0] * s[1] * s[2]
