"""Did the task succeed? One rule per catalogue task (:data:`SUCCESS_RULES`, keyed on
:class:`lcm_types.tasks.TaskId`), over the simulator's ground truth while the task ran.

Pure functions of recorded ``sim_ground_truth_t`` samples (only simulation can say this; the
controller never sees ground truth). The rules are what the paper's task groups need:

* ``follow_surface``: the right hand kept contact with the curved surface for at least
  ``CONTACT_KEPT_FRACTION`` of the ``action`` segment;
* ``apply_pressure``: the held ball pressed on the cushion (normal force above ``PRESS_MIN_N``) for
  at least half of the ``action`` segment;
* ``dual_placement``: both objects end released (touching no hand) on their plates, the bottle
  upright (tilt below ``UPRIGHT_MAX_TILT_RAD``), egg unbroken;
* ``tool_poke``: the fork touched the tomato (normal force above ``POKE_MIN_N``) at least once;
* the four ``grasp_*`` tasks: the target ends lifted (``object_lifted``), egg unbroken;
* ``place_single``: the ball ends released on the plate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Final

from lcm_types.tasks import TaskId

__all__ = ["CONTACT_KEPT_FRACTION", "POKE_MIN_N", "PRESS_MIN_N", "SUCCESS_RULES", "UPRIGHT_MAX_TILT_RAD", "Outcome", "Rule",
           "Sample", "judge", "tilt_rad"]

CONTACT_KEPT_FRACTION = 0.8
PRESS_MIN_N = 0.5  # [N]
POKE_MIN_N = 0.2  # [N]
UPRIGHT_MAX_TILT_RAD = math.radians(30.0)
_TOUCH_N = 0.05  # [N] any normal force above this counts as touching


@dataclass(frozen=True)
class Sample:
    """One tick while the task ran: the controller's segment and the ground truth of that tick."""

    segment: str
    gt: Any  # sim_ground_truth_t


@dataclass(frozen=True)
class Outcome:
    """Whether the task succeeded, and why (one human-readable line)."""

    success: bool
    reason: str


def _force(gt: Any, a: str, b: str) -> float:
    """[N] summed normal force between entities ``a`` and ``b`` (either order, prefix match on b)."""
    total = 0.0
    for c in gt.contacts:
        pair = (c.body_a, c.body_b)
        if (pair[0] == a and pair[1].startswith(b)) or (pair[1] == a and pair[0].startswith(b)):
            total += c.normal_force
    return total


def tilt_rad(gt: Any, obj: str) -> float:
    """[rad] angle between the object's body z axis and the world vertical (nan if not in ``gt``)."""
    for o in gt.objects:
        if o.name == obj:
            _w, x, y, _z = o.quaternion
            # z component of the body z axis in world coordinates: 1 - 2 (x^2 + y^2).
            return math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y))))
    return float("nan")


def _touches_hand(gt: Any, obj: str) -> bool:
    return _force(gt, obj, "left_hand") > _TOUCH_N or _force(gt, obj, "right_hand") > _TOUCH_N


def _fraction(samples: Sequence[Sample], segment: str, pred: Any) -> tuple[float, int]:
    seg = [s for s in samples if s.segment == segment]
    if not seg:
        return 0.0, 0
    return sum(1 for s in seg if pred(s.gt)) / len(seg), len(seg)


Rule = Callable[[Sequence[Sample], Any, bool], Outcome]  # (samples, final ground truth, egg broken) -> outcome


def _follow_surface(samples: Sequence[Sample], final: Any, broken: bool) -> Outcome:
    frac, n = _fraction(samples, "action", lambda gt: _force(gt, "right_hand", "curved_surface") > _TOUCH_N)
    return Outcome(n > 0 and frac >= CONTACT_KEPT_FRACTION, f"contact with the surface in {frac:.0%} of {n} action ticks")


def _apply_pressure(samples: Sequence[Sample], final: Any, broken: bool) -> Outcome:
    frac, n = _fraction(samples, "action", lambda gt: _force(gt, "massage_ball", "cushion") > PRESS_MIN_N)
    return Outcome(n > 0 and frac >= 0.5,
                   f"ball pressing on the cushion (> {PRESS_MIN_N} N) in {frac:.0%} of {n} action ticks")


def _dual_placement(samples: Sequence[Sample], final: Any, broken: bool) -> Outcome:
    placed = {o: _force(final, o, "left_plate" if o == "sauce_bottle" else "right_plate") > _TOUCH_N
              and not _touches_hand(final, o) for o in ("sauce_bottle", "egg")}
    tilt = tilt_rad(final, "sauce_bottle")
    upright = tilt < UPRIGHT_MAX_TILT_RAD
    ok = all(placed.values()) and upright and not broken
    return Outcome(ok, f"on its plate and released: {placed}; bottle tilt {math.degrees(tilt):.0f} deg; "
                       f"egg broken: {broken}")


def _tool_poke(samples: Sequence[Sample], final: Any, broken: bool) -> Outcome:
    peak = max(_force(s.gt, "fork", "tomato") for s in samples)
    return Outcome(peak > POKE_MIN_N, f"peak fork-tomato normal force {peak:.2f} N")


def _grasp(samples: Sequence[Sample], final: Any, broken: bool) -> Outcome:
    ok = bool(final.object_lifted) and not broken
    return Outcome(ok, f"target lifted at the end: {bool(final.object_lifted)}; egg broken: {broken}")


def _place_single(samples: Sequence[Sample], final: Any, broken: bool) -> Outcome:
    ok = _force(final, "tennis_ball", "plate") > _TOUCH_N and not _touches_hand(final, "tennis_ball")
    return Outcome(ok, f"ball on the plate and released: {ok}")


# The success rule of each catalogue task (lcm_types.tasks.TaskId), keyed on it.
SUCCESS_RULES: Final[Mapping[str, Rule]] = MappingProxyType({
    TaskId.FOLLOW_SURFACE: _follow_surface,
    TaskId.APPLY_PRESSURE: _apply_pressure,
    TaskId.DUAL_PLACEMENT: _dual_placement,
    TaskId.TOOL_POKE: _tool_poke,
    TaskId.GRASP_RIGID: _grasp,
    TaskId.GRASP_SOFT: _grasp,
    TaskId.GRASP_DEFORMABLE: _grasp,
    TaskId.GRASP_FRAGILE: _grasp,
    TaskId.PLACE_SINGLE: _place_single,
})


def judge(scene: str, samples: Sequence[Sample]) -> Outcome:
    """Apply the rule of ``scene`` (:data:`SUCCESS_RULES`, the module docstring) to the samples of one task run."""
    if not samples:
        return Outcome(False, "no ground truth recorded while the task ran")
    rule = SUCCESS_RULES.get(scene)
    if rule is None:
        return Outcome(False, f"no success rule for scene {scene!r}")
    return rule(samples, samples[-1].gt, any(s.gt.egg_broken for s in samples))
