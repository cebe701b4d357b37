"""Translate a :class:`~retrieval.result.RetrievalResult` into the ``gain_set_t`` contract message."""

from __future__ import annotations

from lcm_types import arm_gains_t, gain_set_t
from retrieval.result import RetrievalResult

__all__ = ["to_gain_set"]


def to_gain_set(result: RetrievalResult, *, seq: int, label_seq: int, utime: int) -> gain_set_t:
    """Build the message the process publishes on GAIN_SET.

    Args:
        result: the retrieval result.
        seq: gain-set sequence id (strictly increasing per publisher).
        label_seq: seq of the ``task_label_t`` answered; -1 when queried by hand.
        utime: [us] publication time.

    Returns:
        The message. Out-of-distribution / unknown results give ``task_id = ""``,
        ``trajectory = ""``, ``out_of_distribution`` and ``is_default`` true and the default gains for
        both arms; an arm that holds nothing has ``gripper_id = ""``, ``gripper_score = -1`` and
        ``gripper_effort_max_nm = 0`` (controller default); an arm whose object is below the
        stage-2 floor has ``gripper_below_floor`` true (and no entry). An interpolated result has
        ``interpolated`` true with its ``source_ids`` / ``source_weights`` (``out_of_distribution``
        stays true); ``k_range`` / ``d_range`` always carry the database's span.
    """
    msg = gain_set_t()
    msg.utime = int(utime)
    msg.seq = int(seq)
    msg.label_seq = int(label_seq)
    msg.query = result.query
    msg.task_id = result.task_id or ""
    msg.scenario_id = result.scenario_id
    msg.trajectory = result.trajectory
    msg.task_score = float(result.task_score)
    msg.out_of_distribution = bool(result.out_of_distribution)
    msg.is_default = bool(result.is_default)
    msg.database_version = result.database_version
    msg.interpolated = bool(result.interpolated)
    msg.source_ids = [t for t, _ in result.sources]
    msg.source_weights = [float(w) for _, w in result.sources]
    msg.num_sources = len(msg.source_ids)
    msg.k_range = [float(v) for v in result.k_range]
    msg.d_range = [float(v) for v in result.d_range]
    msg.arms = []
    for arm in result.arms:
        g = arm_gains_t()
        g.arm = int(arm.arm)
        g.K = [float(v) for v in arm.K]
        g.D = [float(v) for v in arm.D]
        g.gripper_id = arm.gripper.gripper_id or ""
        g.gripper_score = -1.0 if arm.gripper.score is None else float(arm.gripper.score)
        g.gripper_open_rad = float(arm.gripper.open_rad)
        g.gripper_close_rad = float(arm.gripper.close_rad)
        g.gripper_effort_max_nm = float(arm.gripper.effort_max_nm)
        g.gripper_below_floor = bool(arm.gripper.below_floor)
        g.F_max_N = float(arm.F_max_N)
        g.K_rot = [float(v) for v in arm.K_rot] if arm.K_rot is not None else [0.0, 0.0, 0.0]
        g.D_rot = [float(v) for v in arm.D_rot] if arm.D_rot is not None else [0.0, 0.0, 0.0]
        msg.arms.append(g)
    msg.num_arms = len(msg.arms)
    return msg
