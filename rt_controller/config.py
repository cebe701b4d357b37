"""Controller configuration: one keyword-only, frozen dataclass validated on construction.

Units are SI except K and D, which are the paper's virtual-model units (the impedance model is an
internal ODE, see :mod:`rt_controller.impedance`). Load a file with :func:`load_config`
(``.toml`` or ``.json``, keys = field names, unknown keys rejected).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from g1_description.gripper import GRIPPER_EFFORT_MAX
from g1_description.robot import (
    CONTROL_PERIOD_S,
    SERVO_KD_SHOULDER_ELBOW,
    SERVO_KD_WRIST,
    SERVO_KP_SHOULDER_ELBOW,
    SERVO_KP_WRIST,
)
from rt_controller.errors import ConfigError
from runtime.bounded_json import BoundedInputError, JsonLimits, load_json_file, load_toml_file
from runtime.gain_bounds import D_BOUNDS, HOLD_D, HOLD_K, K_BOUNDS

__all__ = ["IMPEDANCE_MODES", "ControllerConfig", "load_config"]

IMPEDANCE_MODES = ("force", "paper")  # see ControllerConfig.impedance_mode

Vec3 = tuple[float, float, float]
Bounds = tuple[float, float]


def _vec3(name: str, value: Any) -> Vec3:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}: expected 3 numbers, got {value!r}") from None
    if len(out) != 3 or not all(math.isfinite(v) for v in out):
        raise ConfigError(f"{name}: expected 3 finite numbers, got {value!r}")
    return out  # type: ignore[return-value]


@dataclass(frozen=True, kw_only=True)
class ControllerConfig:
    """Every tunable of the controller.

    Attributes:
        dt_nominal: [s] tick period; the update only ever sees this, never a clock.
        mass: [virtual kg] diagonal M of the translational impedance model (x, y, z). Fixed.
        default_K: [virtual N/m] gains in force before any gain set is applied (conservative).
        default_D: [virtual N s/m] damping in force before any gain set is applied.
        k_bounds: [virtual N/m] admissible (min, max) of every K entry of a gain set.
        d_bounds: [virtual N s/m] admissible (min, max) of every D entry of a gain set.
        kb_alpha: [1/s] the constant alpha of the Kronander-Billard condition; ``None`` derives
            0.9 * d_bounds[0] / max(mass), which satisfies D - alpha M > 0 for every admissible D.
        d_rate_max: [virtual N s/m / s] largest rate at which D may rise during a transition.
        k_rise_fraction: fraction (0, 1] of the largest K rise rate the condition allows that a
            transition uses (1 would sit exactly on the boundary of the condition).
        pending_max_age_s: [s] an accepted gain set not applied within this much controller time
            expires (a proposal computed for an old scene must not be applied much later).
        stale_timeout_s: [s] no valid robot state for this long -> hold (real-time mode).
        kp_shoulder_elbow: [N m/rad] joint stiffness of shoulder pitch/roll/yaw and elbow.
        kd_shoulder_elbow: [N m s/rad]
        kp_wrist: [N m/rad] joint stiffness of wrist roll/pitch/yaw.
        kd_wrist: [N m s/rad]
        joint_limit_margin: [rad] joint targets stay this far inside the model's limits.
        slew_rate_max: [rad/s] largest change of any joint target per second (per tick: * dt).
        workspace_lo: [m] per-arm (left, right) lower corner of the hand workspace box, world frame.
        workspace_hi: [m] per-arm upper corner.
        ik_iterations: damped-least-squares iterations per arm per tick.
        ik_damping: [m] damping lambda of the DLS step (Levenberg-Marquardt regulariser).
        ik_rot_weight: [m/rad] weight of the orientation error against the position error; the
            orientation reference is the hand orientation latched at seeding (fixed rotational
            impedance: the hand keeps its orientation).
        ik_posture_gain: fraction of the way to the rest posture (pose latched at seeding) closed per
            IK iteration in the null space of the hand task, in [0, 1].
        ik_fail_residual: [m] IK position residual above which the tick counts as an IK failure
            and the controller holds its last safe target. A target slightly out of reach (e.g. the
            impedance model overshooting at the edge of the workspace) is tracked best-effort within
            the joint limits and reported as ``ik_residual``; one this far out means a model mismatch
            or a bad reference.
        gripper_effort_max: [N m] gripper effort limit sent with every command. 0.6 N m bounds the
            squeeze to ~6-10 N wherever the object sits along the V-shaped jaws (the force is
            ~effort / distance from the jaw pivot): a position-only close to the database angle gives
            anything from no contact to > 30 N for a +-1.5 cm object placement (an egg breaks at 15 N).
            A gain set may lower it per arm (``arm_gains_t.gripper_effort_max_nm`` > 0, from the gripper
            database): the command then carries min(this, that) for that arm, never more than this.
        gripper_effort_bound: [N m] largest ``gripper_effort_max_nm`` a gain set may carry (a larger
            one is rejected); defaults to the simulated gripper's actuator limit, GRIPPER_EFFORT_MAX.
        gripper_default_open: [rad] gripper "open" target when the gain set has no entry for the arm.
        gripper_default_close: [rad] gripper "close" target when the gain set has no entry for the arm.
        trajectory_time_scale: multiplies every segment duration of the task trajectories.
        connect_speed_max: [m/s] peak hand speed of the connecting move a START plans from where the
            hands rest to the task anchor (:mod:`rt_controller.connect`; a minimum-jerk leg of length L
            lasts at least 15/8 L / this). 0.06: below the tuned approaches' ~0.08 m/s.
        connect_accel_max: [m/s²] peak hand acceleration of a connecting leg (at least √(10/√3 L / this)).
        connect_tolerance: [m] every task arm this close to the task anchor at a START: no connecting
            move, the task is laid out from the held pose (the tuned start is the anchor exactly).
        connect_distance_max: [m] a START with a task arm farther than this from the anchor is refused
            (a pose that far is no task's: move the arm back first).
        connect_reach_residual: [m] a START is refused when the IK, following the connecting move from
            the last command, misses one of its points by more than this (well below
            ``ik_fail_residual``: the task never starts into an IK failure).
        object_uncertainty_max: [m] a START whose object estimate (``task_command_t.objects``) expects
            a horizontal error above this is refused: too uncertain to lay a contact task out from.
        object_shift_max: [m] a START whose object lies farther than this (horizontally) from where the
            task was tuned with it, relative to the task anchor, is refused (outside the placements the
            tasks were validated on).
        object_region_lo: [m] lower corner of the box an object's footprint centre must lie in (the
            table top in front of the robot, world frame): an object outside it is off the table.
        object_region_hi: [m] upper corner of that box.
        allow_default_gains_start: let a task start on the controller's default gains when no
            retrieved gain set was ever accepted (off: a task needs a retrieved gain set).
        accept_interpolated: accept an ``interpolated`` gain set (gains blended by retrieval for an
            unseen task) when it is within its own bounds (``k_range`` / ``d_range``) and the
            configured ones; off (the default): it is rejected like an out-of-distribution set.
        impedance_mode: ``"force"`` (the default: it meets the evaluation's figures, see launcher/README.md):
            the estimated external force drives the model, M ë + D ė + K e = w M ẍ_ref − F_ext /
            force_scale (the hand yields to contact, K and D set how hard it presses); ``"paper"``: the
            paper's model as published, driven by the reference only (F_ext is still estimated,
            published and limited). See :mod:`rt_controller.force_feedback`.
        force_scale: [N per virtual N] physical force of one virtual-model force unit: the model's
            K, D, M act as force_scale × K [N/m], × D [N s/m], × M [kg] on the hand (100: the paper's
            F_virt 0.1-0.33 at 1-3.5 cm reads as 10-33 N, and a 100 kg virtual mass keeps the
            admittance loop stable against a stiff contact through the estimator lag).
        force_ref_weight: in force mode, the weight of the reference acceleration in the model's input
            (0: the pure admittance M ë + D ė + K e = −F_ext / force_scale; 1: also the paper mode's
            reference filtering). See :func:`rt_controller.force_feedback.model_input`.
        rot_inertia: [virtual kg m²] inertia of the rotational model (tasks with ``K_rot``;
            :mod:`rt_controller.rotational`).
        rot_scale: [N m per virtual N m] physical moment of one virtual unit of the rotational model.
        rot_max_angle: [rad] bound on the hand's rotation away from its reference orientation.
        rot_deadband_nm: [N m] radial dead band on the moment that drives the rotational model (0.6: a
            wrist joint's static friction reads as a moment of that size).
        force_deadband_n: [N] radial dead band on the force that drives the model (static friction
            of 0.6 N m per joint and the tau_est noise make a few N of the estimate unknowable).
        force_max_default_n: [N] force limit of an arm whose gain set carries none (``F_max_N`` 0).
        force_backoff_speed: [m/s] speed at which the command backs off along F_ext while the limit
            is exceeded (and returns at once it is 10 % below it).
        force_hold_s: [s] the limit exceeded this long without a break holds the arm (task aborted).
        wrench_tau_s: [s] time constant of the momentum observer (its first-order lag), >= dt_nominal.
        wrench_damping: [m²] damping of the least-squares map from joint residuals to the hand force.
        wrench_friction_nm: [N m] Coulomb friction per arm joint the estimator corrects for while a
            joint slides (0.6: Unitree's static friction figure for the G1 arm actuators).
        wrench_friction_v_s: [rad/s] velocity scale of that correction, f_c tanh(q̇ / v_s).
        wrench_band_nm: [N m] per-joint dead band of the estimate (unmodelled torque: 2 σ of the noise).
        wrench_band_stick: fraction of f_c (1 − |tanh(q̇ / v_s)|) added to the band (sticking friction).
    """

    dt_nominal: float = CONTROL_PERIOD_S
    mass: Vec3 = (1.0, 1.0, 1.0)
    default_K: Vec3 = HOLD_K  # runtime.gain_bounds: also retrieval's default set
    default_D: Vec3 = HOLD_D
    k_bounds: Bounds = K_BOUNDS  # runtime.gain_bounds: shared with the database validator
    d_bounds: Bounds = D_BOUNDS
    kb_alpha: float | None = None
    d_rate_max: float = 5.0
    k_rise_fraction: float = 0.9
    pending_max_age_s: float = 30.0
    stale_timeout_s: float = 0.1
    kp_shoulder_elbow: float = SERVO_KP_SHOULDER_ELBOW
    kd_shoulder_elbow: float = SERVO_KD_SHOULDER_ELBOW
    kp_wrist: float = SERVO_KP_WRIST
    kd_wrist: float = SERVO_KD_WRIST
    joint_limit_margin: float = 0.05
    slew_rate_max: float = 1.5
    workspace_lo: tuple[Vec3, Vec3] = ((-0.10, -0.20, 0.55), (-0.10, -0.65, 0.55))
    workspace_hi: tuple[Vec3, Vec3] = ((0.65, 0.65, 1.45), (0.65, 0.20, 1.45))
    ik_iterations: int = 1
    ik_damping: float = 0.02
    ik_rot_weight: float = 0.3
    ik_fail_residual: float = 0.05
    ik_posture_gain: float = 0.1
    gripper_effort_max: float = 0.6
    gripper_effort_bound: float = GRIPPER_EFFORT_MAX
    gripper_default_open: float = 0.0
    gripper_default_close: float = 0.8
    trajectory_time_scale: float = 1.0
    connect_speed_max: float = 0.06
    connect_accel_max: float = 0.1
    connect_tolerance: float = 0.005
    connect_distance_max: float = 0.45
    connect_reach_residual: float = 0.01
    object_uncertainty_max: float = 0.02
    object_shift_max: float = 0.12
    object_region_lo: Vec3 = (0.18, -0.45, 0.60)
    object_region_hi: Vec3 = (0.62, 0.45, 0.85)
    allow_default_gains_start: bool = False
    accept_interpolated: bool = False
    impedance_mode: str = "force"
    force_scale: float = 100.0
    force_deadband_n: float = 3.0
    force_ref_weight: float = 0.0
    rot_inertia: float = 0.05
    rot_scale: float = 1.0
    rot_max_angle: float = 0.35
    rot_deadband_nm: float = 0.6
    force_max_default_n: float = 40.0
    force_backoff_speed: float = 0.05
    force_hold_s: float = 1.0
    wrench_tau_s: float = 0.04
    wrench_damping: float = 3e-4
    wrench_friction_nm: float = 0.6
    wrench_friction_v_s: float = 0.02
    wrench_band_nm: float = 0.3
    wrench_band_stick: float = 0.6
    _alpha: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        self._normalise_vectors()
        self._check_scalars()
        self._derive_alpha()

    def _normalise_vectors(self) -> None:
        """mass / default gains / gain bounds / workspace box to checked float tuples."""
        for name in ("mass", "default_K", "default_D"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        for name in ("k_bounds", "d_bounds"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
                raise ConfigError(f"{name}: need 0 < min <= max (finite), got {getattr(self, name)!r}")
            c_lo, c_hi = K_BOUNDS if name == "k_bounds" else D_BOUNDS
            if lo < c_lo or hi > c_hi:
                raise ConfigError(f"{name}: ({lo:g}, {hi:g}) widens the contract's bounds ({c_lo:g}, {c_hi:g}) "
                                  "(runtime.gain_bounds); a config may only narrow them")
            object.__setattr__(self, name, (lo, hi))
        for name in ("object_region_lo", "object_region_hi"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        if any(lo >= hi for lo, hi in zip(self.object_region_lo, self.object_region_hi, strict=True)):
            raise ConfigError("object_region: every lo must be < hi")
        for name in ("workspace_lo", "workspace_hi"):
            value = getattr(self, name)
            if len(value) != 2:
                raise ConfigError(f"{name}: need one box corner per arm (left, right), got {value!r}")
            object.__setattr__(self, name, (_vec3(f"{name}[0]", value[0]), _vec3(f"{name}[1]", value[1])))
        for arm in (0, 1):
            if any(lo >= hi for lo, hi in zip(self.workspace_lo[arm], self.workspace_hi[arm], strict=True)):
                raise ConfigError(f"workspace arm {arm}: every lo must be < hi")

    def _check_scalars(self) -> None:
        """Every scalar field in its range."""
        positive = (
            "dt_nominal", "d_rate_max", "pending_max_age_s", "stale_timeout_s", "kp_shoulder_elbow",
            "kp_wrist", "slew_rate_max", "ik_damping", "ik_fail_residual", "trajectory_time_scale",
            "force_scale", "force_max_default_n", "force_backoff_speed", "force_hold_s", "wrench_damping",
            "wrench_friction_v_s", "rot_inertia", "rot_scale", "rot_max_angle", "connect_speed_max",
            "connect_accel_max", "connect_tolerance", "connect_distance_max", "connect_reach_residual",
            "object_uncertainty_max", "object_shift_max",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name}: must be a finite number > 0, got {value!r}")
        if self.impedance_mode not in IMPEDANCE_MODES:
            raise ConfigError(f"impedance_mode: one of {IMPEDANCE_MODES}, got {self.impedance_mode!r}")
        if not (isinstance(self.wrench_tau_s, int | float) and self.wrench_tau_s >= self.dt_nominal):
            raise ConfigError(f"wrench_tau_s: must be >= dt_nominal ({self.dt_nominal:g} s), got {self.wrench_tau_s!r}")
        for name in ("kd_shoulder_elbow", "kd_wrist", "joint_limit_margin", "ik_rot_weight", "gripper_effort_max",
                     "gripper_effort_bound", "force_deadband_n", "force_ref_weight", "wrench_friction_nm", "wrench_band_nm",
                     "wrench_band_stick", "rot_deadband_nm"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ConfigError(f"{name}: must be a finite number >= 0, got {value!r}")
        if any(m <= 0 for m in self.mass):
            raise ConfigError(f"mass: every entry must be > 0, got {self.mass!r}")
        if not 0.0 <= self.ik_posture_gain <= 1.0:
            raise ConfigError(f"ik_posture_gain: must be in [0, 1], got {self.ik_posture_gain!r}")
        if not 0.0 < self.k_rise_fraction <= 1.0:
            raise ConfigError(f"k_rise_fraction: must be in (0, 1], got {self.k_rise_fraction!r}")
        if self.connect_tolerance >= self.connect_distance_max:
            raise ConfigError(f"connect_tolerance ({self.connect_tolerance!r}) must be < connect_distance_max "
                              f"({self.connect_distance_max!r})")
        if not (isinstance(self.ik_iterations, int) and self.ik_iterations >= 1):
            raise ConfigError(f"ik_iterations: must be an int >= 1, got {self.ik_iterations!r}")

    def _derive_alpha(self) -> None:
        """Defaults inside the bounds, and the Kronander-Billard alpha (explicit or derived) admissible."""
        lo_k, hi_k = self.k_bounds
        lo_d, hi_d = self.d_bounds
        if not all(lo_k <= k <= hi_k for k in self.default_K) or not all(lo_d <= d <= hi_d for d in self.default_D):
            raise ConfigError("default_K/default_D must lie inside k_bounds/d_bounds")
        # Kronander-Billard needs one constant alpha with D(t) - alpha M > 0 for all t: the smallest
        # admissible D over the largest M bounds it for every gain the controller can ever apply.
        alpha_max = lo_d / max(self.mass)
        alpha = 0.9 * alpha_max if self.kb_alpha is None else float(self.kb_alpha)
        if not (math.isfinite(alpha) and 0.0 < alpha < alpha_max):
            raise ConfigError(f"kb_alpha: must be in (0, d_bounds[0]/max(mass) = {alpha_max:g}), got {self.kb_alpha!r}")
        object.__setattr__(self, "_alpha", alpha)

    @property
    def alpha(self) -> float:
        """[1/s] The Kronander-Billard alpha in use (explicit or derived)."""
        return self._alpha

    @property
    def stale_ticks(self) -> int:
        """Ticks without a valid state after which the controller holds (ceil of timeout / dt)."""
        return max(1, math.ceil(self.stale_timeout_s / self.dt_nominal - 1e-9))

    @property
    def pending_max_age_ticks(self) -> int:
        """Ticks after which an unapplied pending gain set expires."""
        return max(1, math.ceil(self.pending_max_age_s / self.dt_nominal - 1e-9))

    def replace(self, **changes: Any) -> ControllerConfig:
        """A copy with ``changes`` applied (validated again)."""
        return dataclasses.replace(self, **changes)


_CONFIG_LIMITS = JsonLimits(max_bytes=1024 * 1024, max_depth=8, max_items=1000, max_string_chars=4096)


def load_config(path: str | Path) -> ControllerConfig:
    """Read a ``.toml`` or ``.json`` file whose keys are :class:`ControllerConfig` fields.

    Raises:
        ConfigError: unreadable file, unknown key, or an invalid value (the message says which).
    """
    path = Path(path)
    try:  # bounded: size, UTF-8, nesting, numbers, duplicate keys (runtime.bounded_json)
        data = load_toml_file(path) if path.suffix == ".toml" else load_json_file(path, limits=_CONFIG_LIMITS)
    except BoundedInputError as exc:
        raise ConfigError(f"cannot read controller config: {exc}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a table/object of field names")
    known = {f.name for f in dataclasses.fields(ControllerConfig) if f.init}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {unknown}; known: {sorted(known)}")
    try:
        return ControllerConfig(**data)
    except TypeError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
