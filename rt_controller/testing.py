"""Message builders for tests, benchmarks and bring-up scripts (valid by default, easy to break)."""

from __future__ import annotations

from collections.abc import Sequence

from lcm_types import arm_gains_t, gain_set_t, object_estimate_t, task_command_t
from lcm_types.joints import Arm

__all__ = ["arm_gains", "gain_set", "interpolated_gain_set", "object_estimate", "task_command"]


def arm_gains(arm: Arm | int = Arm.RIGHT, K: Sequence[float] = (3.0, 3.0, 3.0), D: Sequence[float] = (2.0, 2.0, 2.0),
              *, gripper_open: float = 0.1, gripper_close: float = 0.9, gripper_id: str = "",
              gripper_effort: float = 0.0, gripper_below_floor: bool = False, F_max_N: float = 0.0) -> arm_gains_t:
    """One arm entry of a gain set."""
    a = arm_gains_t()
    a.arm = int(arm)
    a.K, a.D = list(K), list(D)
    a.gripper_id, a.gripper_score = gripper_id, -1.0
    a.gripper_open_rad, a.gripper_close_rad = gripper_open, gripper_close
    a.gripper_effort_max_nm = gripper_effort
    a.gripper_below_floor = gripper_below_floor
    a.F_max_N = F_max_N
    return a


def gain_set(seq: int, arms: Sequence[arm_gains_t] | None = None, *, trajectory: str = "follow_surface",
             utime: int | None = None, out_of_distribution: bool = False, is_default: bool = False) -> gain_set_t:
    """A gain-set proposal (``utime`` defaults to 1000 + seq so it increases with seq)."""
    m = gain_set_t()
    m.utime = 1000 + seq if utime is None else utime
    m.seq, m.label_seq = seq, -1
    m.query, m.task_id, m.scenario_id, m.trajectory = trajectory, trajectory, f"{trajectory}/test", trajectory
    m.task_score = 0.9
    m.out_of_distribution, m.is_default = out_of_distribution, is_default
    m.database_version = "test"
    m.arms = list(arms) if arms is not None else [arm_gains()]
    m.num_arms = len(m.arms)
    return m


def interpolated_gain_set(seq: int, arms: Sequence[arm_gains_t] | None = None, *,
                          sources: Sequence[tuple[str, float]] = (("follow_surface", 0.6), ("tool_poke", 0.4)),
                          k_range: tuple[float, float] = (2.0, 6.0), d_range: tuple[float, float] = (1.0, 3.0),
                          utime: int | None = None) -> gain_set_t:
    """A gain set as retrieval publishes a blend for an unseen task (``out_of_distribution`` true,
    ``interpolated`` true, no task / trajectory, grippers open with no entry)."""
    m = gain_set(seq, arms if arms is not None else [arm_gains(Arm.RIGHT, (2.4, 2.4, 2.4), (1.8, 1.8, 1.8),
                                                               gripper_open=0.0, gripper_close=0.0,
                                                               gripper_below_floor=True)],
                 trajectory="", utime=utime, out_of_distribution=True)
    m.query, m.task_id, m.scenario_id = "an unseen task", "", ""
    m.interpolated = True
    m.source_ids = [t for t, _ in sources]
    m.source_weights = [float(w) for _, w in sources]
    m.num_sources = len(m.source_ids)
    m.k_range, m.d_range = list(k_range), list(d_range)
    return m


def task_command(seq: int, trajectory: str = "follow_surface", *, start: bool = True,
                 gain_set_seq: int = -1, objects: Sequence[object_estimate_t] = ()) -> task_command_t:
    """A START (or STOP) task command, with the object estimates the task is laid out from."""
    m = task_command_t()
    m.utime, m.seq = 1000 + seq, seq
    m.command = task_command_t.COMMAND_START if start else task_command_t.COMMAND_STOP
    m.trajectory, m.gain_set_seq = trajectory, gain_set_seq
    m.objects = list(objects)
    m.num_objects = len(m.objects)
    return m


def object_estimate(arm: int, position: Sequence[float], *, uncertainty: float = 0.005, obj: str = "",
                    role: str = "target") -> object_estimate_t:
    """An object estimate as perception publishes it (no pixel, full confidence, method "test")."""
    m = object_estimate_t()
    m.arm, m.role, m.object = int(arm), role, obj
    m.position = [float(v) for v in position]
    m.top_height = float("nan")
    m.pixel = [-1.0, -1.0]
    m.confidence, m.uncertainty, m.method, m.is_oracle = 1.0, float(uncertainty), "test", False
    return m
