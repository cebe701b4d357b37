"""The numpy formulations of the IK step and the dead-banded force solve that
:mod:`rt_controller.kernels` replaced (rt_controller/ik.py and rt_controller/wrench.py before the
compiled kernels, unchanged but for the names): the reference the kernels are checked against in
tests/test_controller_kernels.py. Not used by the stack.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from g1_description.robot import JOINTS_PER_ARM, NUM_ARM_JOINTS
from rt_controller.ik import IkResult
from rt_controller.model import ArmModel

__all__ = ["NumpyDlsIk", "numpy_hand_forces"]

_solve = np.linalg.solve  # (was rt_controller.linalg.solve: the same LAPACK call without the wrapper's checks)
_MAX_STEP = 0.2  # [rad] per iteration: keeps each linearisation local

# The ufunc reductions behind ndarray.sum / .any / .max (the same computation, without the method
# wrappers' per-call cost; axis=None where the whole array is reduced).
_sum, _any, _max = np.add.reduce, np.logical_or.reduce, np.maximum.reduce


class NumpyDlsIk:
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
        self.lam2 = damping * damping
        self.w = np.array([1.0, 1.0, 1.0, rot_weight, rot_weight, rot_weight])
        self.iterations = iterations
        self.posture_gain = posture_gain
        self.limit_passes = self.worse_steps = 0  # (added: counters of the rare paths)
        self._eye6 = np.eye(6)
        self._w_col = self.w[:, None]
        self._lo2, self._hi2 = self.lower.reshape(2, JOINTS_PER_ARM), self.upper.reshape(2, JOINTS_PER_ARM)
        # Per-solve starting values, shared (never written: every update makes a new array).
        self._inf2, self._ones2, self._zeros27 = np.full(2, np.inf), np.ones(2), np.zeros((2, JOINTS_PER_ARM))
        self._no2, self._zeros26, self._eye3x2 = np.zeros(2, dtype=bool), np.zeros((2, 6)), np.tile(np.eye(3), (2, 1, 1))
        for a in (self._inf2, self._ones2, self._zeros27, self._no2, self._zeros26, self._eye3x2):
            a.flags.writeable = False

    def _limit_pass(self, q_arm: np.ndarray, *, lo: np.ndarray, hi: np.ndarray, Jw: np.ndarray, ew: np.ndarray,
                    lam2: float, null: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Re-solve one arm's step without the joints that sit on a limit and are pushed outward."""
        blocked = ((q_arm <= lo) & (dq < 0.0)) | ((q_arm >= hi) & (dq > 0.0))
        if not blocked.any():
            return dq
        self.limit_passes += 1  # (added: how often the test cases take this path)
        free = ~blocked
        out = np.zeros(JOINTS_PER_ARM)
        if not free.any():
            return out
        Jf = Jw[:, free]
        pinv = _solve(Jf @ Jf.T + lam2 * self._eye6, Jf).T
        nf = null[free]
        out[free] = pinv @ ew + nf - pinv @ (Jf @ nf)
        return out

    def _errors(self, x_t: np.ndarray, R_t: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> np.ndarray:
        ew = np.empty((2, 6))
        ew[:, :3] = x_t - pos
        R_err = R_t @ rot.transpose(0, 2, 1)  # both arms in one call (the same products as one per arm)
        ew[0, 3:] = pin.log3(R_err[0])
        ew[1, 3:] = pin.log3(R_err[1])
        return ew * self.w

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
        q_best = q
        ew_best, rot_best = self._zeros26, self._eye3x2  # the best iterate's weighted errors and orientations
        cost_best = self._inf2
        scale = self._ones2
        scaled = False  # some arm's step length was halved (scale != 1)
        step = self._zeros27
        for it in range(self.iterations):
            pos, rot, jac = self.model.jacobians(q.ravel())
            ew = self._errors(x_target, R_target, pos, rot)
            cost = _sum(ew * ew, axis=1)
            worse = self._no2 if it == 0 else cost > cost_best  # nothing is worse than the first (inf) cost
            any_worse = it > 0 and bool(_any(worse))
            if any_worse:  # rare: an arm's last step made things worse: undo it, retry at half length
                self.worse_steps += 1  # (added: how often the test cases take this path)
                better = ~worse
                q_best = np.where(better[:, None], q, q_best)
                ew_best, rot_best = np.where(better[:, None], ew, ew_best), np.where(better[:, None, None], rot, rot_best)
                cost_best = np.where(better, cost, cost_best)
                scale = np.where(worse, 0.5 * scale, scale)
                scaled = True
            else:
                q_best, cost_best, ew_best, rot_best = q, cost, ew, rot
            Jw = jac * self._w_col
            lam2 = self.lam2 + cost_best
            A = Jw @ Jw.transpose(0, 2, 1) + lam2[:, None, None] * self._eye6
            pinv = _solve(A, Jw).transpose(0, 2, 1)  # damped pseudo-inverses, (2, 7, 6)
            null = self.posture_gain * (rest - q)
            # Task step plus the posture pull projected into the (damped) null space of the task.
            r = ew - (Jw @ null[:, :, None])[:, :, 0]
            dq = (pinv @ r[:, :, None])[:, :, 0] + null
            at_limit = (q <= lo) | (q >= hi)
            if any_worse or _any(at_limit, axis=None):
                for arm in (0, 1):
                    if worse[arm]:
                        dq[arm] = step[arm] * 0.5
                    elif at_limit[arm].any():
                        dq[arm] = self._limit_pass(q[arm], lo=lo[arm], hi=hi[arm], Jw=Jw[arm], ew=ew[arm],
                                                   lam2=float(lam2[arm]), null=null[arm], dq=dq[arm])
                dq = np.where(worse[:, None], dq, dq * scale[:, None])
                q = np.where(worse[:, None], q_best, q)
            elif scaled and (scale[0] != 1.0 or scale[1] != 1.0):
                dq *= scale[:, None]
            abs_dq = np.abs(dq)
            if _max(abs_dq, axis=None) > _MAX_STEP:
                dq *= np.minimum(1.0, _MAX_STEP / _max(abs_dq, axis=1))[:, None]
            step = dq
            q = np.minimum(np.maximum(q + dq, lo), hi)
        return self._best(q, (q_best, ew_best, rot_best, cost_best), x_target, R_target)

    def _best(self, q: np.ndarray, best: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], x_target: np.ndarray,
              R_target: np.ndarray) -> IkResult:
        """Keep the best iterate of each arm (the last step may not have helped); its residuals.

        ``best`` is (q, weighted errors, orientations, cost) of the best iterate so far. An arm's pose
        depends on its own 7 joints only, so the best iterate's errors of an arm are what FK at the
        mixed configuration would give again for it (no second FK)."""
        q_best, ew_best, rot_best, cost_best = best
        pos, rot = self.model.fk(q.ravel())
        ew = self._errors(x_target, R_target, pos, rot)
        e2 = ew * ew
        worse = _sum(e2, axis=1) > cost_best
        if worse[0] or worse[1]:
            q = np.where(worse[:, None], q_best, q)
            ew, rot = np.where(worse[:, None], ew_best, ew), np.where(worse[:, None, None], rot_best, rot)
            e2 = ew * ew
        q_out = q.ravel()
        pos_res = np.sqrt(_sum(e2[:, :3], axis=1))
        rot_res = np.array([np.linalg.norm(pin.log3(R_target[a] @ rot[a].T)) for a in (0, 1)]) \
            if self.w[3] == 0.0 else np.sqrt(_sum(e2[:, 3:], axis=1)) / self.w[3]
        ok = math.isfinite(float(_sum(q_out))) and math.isfinite(float(_sum(pos_res)))
        return IkResult(q=q_out, pos_residual=pos_res, rot_residual=rot_res, ok=ok)


def numpy_hand_forces(tau_ext: np.ndarray, jac: np.ndarray, band: np.ndarray | float, damping: float,
                      iterations: int) -> np.ndarray:
    """WrenchEstimator.hand_forces as numpy computed it (the dead-banded DLS, both arms)."""
    J = jac[:, :3, :]  # (2, 3, 7)
    Jt = J.transpose(0, 2, 1)
    G = _solve(J @ Jt + damping * np.eye(3), J)  # (2, 3, 7): F = G (τ − f)
    rr = tau_ext.reshape(2, JOINTS_PER_ARM, 1)
    b = np.broadcast_to(np.asarray(band, dtype=np.float64), (NUM_ARM_JOINTS,)).reshape(2, JOINTS_PER_ARM, 1)
    if not np.any(b > 0.0):
        return (G @ rr)[..., 0]
    # f given F is clip(τ − Jᵀ G (τ − f)) = clip(c + P f) with P = Jᵀ G, c = τ − P τ. A fixed number of
    # iterations, in place (an iterate that repeats exactly would repeat ever after, so no early-exit
    # test is needed for the same result; the test cost as much as the iteration).
    P = Jt @ G  # (2, 7, 7)
    c = rr - P @ rr
    nb = -b
    f = np.zeros_like(rr)
    t = np.empty_like(rr)
    for _ in range(iterations):
        np.matmul(P, f, out=t)
        np.add(c, t, out=t)
        np.maximum(t, nb, out=t)
        np.minimum(t, b, out=f)
    return (G @ (rr - f))[..., 0]


def numpy_observer_update(p: np.ndarray, prev: tuple[np.ndarray, np.ndarray, np.ndarray], tau_est: np.ndarray,
                          dq: np.ndarray, jac: np.ndarray, *, dt: float, k_o: float,
                          friction_nm: float, friction_v_s: float, band_nm: float, band_stick: float, damping: float,
                          iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """WrenchEstimator.update's arithmetic as numpy computed it: (integral, r, tau_ext, F); ``prev`` is
    the observer state (integral, beta, r) after the previous measurement."""
    integral_prev, beta_prev, r_prev = prev
    integral = integral_prev + (tau_est + beta_prev + r_prev) * dt
    r = k_o * (p - integral)
    slide = np.tanh(dq / friction_v_s)
    tau_ext = r + friction_nm * slide if friction_nm > 0.0 else r
    band = band_nm + band_stick * friction_nm * (1.0 - np.abs(slide))
    return integral, r, tau_ext, numpy_hand_forces(tau_ext, jac, band, damping, iterations)
