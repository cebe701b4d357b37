"""Re-export of :mod:`launcher.sim_episode` (the in-process episode moved there for ``launcher.tune``)."""

from __future__ import annotations

from launcher.sim_episode import EpisodeRecord, TickRecord, database_gain_set, run_task_episode

__all__ = ["EpisodeRecord", "TickRecord", "database_gain_set", "run_task_episode"]
