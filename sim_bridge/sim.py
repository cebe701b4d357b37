"""The simulated G1: one scene variation in MuJoCo, driven by the G1 motor law every physics step.

:class:`G1Sim` implements :class:`sim_bridge.robot_side.RobotSide` and has no I/O: the LCM node
(:mod:`sim_bridge.node`) and the tests drive it through ``write_command`` / ``advance`` /
``read_state`` / ``ground_truth``. Everything is deterministic given (scene, seed, commands).

Behaviour before the first command: the arms hold the start pose (PD at the default hold gains
toward it, with the static gravity torque of that pose as feed-forward) and each gripper holds
its start angle (open, or just closed on the object it starts holding) at full effort.

Start-held objects (massage ball, fork, sauce bottle + egg) hang in the jaws *and* are attached
to the wrist by a weld constraint, so a tool cannot slip out while it is used. The weld is
released for good once that gripper opens 0.1 rad wider than the object: then physics alone
decides (placing the bottle and the egg works by opening the gripper).
"""

from __future__ import annotations

from typing import Final

import mujoco
import numpy as np

from g1_description import GRIPPER_JOINT, TCP_SITE, WRIST_BODY
from g1_description import gripper as grip
from g1_description.joint_command import JointCommand
from g1_description.motor_law import gripper_target, gripper_torque, motor_torque, slew
from g1_description.robot import CONTROL_PERIOD_S, DEFAULT_HOLD_KD, DEFAULT_HOLD_KP
from lcm_types import contact_t, object_pose_t, robot_state_t, sim_ground_truth_t
from lcm_types.joints import ARM_JOINT_NAMES, NUM_ARM_JOINTS, Arm
from lcm_types.scene_description import SceneDescription, SceneObject
from sim_bridge.contacts import ContactRecord, aggregate_contacts, max_normal_force_on
from sim_bridge.errors import SimBridgeError
from sim_bridge.objects import CATALOGUE, EGG_BREAK_FORCE_N
from sim_bridge.scene_model import build_scene_model, held_pose_in_wrist, weld_name
from sim_bridge.scenes import LIFT_HEIGHT_M, SceneVariation, sample_variation
from sim_bridge.torque_sensing import TorqueSensing

__all__ = ["RELEASE_MARGIN_RAD", "G1Sim"]

RELEASE_MARGIN_RAD: Final = 0.1  # [rad] a held object's weld goes once the gripper opens this much past it
_ARMS: Final = tuple(Arm)  # iterating the enum class itself costs ~1 us a loop (these loops run every physics step)
_HAND: Final = {Arm.LEFT: "left_hand", Arm.RIGHT: "right_hand"}  # an arm's hand entity
_HANDS: Final = frozenset(_HAND.values())


class G1Sim:
    """One scene variation of the G1 in MuJoCo.

    Args:
        scene: scene name (:func:`sim_bridge.scenes.scene_names`).
        seed: variation seed.
        sensing: joint friction and ``tau_est`` noise (:mod:`sim_bridge.torque_sensing`; default on).
    """

    def __init__(self, scene: str, seed: int, *, sensing: TorqueSensing | None = None) -> None:
        self.variation: SceneVariation = sample_variation(scene, seed)
        self.sensing = sensing or TorqueSensing()
        self.model = build_scene_model(self.variation)
        m = self.model
        arm_joints = [m.joint(n) for n in ARM_JOINT_NAMES]
        self._arm_qadr = np.array([j.qposadr[0] for j in arm_joints])
        self._arm_dadr = np.array([j.dofadr[0] for j in arm_joints])
        m.dof_frictionloss[self._arm_dadr] = self.sensing.arm_friction_nm
        self.data = mujoco.MjData(self.model)
        self.n_substeps = round(CONTROL_PERIOD_S / m.opt.timestep)
        self._arm_act = np.array([m.actuator(n).id for n in ARM_JOINT_NAMES])
        self._tau_limit = np.array([m.actuator(n).ctrlrange[1] for n in ARM_JOINT_NAMES])
        grip_joints = [m.joint(GRIPPER_JOINT[a]) for a in Arm]
        self._grip_qadr = np.array([j.qposadr[0] for j in grip_joints])
        self._grip_dadr = np.array([j.dofadr[0] for j in grip_joints])
        self._grip_act = np.array([m.actuator(GRIPPER_JOINT[a]).id for a in Arm])
        self._tcp_site = [m.site(TCP_SITE[a]).id for a in Arm]
        self._entity_of_body = self._entities()
        self._object_bodies = {o.name: m.body(o.name).id for o in self.variation.objects}
        egg = self._object_bodies.get("egg")
        self._egg_body: int | None = egg
        self._egg_geoms = set(np.flatnonzero(m.geom_bodyid == egg).tolist()) if egg is not None else set()
        self._geom_body: list[int] = m.geom_bodyid.tolist()  # body of each geom, as Python ints (read per contact)
        geom_entity = [self._entity_of_body[b] for b in self._geom_body]
        self._hand_geoms = {g for g, e in enumerate(geom_entity) if e in _HANDS}
        self._object_geoms = {name: {g for g, e in enumerate(geom_entity) if e == name} for name in self._object_bodies}
        self.reset()

    # ----------------------------------------------------------------- set-up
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

    def reset(self) -> None:
        """Back to the variation's start: arms at the start pose, held objects in the jaws, no command."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self._arm_qadr] = self.variation.arm_q_start
        grip_q = np.zeros(2)
        for arm in Arm:
            obj = self.variation.held_by(arm)
            if obj is not None:
                grip_q[arm] = held_pose_in_wrist(arm, obj.kind).gripper_q
        d.qpos[self._grip_qadr] = grip_q
        mujoco.mj_kinematics(m, d)
        self._welds: dict[Arm, int] = {}
        for arm in Arm:
            obj = self.variation.held_by(arm)
            if obj is None:
                continue
            held = held_pose_in_wrist(arm, obj.kind)
            wrist = m.body(WRIST_BODY[arm]).id
            pos = d.xpos[wrist] + d.xmat[wrist].reshape(3, 3) @ held.pos
            quat = np.zeros(4)
            mujoco.mju_mulQuat(quat, d.xquat[wrist], held.quat)
            jnt = m.joint(f"{obj.name}_free")
            d.qpos[jnt.qposadr[0]:jnt.qposadr[0] + 7] = [*pos, *quat]
            self._welds[arm] = m.equality(weld_name(arm)).id
        mujoco.mj_forward(m, d)
        # Static gravity torque of the start pose (qvel = 0): the feed-forward of the start hold.
        tau_g = d.qfrc_bias[self._arm_dadr].copy()
        squeeze = np.array([0.03 if self.variation.held_by(a) is not None else 0.0 for a in Arm])
        # The start-pose hold: PD at the default hold gains toward the start pose, the static gravity
        # torque as feed-forward, grippers held where they start.
        self._command = JointCommand.hold(self.variation.arm_q_start, np.array(DEFAULT_HOLD_KP), np.array(DEFAULT_HOLD_KD),
                                          grip_q + squeeze, np.full(2, grip.GRIPPER_EFFORT_MAX), tau_ff=tau_g)
        self._grip_setpoint = grip_q + squeeze
        self._start_z = {n: float(d.xpos[b][2]) for n, b in self._object_bodies.items()}
        self.egg_broken = False
        self.egg_peak_force = 0.0
        self.last_arm_tau = np.zeros(NUM_ARM_JOINTS)
        # tau_est noise: one generator per episode, seeded by the scene seed (same episode, same noise).
        self._tau_rng = np.random.default_rng([int(self.variation.seed), 0x7A0E])
        self._tau_sum, self._tau_count = np.zeros(NUM_ARM_JOINTS), 0  # motor torque since the last read_state
        self._hand_force_mean: np.ndarray | None = None  # [N] (2, 3) over the last advance(); None before one

    # ---------------------------------------------------------- RobotSide API
    def write_command(self, command: JointCommand) -> JointCommand:
        """Latch ``command``; it is applied on every physics step until the next one.

        Raises:
            SimBridgeError: a non-finite value or a negative gain/effort (the command is not latched).
        """
        reason = command.unfit_reason()
        if reason:
            raise SimBridgeError(reason)
        self._command = command
        return command

    @property
    def command(self) -> JointCommand:
        """The command in force (the start-pose hold, seq -1, before the first one)."""
        return self._command

    def physics_step(self) -> None:
        """One physics step (2 ms): motor law from the latest command, gripper servo, ``mj_step``."""
        m, d, c = self.model, self.data, self._command
        q, dq = d.qpos[self._arm_qadr], d.qvel[self._arm_dadr]
        tau = motor_torque(q, dq, c.q_des, c.dq_des, c.kp, c.kd, c.tau_ff, self._tau_limit)
        gq, gdq = d.qpos[self._grip_qadr], d.qvel[self._grip_dadr]
        self._grip_setpoint = slew(self._grip_setpoint, gripper_target(c.gripper_q_des, grip.GRIPPER_Q_MAX),
                                   grip.GRIPPER_MAX_SPEED * m.opt.timestep)
        tau_g = gripper_torque(gq, gdq, self._grip_setpoint, c.gripper_effort_max, grip.GRIPPER_KP, grip.GRIPPER_KD,
                               grip.GRIPPER_EFFORT_MAX)
        d.ctrl[self._arm_act] = tau
        d.ctrl[self._grip_act] = tau_g
        self.last_arm_tau = tau
        self._tau_sum += tau
        self._tau_count += 1
        mujoco.mj_step(m, d)
        if self._egg_body is not None and not self.egg_broken:
            self._check_egg()

    def advance(self) -> None:
        """One control period (CONTROL_PERIOD_S of physics), then the held-object release rule.

        Also averages the hands' net external force over the period's physics steps (the ground truth
        :meth:`ground_truth` reports: what a 50 Hz measurement of the period can see)."""
        f_sum = np.zeros((2, 3))
        held = self.holding()  # what each hand holds, once per period (the sum below needs only its contacts)
        geoms = self._hand_geoms | {g for name in held.values() for g in self._object_geoms[name]}
        for _ in range(self.n_substeps):
            self.physics_step()
            f_sum += self.hand_external_forces(self.contact_records(geoms), held=held)
        self._hand_force_mean = f_sum / self.n_substeps
        for arm, eq in list(self._welds.items()):
            obj = self.variation.held_by(arm)
            assert obj is not None
            open_limit = held_pose_in_wrist(arm, obj.kind).gripper_q - RELEASE_MARGIN_RAD
            if self.data.qpos[self._grip_qadr[arm]] < open_limit:
                self.data.eq_active[eq] = 0
                del self._welds[arm]

    def read_state(self) -> robot_state_t:
        """Measured state (``seq`` is left 0 for the caller to number)."""
        d = self.data
        msg = robot_state_t()
        msg.utime = round(d.time * 1e6)
        msg.seq = 0
        msg.command_seq = self._command.seq
        msg.q = d.qpos[self._arm_qadr].tolist()
        msg.dq = d.qvel[self._arm_dadr].tolist()
        tau = d.actuator_force[self._arm_act]
        if self.sensing.period_mean and self._tau_count > 0:
            tau = self._tau_sum / self._tau_count
        self._tau_sum, self._tau_count = np.zeros(NUM_ARM_JOINTS), 0
        if self.sensing.tau_noise_nm > 0.0:
            tau = tau + self._tau_rng.normal(0.0, self.sensing.tau_noise_nm, NUM_ARM_JOINTS)
        msg.tau_est = tau.tolist()
        msg.gripper_q = d.qpos[self._grip_qadr].tolist()
        msg.gripper_dq = d.qvel[self._grip_dadr].tolist()
        msg.gripper_effort = d.actuator_force[self._grip_act].tolist()
        msg.source = robot_state_t.SOURCE_SIM
        msg.fault = False
        msg.fault_reason = ""
        return msg

    # ---------------------------------------------------------- ground truth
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

    def tcp_position(self, arm: Arm) -> np.ndarray:
        """[m] World position of the TCP site of ``arm``."""
        return self.data.site_xpos[self._tcp_site[arm]].copy()

    def object_position(self, name: str) -> np.ndarray:
        """[m] World position of object ``name``."""
        return self.data.xpos[self._object_bodies[name]].copy()

    def object_lifted(self) -> bool:
        """The scene's target object is LIFT_HEIGHT_M above its start height (False for fixtures / none)."""
        target = self.variation.target
        if target not in self._object_bodies or not CATALOGUE[target].free:
            return False
        return bool(self.data.xpos[self._object_bodies[target]][2] - self._start_z[target] >= LIFT_HEIGHT_M)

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
            for name in self._object_bodies:  # the last object that qualifies, as the scene lists them
                if len(touching.get((name, hand), ())) >= 2 and name not in on_table:
                    held[arm] = name
        return held

    def scene_description(self, records: list[ContactRecord] | None = None, *,
                          held: dict[Arm, str] | None = None) -> SceneDescription:
        """The scene description the scene-oracle perception backend reads (:mod:`lcm_types.scene_description`).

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
                                self.egg_broken)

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
                out[arm] += m.body_subtreemass[self._object_bodies[held[arm]]] * m.opt.gravity
            for r in records:
                if r.entity_a in mine and r.entity_b not in mine:
                    out[arm] += r.force_on_a
                elif r.entity_b in mine and r.entity_a not in mine:
                    out[arm] -= r.force_on_a
        return out

    def ground_truth(self) -> sim_ground_truth_t:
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
        for name, b in self._object_bodies.items():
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
