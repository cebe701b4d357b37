"""Inverse kinematics of each 7-DoF arm: a few damped-least-squares steps per tick.

Why DLS and not pink's QP: the controller runs a handful of iterations per tick from the last
commanded configuration, so each solve is a small correction of a 6×7 problem. A DLS step
dq = Jᵀ (J Jᵀ + λ² I)⁻¹ W e is closed-form, deterministic (no solver tolerances or warm-start
state), about 10× cheaper than ``pink.solve_ik`` (13 µs vs 95 µs per arm measured on the project
machines), and robust at singularities thanks to the damping λ. Joint position limits (minus a
margin) are enforced exactly by clamping; joints that sit on a limit and are pushed outward are
removed from the step and the step is solved again (one active-set pass), so the remaining joints
keep reducing the error on unreachable targets. The seventh DoF is pulled toward a rest posture
(the pose latched at seeding) inside the task's null space, so the elbow does not drift.
Velocity limits are the per-tick slew limit in :mod:`rt_controller.safety`, applied to the final
target. The orientation target is tracked with
weight ``rot_weight`` [m/rad] (fixed rotational impedance: the hand keeps its latched orientation).
The kinematics of each iterate come from pinocchio (:class:`rt_controller.model.ArmModel`); the
arithmetic of an iteration and the final choice run compiled (:mod:`rt_controller.kernels`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from g1_description.robot import JOINTS_PER_ARM
from rt_controller.kernels import ik_finish, ik_iteration
from rt_controller.model import ArmModel

__all__ = ["DlsIk", "IkResult"]

_MAX_STEP = 0.2  # [rad] per iteration: keeps each linearisation local


@dataclass(frozen=True)
class IkResult:
    """Outcome of one IK solve.

    Attributes:
        q: [rad] joint targets, shape (14,), within [lower, upper].
        pos_residual: [m] |x_target − FK(q)| per arm, shape (2,).
        rot_residual: [rad] orientation error angle per arm, shape (2,).
        ok: every value finite.
    """

    q: np.ndarray
    pos_residual: np.ndarray
    rot_residual: np.ndarray
    ok: bool


class DlsIk:
    """Damped least squares with clamped joint limits, both arms per call.

    The damping follows Levenberg–Marquardt as in Sugihara (2011): λ² = λ₀² + |W e|², so far
    from the target (or near a singularity, where the error stops shrinking) the step shortens
    by itself. A step that increased an arm's weighted error is undone and retried at half length,
    so the error never increases from one iteration to the next.

    Args:
        model: the arm model.
        lower: [rad] lowest allowed target per joint, shape (14,) (limits + margin).
        upper: [rad] highest allowed target per joint, shape (14,).
        damping: [m] λ₀.
        rot_weight: [m/rad] weight of the orientation error rows.
        iterations: steps per solve.
        posture_gain: fraction of the distance to the rest posture closed per iteration inside the
            task's null space (the 7th DoF of each arm: keeps the elbow from drifting).
    """

    def __init__(self, model: ArmModel, lower: np.ndarray, upper: np.ndarray, *, damping: float,
                 rot_weight: float, iterations: int, posture_gain: float = 0.1) -> None:
        self.model = model
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.lam2 = float(damping) * float(damping)
        self.w = np.array([1.0, 1.0, 1.0, rot_weight, rot_weight, rot_weight], dtype=np.float64)
        self.iterations = int(iterations)
        self.posture_gain = float(posture_gain)
        self._lo2, self._hi2 = self.lower.reshape(2, JOINTS_PER_ARM), self.upper.reshape(2, JOINTS_PER_ARM)
        self._eye3x2 = np.tile(np.eye(3), (2, 1, 1))

    def solve(self, q_seed: np.ndarray, x_target: np.ndarray, R_target: np.ndarray,
              q_rest: np.ndarray | None = None) -> IkResult:
        """Move ``q_seed`` toward the TCP targets of both arms.

        Args:
            q_seed: [rad] start configuration, shape (14,) (the last command).
            x_target: [m] TCP position targets, shape (2, 3), world frame.
            R_target: TCP orientation targets, shape (2, 3, 3), world-from-TCP.
            q_rest: [rad] rest posture for the null-space pull, shape (14,); ``q_seed`` when omitted.

        Returns:
            The clamped joint targets and residuals.
        """
        lo, hi = self._lo2, self._hi2
        q = np.minimum(np.maximum(np.asarray(q_seed, dtype=np.float64).reshape(2, JOINTS_PER_ARM), lo), hi)
        rest = q.copy() if q_rest is None else np.asarray(q_rest, dtype=np.float64).reshape(2, JOINTS_PER_ARM)
        x_t, R_t = np.asarray(x_target, dtype=np.float64), np.asarray(R_target, dtype=np.float64)
        # The best iterate so far per arm (q, weighted error, orientation, cost), the step scale and
        # the last step: the kernel's state, updated in place.
        q_best, ew_best, rot_best = q.copy(), np.zeros((2, 6)), np.array(self._eye3x2)
        cost_best, scale, step = np.full(2, np.inf), np.ones(2), np.zeros((2, JOINTS_PER_ARM))
        for it in range(self.iterations):
            pos, rot, jac = self.model.jacobians(q.ravel())
            ik_iteration(it, q, jac, pos, rot, x_t, R_t, rest, lo, hi, self.w, self.lam2, self.posture_gain,
                         _MAX_STEP, q_best, ew_best, rot_best, cost_best, scale, step)
        # Keep the best iterate of each arm (the last step may not have helped) and its residuals. An
        # arm's pose depends on its own 7 joints only, so the best iterate's errors of an arm are what
        # FK at the mixed configuration would give again for it (no second FK).
        pos, rot = self.model.fk(q.ravel())
        pos_res, rot_res = np.empty(2), np.empty(2)
        ok = ik_finish(q, pos, rot, x_t, R_t, self.w, q_best, ew_best, rot_best, cost_best, pos_res, rot_res)
        return IkResult(q=q.ravel(), pos_residual=pos_res, rot_residual=rot_res, ok=bool(ok))
