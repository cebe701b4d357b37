"""Typed, immutable records of the two retrieval databases (schema version 1).

The JSON files are parsed into these once, by :mod:`retrieval.database`, which rejects anything
that does not fit; nothing downstream re-checks. The full field reference is ``retrieval/SCHEMA.md``.

Units: ``K`` [virtual N/m] and ``D`` [virtual N s/m] are the paper's virtual-model units (the
impedance model is an internal ODE, M e'' + D e' + K e = 0, not a physical spring), stored and
published as they are, never rescaled. Gripper angles [rad] follow the simulator's convention and
geometry, :mod:`g1_description.gripper` (the single source: q = 0 open, GRIPPER_Q_MAX = 1.2 rad
jaws touching, :func:`~g1_description.gripper.gripper_angle_for_width` the contact angle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

from lcm_types.joints import Arm
from lcm_types.tasks import TrajectoryName

__all__ = [
    "ARM_NAMES",
    "CATEGORIES",
    "CONTACT_F_MAX_DEFAULT_N",
    "F_MAX_DEFAULT_N",
    "GRIPPER_MODES",
    "GRIPPER_SCHEMA",
    "IMPEDANCE_SCHEMA",
    "OPEN_CLEARANCE_M",
    "PROVENANCES",
    "SCHEMA_VERSION",
    "SQUEEZE_MARGIN_RAD",
    "TRAJECTORIES",
    "ArmGainSpec",
    "GripperDatabase",
    "GripperEntry",
    "ImpedanceDatabase",
    "ImpedanceEntry",
]

SCHEMA_VERSION: Final = 1
IMPEDANCE_SCHEMA: Final = "hvlm.impedance_db"
GRIPPER_SCHEMA: Final = "hvlm.gripper_db"

# Trajectories rt_controller implements (the task catalogue's); an impedance entry must name one of them.
TRAJECTORIES: Final = frozenset(TrajectoryName)
# paper_table1: the value is the HumanoidVLM paper's Table 1. project_default_unvalidated: chosen
# by this project, never validated on hardware. sim_validated: tuned by `python -m launcher.tune` over
# simulator episodes and accepted with `python -m retrieval db accept` (the entry's `validation`
# records the evidence); validated in the simulator, not on hardware.
PROVENANCES: Final = frozenset({"paper_table1", "project_default_unvalidated", "sim_validated"})
CATEGORIES: Final = frozenset({"rigid", "soft", "deformable", "fragile", "tool"})
# [N] Default force limit of a hand (ArmGainSpec.F_max_N absent): by the most delicate category the
# arm may hold in the task (gripper_categories), else CONTACT_F_MAX_DEFAULT_N for a hand that only
# touches (surfaces, a held tool against a surface). Fragile objects low (the simulated egg breaks at
# 15 N of squeeze); rigid objects high enough for their weight plus placing them.
F_MAX_DEFAULT_N: Final[dict[str, float]] = {"fragile": 10.0, "soft": 20.0, "deformable": 20.0, "tool": 25.0,
                                            "rigid": 40.0}
CONTACT_F_MAX_DEFAULT_N: Final = 30.0
# "retrieve": stage 2 picks this arm's gripper entry; "none": the hand holds nothing (stays open).
GRIPPER_MODES: Final = frozenset({"retrieve", "none"})
ARM_NAMES: Final[dict[str, Arm]] = {"left": Arm.LEFT, "right": Arm.RIGHT}

# [rad] How the shipped gripper database's close_rad values were derived (the file stays explicit,
# nothing recomputes them at load time): close_rad = gripper_angle_for_width(nominal_width_m) +
# SQUEEZE_MARGIN_RAD[category], rounded to 1 mrad. The simulated servo squeezes about
# GRIPPER_KP / JAW_TCP_RADIUS = 250 N/rad past contact until the effort limit caps it, so the
# squeeze force is set by the effort limit, not by the margin: the controller sends
# min(rt_controller gripper_effort_max = 0.6 N m, the entry's effort_max_nm) (~7-10 N at 0.6 N m).
# The margin only has to reach contact wherever the open-loop grasp puts the object: an object
# sitting toward the jaw tips is touched later (~0.13 rad later at 1.5 cm). "fragile" (0.15) reaches
# an egg up to 1.1 cm nearer the tips; the egg's effort_max_nm (0.2 N m) keeps its squeeze <~ 9 N
# against the simulator's 15 N break threshold however far past contact the jaws are commanded.
# "soft" (0.22) closes past contact even for a fruit sitting 1.5 cm toward the jaw tips. Checked in
# the simulator by tests/test_sim_gripper_db.py and tests/test_sim_tasks.py.
SQUEEZE_MARGIN_RAD: Final[dict[str, float]] = {
    "fragile": 0.15,
    "soft": 0.22,
    "rigid": 0.15,
    "tool": 0.15,
    "deformable": 0.20,
}
# [m] An entry's open_rad must open the jaws (gripper_aperture) at least this much wider than the object.
OPEN_CLEARANCE_M: Final = 0.01


@dataclass(frozen=True, slots=True)
class ArmGainSpec:
    """Gains of one arm in one task.

    Attributes:
        arm: which arm.
        K: stiffness (x, y, z) [virtual N/m], each finite and >= 0.
        D: damping (x, y, z) [virtual N s/m], each finite and >= 0.
        provenance_K: provenance of each K component.
        provenance_D: provenance of each D component.
        gripper: ``"retrieve"`` (stage 2 picks a gripper entry) or ``"none"`` (hand holds nothing).
        gripper_context: stage-2 context for this arm; ``None`` uses the entry's scenario.
        gripper_categories: object categories this arm can hold in this task (stage 2 searches
            only those; stage 1 uses them as the object signal); ``None`` = any.
        F_max_N: [N] force limit of this hand in this task (> 0); ``None``: :meth:`force_limit`'s
            category default.
        K_rot: [virtual N m/rad] rotational stiffness about world x, y, z (each > 0), optional;
            ``None``: the hand keeps its fixed orientation (:mod:`rt_controller.rotational`).
        D_rot: [virtual N m s/rad] rotational damping (each > 0); given exactly when K_rot is.
    """

    arm: Arm
    K: tuple[float, float, float]
    D: tuple[float, float, float]
    provenance_K: tuple[str, str, str]
    provenance_D: tuple[str, str, str]
    gripper: str
    gripper_context: str | None
    gripper_categories: tuple[str, ...] | None = None
    F_max_N: float | None = None
    K_rot: tuple[float, float, float] | None = None
    D_rot: tuple[float, float, float] | None = None

    def force_limit(self) -> float:
        """[N] F_max_N, else the lowest F_MAX_DEFAULT_N of gripper_categories, else CONTACT_F_MAX_DEFAULT_N."""
        if self.F_max_N is not None:
            return self.F_max_N
        if self.gripper_categories:
            return min(F_MAX_DEFAULT_N[c] for c in self.gripper_categories)
        return CONTACT_F_MAX_DEFAULT_N


@dataclass(frozen=True, slots=True)
class ImpedanceEntry:
    """One task of the impedance database.

    Attributes:
        id: task id, e.g. ``"grasp_fragile"`` (the shipped database: one entry per
            :class:`lcm_types.tasks.TaskId`).
        scenario_id: id of the scenario, e.g. ``"grasp_fragile/tabletop"``.
        scenario: scenario description, the stage-2 context.
        descriptions: texts embedded for stage 1 (at least one).
        trajectory: trajectory the controller runs (one of :data:`TRAJECTORIES`).
        arms: gains per arm used, in arm order (left before right), each arm at most once.
        notes: free text (where the values come from).
        aliases: short action phrases (verbs) of the task, the stage-1 lexical signal.
        validation: accepted sim-validation records (``retrieval db accept``), oldest first; each a
            JSON object (candidate hash, code version, trials summary, accepted time).
    """

    id: str
    scenario_id: str
    scenario: str
    descriptions: tuple[str, ...]
    trajectory: str
    arms: tuple[ArmGainSpec, ...]
    notes: str
    aliases: tuple[str, ...] = ()
    validation: tuple[dict, ...] = ()  # type: ignore[type-arg]

    def categories(self) -> frozenset[str] | None:
        """Union of the arms' ``gripper_categories``; ``None`` when no arm constrains them."""
        cats = [c for a in self.arms if a.gripper_categories is not None for c in a.gripper_categories]
        return frozenset(cats) if cats else None


@dataclass(frozen=True, slots=True)
class GripperEntry:
    """One object of the gripper database.

    Attributes:
        id: object id, e.g. ``"egg"``.
        name: human-readable object name.
        category: one of :data:`CATEGORIES`.
        descriptions: texts embedded for stage 2 (at least one).
        nominal_width_m: object width across the grasp [m] (for simulator calibration).
        open_rad: open target [rad], ``0 <= open_rad < close_rad``, opening the jaws at least
            :data:`OPEN_CLEARANCE_M` wider than the object.
        close_rad: close target [rad], past the object's contact angle and ``< GRIPPER_Q_MAX`` (1.2 rad,
            jaws touching).
        effort_max_nm: gripper effort limit [N m] for this object, ``0 < effort_max_nm <=
            GRIPPER_EFFORT_MAX`` (2.0 N m, the simulated actuator's); the controller sends
            ``min(its configured gripper_effort_max, effort_max_nm)``, so it bounds the squeeze
            wherever the object sits along the jaws and however far close_rad is past contact.
        provenance: one of :data:`PROVENANCES`.
        notes: free text.
        aliases: other names, materials and categories of the object (stage-2 lexical signal).
    """

    id: str
    name: str
    category: str
    descriptions: tuple[str, ...]
    nominal_width_m: float
    open_rad: float
    close_rad: float
    effort_max_nm: float
    provenance: str
    notes: str
    aliases: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ImpedanceDatabase:
    """A validated impedance database.

    Attributes:
        entries: the tasks, in file order.
        content_sha256: SHA-256 of the file's canonical JSON (keys sorted), hex.
        source: the file it was read from (for messages).
    """

    entries: tuple[ImpedanceEntry, ...]
    content_sha256: str
    source: str

    def by_id(self, task_id: str) -> ImpedanceEntry:
        """The entry with ``task_id``; ``KeyError`` if none."""
        for entry in self.entries:
            if entry.id == task_id:
                return entry
        raise KeyError(task_id)


@dataclass(frozen=True, slots=True)
class GripperDatabase:
    """A validated gripper database (same attributes as :class:`ImpedanceDatabase`)."""

    entries: tuple[GripperEntry, ...]
    content_sha256: str
    source: str

    def by_id(self, gripper_id: str) -> GripperEntry:
        """The entry with ``gripper_id``; ``KeyError`` if none."""
        for entry in self.entries:
            if entry.id == gripper_id:
                return entry
        raise KeyError(gripper_id)
