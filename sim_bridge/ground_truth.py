"""The simulator's ground truth: what the evaluation and the scene oracle know and a robot never measures.

:class:`GroundTruth` reads the MuJoCo model and data of a :class:`sim_bridge.sim.G1Sim` (the robot
side) and answers from them: every contact resolved to named entities, what each hand holds, the
net external force on each hand, whether the egg broke, whether the target was lifted, the scene
description, and the ``sim_ground_truth_t`` message that carries all of it. It changes nothing in
the simulation. The sim calls :meth:`GroundTruth.after_physics_step` after every physics step (the
egg's crack check and the hands' force average need every step) and brackets a control period with
:meth:`GroundTruth.begin_period` / :meth:`GroundTruth.end_period`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Final

import mujoco
import numpy as np

from g1_description import WRIST_BODY
from lcm_types import contact_t, object_pose_t, sim_ground_truth_t
from lcm_types.joints import Arm
from runtime.scene_description import SceneDescription, SceneObject
from sim_bridge.contacts import ContactRecord, aggregate_contacts, max_normal_force_on
from sim_bridge.objects import CATALOGUE, EGG_BREAK_FORCE_N
from sim_bridge.scenes import LIFT_HEIGHT_M, TABLE_TOP_Z, SceneVariation

__all__ = ["GroundTruth"]

_ARMS: Final = tuple(Arm)  # iterating the enum class itself costs ~1 us a loop (these loops run every physics step)
_HAND: Final = {Arm.LEFT: "left_hand", Arm.RIGHT: "right_hand"}  # an arm's hand entity
_HANDS: Final = frozenset(_HAND.values())


class GroundTruth:
    """The ground truth of one scene variation, read from its model and data.

    Args:
        model, data: the simulation's MuJoCo model and data (read only).
        variation: the scene variation the model was built from.
        welds: the sim's live map of arms whose start-held object is welded to the wrist (an object
            welded to a hand is held by it); :meth:`reset` takes the new map after each sim reset.
    """

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, variation: SceneVariation,
                 welds: Mapping[Arm, int]) -> None:
        self.model, self.data, self.variation = model, data, variation
        m = model
        self._entity_of_body = self._entities()
        self.object_bodies: dict[str, int] = {o.name: m.body(o.name).id for o in variation.objects}
        egg = self.object_bodies.get("egg")
        self._egg_body: int | None = egg
        self._egg_geoms = set(np.flatnonzero(m.geom_bodyid == egg).tolist()) if egg is not None else set()
        self._geom_body: list[int] = m.geom_bodyid.tolist()  # body of each geom, as Python ints (read per contact)
        geom_entity = [self._entity_of_body[b] for b in self._geom_body]
        self._hand_geoms = {g for g, e in enumerate(geom_entity) if e in _HANDS}
        self._object_geoms = {name: {g for g, e in enumerate(geom_entity) if e == name} for name in self.object_bodies}
        self.reset(welds)

    def _entities(self) -> list[str]:
        m = self.model
        names = []
        hand_root = {m.body(WRIST_BODY[a]).id: _HAND[a] for a in Arm}
        object_names = {o.name for o in self.variation.objects}
        for b in range(m.nbody):
            name = m.body(b).name
            entity = "world" if b == 0 else "robot"
            walk = b
            while walk > 0:
                if walk in hand_root:
                    entity = hand_root[walk]
                    break
                if m.body(walk).name in object_names:
                    entity = m.body(walk).name
                    break
                if m.body(walk).name == "table":
                    entity = "table"
                walk = m.body_parentid[walk]
            if b == 0:
                entity = "floor"
            names.append(entity if name != "table" else "table")
        return names

    def reset(self, welds: Mapping[Arm, int]) -> None:
        """Forget the last episode: the data is at the variation's start (called after the sim's reset)."""
        self._welds = welds
        d = self.data
        self._start_z = {n: float(d.xpos[b][2]) for n, b in self.object_bodies.items()}
        self.egg_broken = False
        self.egg_peak_force = 0.0
        self._hand_force_mean: np.ndarray | None = None  # [N] (2, 3) over the last period; None before one
        self._period: tuple[dict[Arm, str], set[int], np.ndarray] | None = None  # held, geoms, force sum

    # ----------------------------------------------------------------- the sim's hooks
    def begin_period(self) -> None:
        """A control period starts: what each hand holds is taken once for the period's force average."""
        held = self.holding()  # the sum below needs only the contacts of the hands and what they hold
        geoms = self._hand_geoms | {g for name in held.values() for g in self._object_geoms[name]}
        self._period = (held, geoms, np.zeros((2, 3)))

    def after_physics_step(self) -> None:
        """One physics step ran: the egg's crack check, and the hands' force sum inside a period."""
        if self._egg_body is not None and not self.egg_broken:
            self._check_egg()
        if self._period is not None:
            held, geoms, f_sum = self._period
            f_sum += self.hand_external_forces(self.contact_records(geoms), held=held)

    def end_period(self, n_steps: int) -> None:
        """The period's ``n_steps`` physics steps ran: the hands' net external force is their mean."""
        assert self._period is not None, "end_period without begin_period"
        self._hand_force_mean = self._period[2] / n_steps
        self._period = None

    # ----------------------------------------------------------------- the truth
    def contact_records(self, only_geoms: set[int] | None = None) -> list[ContactRecord]:
        """Every active contact resolved to entities (optionally only those touching ``only_geoms``)."""
        m, d = self.model, self.data
        out: list[ContactRecord] = []
        if d.ncon == 0:
            return out
        # The contact list's fields as arrays over the active contacts (one binding call each, not a
        # struct wrapper per contact: this runs on every physics step), read only for the kept ones.
        contacts = d.contact
        pairs = contacts.geom.tolist()
        if only_geoms is None:
            keep: list[int] | range = range(len(pairs))
        else:
            keep = [i for i, (g1, g2) in enumerate(pairs) if g1 in only_geoms or g2 in only_geoms]
            if not keep:
                return out
        efc, frames, positions = contacts.efc_address.tolist(), contacts.frame, contacts.pos
        body, entity = self._geom_body, self._entity_of_body
        f6 = np.zeros(6)
        for i in keep:
            if efc[i] < 0:
                continue
            g1, g2 = pairs[i]
            mujoco.mj_contactForce(m, d, i, f6)
            frame = frames[i].reshape(3, 3)
            # mj_contactForce gives the force of geom1 on geom2 in the contact frame (normal along
            # frame row 0, pointing from geom1 to geom2); side a = geom2 here.
            f_world = frame.T @ f6[:3]
            b1, b2 = body[g1], body[g2]
            out.append(ContactRecord(entity[b2], entity[b1], b2, b1, f_world, float(f6[0]), positions[i].copy()))
        return out

    def _check_egg(self) -> None:
        assert self._egg_body is not None
        force = max_normal_force_on(self.contact_records(self._egg_geoms), self._egg_body)
        self.egg_peak_force = max(self.egg_peak_force, force)
        if force > EGG_BREAK_FORCE_N:
            self.egg_broken = True

    def object_position(self, name: str) -> np.ndarray:
        """[m] World position of object ``name``."""
        return self.data.xpos[self.object_bodies[name]].copy()

    def object_lifted(self) -> bool:
        """The scene's target object is LIFT_HEIGHT_M above its start height (False for fixtures / none)."""
        target = self.variation.target
        if target not in self.object_bodies or not CATALOGUE[target].free:
            return False
        return bool(self.data.xpos[self.object_bodies[target]][2] - self._start_z[target] >= LIFT_HEIGHT_M)

    def holding(self, records: list[ContactRecord] | None = None) -> dict[Arm, str]:
        """What each hand holds: the welded object, else any free object that both jaws touch and is off the table.

        Args:
            records: this instant's :meth:`contact_records` when the caller has them already.
        """
        held: dict[Arm, str] = {arm: self.variation.held_by(arm).name for arm in self._welds}  # type: ignore[union-attr]
        records = self.contact_records() if records is None else records
        # One pass over the contacts: the hand's bodies touching each (entity, hand), and what touches the table.
        touching: dict[tuple[str, str], set[int]] = {}
        on_table: set[str] = set()
        for r in records:
            a, b = r.entity_a, r.entity_b
            if a == "table":
                on_table.add(b)
            elif b == "table":
                on_table.add(a)
            if a in _HANDS:
                touching.setdefault((b, a), set()).add(r.body_a)
            elif b in _HANDS:
                touching.setdefault((a, b), set()).add(r.body_b)
        for arm in _ARMS:
            if arm in held:
                continue
            hand = _HAND[arm]
            for name in self.object_bodies:  # the last object that qualifies, as the scene lists them
                if len(touching.get((name, hand), ())) >= 2 and name not in on_table:
                    held[arm] = name
        return held

    def scene_description(self, records: list[ContactRecord] | None = None, *,
                          held: dict[Arm, str] | None = None) -> SceneDescription:
        """The scene description the scene-oracle perception backend reads (:mod:`runtime.scene_description`).

        Args:
            records: this instant's :meth:`contact_records` when the caller has them already.
            held: :meth:`holding`'s answer at this instant when the caller has it.
        """
        held = self.holding(records) if held is None else held
        objects = []
        for o in self.variation.objects:
            p = self.object_position(o.name)
            spec = CATALOGUE.get(o.kind)
            position = (round(float(p[0]), 4), round(float(p[1]), 4), round(float(p[2]), 4))
            objects.append(SceneObject(o.name, o.kind, position, next((_side(a) for a, n in held.items() if n == o.name), None),
                                       spec.category if spec else "distractor"))
        var = self.variation
        return SceneDescription(var.template.name, var.seed, tuple(objects), var.task, var.description, var.target,
                                self.egg_broken, TABLE_TOP_Z)

    def hand_external_forces(self, records: list[ContactRecord] | None = None, *,
                             held: dict[Arm, str] | None = None) -> np.ndarray:
        """[N] Net external force the environment applies on each hand *and what it holds*, world frame.

        Per arm: the sum of every contact force on the hand's bodies and on the object it holds
        (:meth:`holding`: welded, or pinched by both jaws off the table) from any other entity
        (table, surface, plate, other objects, the robot's body), plus the held object's weight.
        The gripper's internal squeeze on the held object cancels (both sides are "mine"). This is
        what a wrist force sensor on the hand would measure, less the hand's own weight and inertia,
        and what a joint-torque estimator can see at most.

        Args:
            records: this instant's contacts (at least every one touching a hand or a held object).
            held: :meth:`holding`'s answer when the caller has it (else computed from ``records``).

        Returns:
            shape (2, 3), row = Arm.
        """
        m = self.model
        records = self.contact_records() if records is None else records
        held = self.holding(records) if held is None else held
        out = np.zeros((2, 3))
        for arm in _ARMS:
            mine = {_HAND[arm]}
            if arm in held:
                mine.add(held[arm])
                out[arm] += m.body_subtreemass[self.object_bodies[held[arm]]] * m.opt.gravity
            for r in records:
                if r.entity_a in mine and r.entity_b not in mine:
                    out[arm] += r.force_on_a
                elif r.entity_b in mine and r.entity_a not in mine:
                    out[arm] -= r.force_on_a
        return out

    def message(self) -> sim_ground_truth_t:
        """The ``sim_ground_truth_t`` of the current state (``state_seq`` left 0 for the caller)."""
        d = self.data
        records = self.contact_records()
        held = self.holding(records)
        agg = aggregate_contacts(records)
        msg = sim_ground_truth_t()
        msg.utime = round(d.time * 1e6)
        msg.state_seq = 0
        msg.scene = self.variation.scene
        msg.seed = self.variation.seed
        external = self.hand_external_forces(records, held=held) if self._hand_force_mean is None else self._hand_force_mean
        msg.hand_external_force = external.ravel().tolist()
        msg.hand_contact_force = np.linalg.norm(external, axis=1).tolist()
        msg.contacts = []
        for c in agg:
            ct = contact_t()
            ct.body_a, ct.body_b = c.body_a, c.body_b
            ct.force = c.force.tolist()
            ct.normal_force = c.normal_force
            ct.position = c.position.tolist()
            msg.contacts.append(ct)
        msg.num_contacts = len(msg.contacts)
        msg.objects = []
        for name, b in self.object_bodies.items():
            op = object_pose_t()
            op.name = name
            op.position = d.xpos[b].tolist()
            op.quaternion = d.xquat[b].tolist()
            msg.objects.append(op)
        msg.num_objects = len(msg.objects)
        msg.egg_broken = self.egg_broken
        msg.egg_peak_force = float(self.egg_peak_force)
        msg.egg_break_force = float(EGG_BREAK_FORCE_N)
        msg.object_lifted = self.object_lifted()
        msg.scene_description = self.scene_description(records, held=held).to_json()
        return msg



def _side(arm: Arm) -> str:
    return "left" if arm == Arm.LEFT else "right"
