"""What a tuning trial varies and how it is scored: pure functions, no simulator, no Ray.

A trial's **setting** scales the task entry's K and D (every axis, every arm the task uses, clamped
to the controller's admissible bounds) and, for grasp tasks, shifts the gripper close angle and
scales the gripper effort limit of the object the scene puts in the hand. Settings come from a
fixed grid, baseline (the database entry as it is) first, then in an order drawn with the
sampler seed; each setting runs on every seed of ``seeds`` (one trial = one setting on one seed).

**Score** of one trial (higher is better; a failed trial always scores below a successful one)::

    score = success - 0.3 * min(1, peak_force / 60 N) - 0.3 * min(1, max|e_z| / 0.035 m) - 0.1 * min(1, t / t_ref)

60 N is the largest hand contact force the task tests accept, 0.035 m the paper's largest max
|e_z| (Table 1), ``t_ref`` the trajectory's nominal duration (time counts little: the trajectory
is timed, only a slow settle adds). A setting's score is the mean over its seeds; the best setting
is the one with the highest mean among those that succeeded on every seed.
"""

from __future__ import annotations

import itertools
import math
import random
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any, Final

__all__ = [
    "D_SCALES",
    "K_SCALES",
    "Setting",
    "TrialResult",
    "best_setting",
    "settings",
    "trial_score",
]

K_SCALES: Final = (1.0, 0.75, 1.25, 0.5, 1.5, 2.0)
D_SCALES: Final = (1.0, 0.75, 1.5, 2.0)
CLOSE_DELTAS_RAD: Final = (0.0, -0.05, 0.05)  # [rad] added to the object's close_rad (grasps only)
EFFORT_SCALES: Final = (1.0, 0.8)  # times the object's effort_max_nm (grasps only)
F_REF_N: Final = 60.0  # [N]
E_REF_M: Final = 0.035  # [m]


@dataclass(frozen=True)
class Setting:
    """One point of the search space (dimensionless scales, [rad] delta)."""

    k_scale: float = 1.0
    d_scale: float = 1.0
    close_delta_rad: float = 0.0
    effort_scale: float = 1.0


@dataclass(frozen=True)
class TrialResult:
    """What one trial (setting x seed) measured.

    Attributes:
        setting_index: index of the setting in the trial plan.
        seed: scene variation seed.
        gains: per arm name, ``{"K": [3], "D": [3]}`` actually run [virtual N/m, N s/m].
        gripper: per arm name, ``{"id", "close_rad", "effort_max_nm"}`` (empty when none).
        success: the launcher's success rule.
        success_reason: its one-line reason.
        peak_contact_force_n: [N] largest hand contact force over the task (moving arms).
        max_abs_e_z_m: [m] largest |e_z| over the task (moving arms).
        time_s: [s] simulated time the task ran.
        score: :func:`trial_score`.
        wall_s: [s] wall time of the episode.
    """

    setting_index: int
    seed: int
    gains: dict[str, dict[str, list[float]]]
    gripper: dict[str, dict[str, Any]]
    success: bool
    success_reason: str
    peak_contact_force_n: float
    max_abs_e_z_m: float
    time_s: float
    score: float
    wall_s: float

    def to_json(self) -> dict[str, Any]:
        """JSON form (the ``trials`` rows of ``launcher.tune --json``)."""
        return asdict(self)


def trial_score(success: bool, peak_force_n: float, max_abs_e_z_m: float, time_s: float, t_ref_s: float) -> float:
    """The trial score of the module doc (nan figures count as the worst)."""

    def frac(x: float, ref: float) -> float:
        return 1.0 if math.isnan(x) else min(1.0, max(0.0, x / ref))

    return (1.0 if success else 0.0) - 0.3 * frac(peak_force_n, F_REF_N) - 0.3 * frac(max_abs_e_z_m, E_REF_M) \
        - 0.1 * frac(time_s, t_ref_s)


def settings(n: int, *, grasp: bool, sampler_seed: int = 0) -> list[Setting]:
    """``n`` distinct settings: the baseline first, then grid points in a seeded random order.

    Raises:
        ValueError: ``n`` < 1 or larger than the grid.
    """
    grid = [Setting(k, d, c, e) for k, d, c, e in itertools.product(
        K_SCALES, D_SCALES, CLOSE_DELTAS_RAD if grasp else (0.0,), EFFORT_SCALES if grasp else (1.0,))]
    if not 1 <= n <= len(grid):
        raise ValueError(f"need 1 <= settings <= {len(grid)} (the grid), got {n}")
    rest = grid[1:]
    random.Random(sampler_seed).shuffle(rest)
    return [grid[0], *rest[: n - 1]]


def best_setting(results: Sequence[TrialResult]) -> tuple[int, float] | None:
    """``(setting_index, mean score)`` of the best setting that succeeded on every seed, or ``None``."""
    by: dict[int, list[TrialResult]] = {}
    for r in results:
        by.setdefault(r.setting_index, []).append(r)
    ok = [(i, sum(r.score for r in rs) / len(rs)) for i, rs in by.items() if all(r.success for r in rs)]
    return max(ok, key=lambda t: (t[1], -t[0])) if ok else None
