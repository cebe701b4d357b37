"""``python -m launcher.tune --task T --trials N [--address ADDR] [--json]``: sim-validated gains on Ray.

The paper's "several settings per task" (its database entries were hand-tuned by trying settings
on the robot), automated in the simulator: trials of task ``T`` over a grid of K/D scales (and,
for grasps, gripper close angle and effort; :mod:`launcher.tune_space`) across seeds, each trial
one in-process episode (:func:`launcher.sim_episode.run_task_episode`: the real controller and
the MuJoCo simulator stepped in lockstep), scored by success, peak contact force, max |e_z| and
time. The trials run as Ray tasks: a local Ray on this machine by default (``--num-cpus`` workers,
no dashboard), ``--address`` for an existing cluster (every node needs this repository installed,
``make setup``). Progress is shown on stderr while trials finish.

The best setting that succeeded on every seed becomes a **candidate** (JSON, ``--out``; default
``build/tune/<task>-<utc>.json``) with its evidence: every trial, the seeds, the sampler seed, the
code version, the database it started from, marked ``sim_validated``. Nothing changes the
database until ``python -m retrieval db accept CANDIDATE``.

Exit codes: 0 a candidate was written; 1 no setting succeeded on every seed (no candidate);
2 a usage or set-up error.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any, Final

from launcher.tune_space import Setting, TrialResult, best_setting, settings, trial_score
from lcm_types.tasks import TrajectoryName
from runtime.cli_args import positive_int

__all__ = ["CANDIDATE_SCHEMA", "build_candidate", "code_version", "entry_sha256", "main", "run_trial", "tune"]

CANDIDATE_SCHEMA: Final = "hvlm.tune_candidate"
ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT_DIR = ROOT / "build" / "tune"


def code_version() -> str:
    """``git describe --always --dirty`` of the repository (``"unknown"`` outside git)."""
    try:
        out = subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, check=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def entry_sha256(raw_entry: dict[str, Any]) -> str:
    """SHA-256 of an impedance entry's canonical JSON without its ``validation`` history."""
    doc = {k: v for k, v in raw_entry.items() if k != "validation"}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def run_trial(task: str, seed: int, setting_index: int, setting: Setting) -> TrialResult:
    """One trial: the episode of ``task`` on ``seed`` with the database gains scaled by ``setting``."""
    from g1_description import GRIPPER_Q_MAX
    from launcher.sim_episode import run_task_episode
    from rt_controller.config import ControllerConfig
    from rt_controller.trajectories import TRAJECTORIES

    cfg = ControllerConfig()
    (k_lo, k_hi), (d_lo, d_hi) = cfg.k_bounds, cfg.d_bounds

    def adjust(gs: Any) -> None:
        for a in gs.arms:
            a.K = [min(k_hi, max(k_lo, float(v) * setting.k_scale)) for v in a.K]
            a.D = [min(d_hi, max(d_lo, float(v) * setting.d_scale)) for v in a.D]
            if a.gripper_id:
                a.gripper_close_rad = min(GRIPPER_Q_MAX - 1e-3, float(a.gripper_close_rad) + setting.close_delta_rad)
                a.gripper_effort_max_nm = float(a.gripper_effort_max_nm) * setting.effort_scale

    rec = run_task_episode(task, seed, cfg=cfg, adjust=adjust)
    names = {0: "left", 1: "right"}
    gains = {names[a.arm]: {"K": [float(v) for v in a.K], "D": [float(v) for v in a.D]} for a in rec.gain_set.arms}
    gripper = {names[a.arm]: {"id": a.gripper_id, "close_rad": float(a.gripper_close_rad),
                              "effort_max_nm": float(a.gripper_effort_max_nm)} for a in rec.gain_set.arms if a.gripper_id}
    moving = [names[a.arm] for a in rec.gain_set.arms]
    peak = max((rec.peak_hand_force_n.get(n, 0.0) for n in moving), default=0.0)
    e_z = max((rec.max_abs_e_z_m.get(n, float("nan")) for n in moving), default=float("nan"))
    time_s = len(rec.samples) * cfg.dt_nominal
    t_ref = TRAJECTORIES[rec.gain_set.trajectory].duration(cfg.trajectory_time_scale)
    success = bool(rec.ran and rec.outcome.success)
    return TrialResult(setting_index=setting_index, seed=seed, gains=gains, gripper=gripper, success=success,
                       success_reason=rec.outcome.reason, peak_contact_force_n=float(peak), max_abs_e_z_m=float(e_z),
                       time_s=time_s, score=trial_score(success, peak, e_z, time_s, t_ref), wall_s=rec.wall_s)


def _ray_trials(task: str, plan: list[tuple[int, Setting, int]], *, address: str | None, num_cpus: int,
                progress: bool) -> list[TrialResult]:
    from launcher.ray_jobs import run_jobs

    results = run_jobs(run_trial, [(task, seed, index, setting) for index, setting, seed in plan], address=address,
                       num_cpus=num_cpus, progress=progress, desc=f"tune {task}", unit="trial",
                       postfix=lambda r: f"last: setting {r.setting_index} seed {r.seed} "
                                         f"{'ok' if r.success else 'FAIL'} score {r.score:.3f}")
    return sorted(results, key=lambda r: (r.setting_index, r.seed))


def build_candidate(task: str, results: Sequence[TrialResult], plan_settings: Sequence[Setting], seeds: Sequence[int],
                    *, sampler_seed: int, raw_entry: dict[str, Any], impedance_sha256: str,
                    version: str) -> dict[str, Any] | None:
    """The candidate document for the best setting, or ``None`` when no setting succeeded on every seed."""
    best = best_setting(results)
    if best is None:
        return None
    index, mean = best
    first = next(r for r in results if r.setting_index == index)
    return {
        "schema": CANDIDATE_SCHEMA,
        "schema_version": 1,
        "task": task,
        "engine": "ray",
        "sim_validated": True,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "code_version": version,
        "base": {"impedance_sha256": impedance_sha256, "entry_sha256": entry_sha256(raw_entry)},
        "seeds": list(seeds),
        "sampler_seed": sampler_seed,
        "score_rule": "success - 0.3 min(1, F/60 N) - 0.3 min(1, max|e_z|/0.035 m) - 0.1 min(1, t/t_ref); mean over seeds",
        "best": {"setting_index": index, "setting": asdict(plan_settings[index]), "mean_score": mean,
                 "arms": first.gains, "gripper": first.gripper,
                 "n_seeds_succeeded": sum(1 for r in results if r.setting_index == index and r.success)},
        "trials": [r.to_json() for r in results],
    }


def tune(task: str, n_trials: int, *, seeds: Sequence[int] = (0, 1), sampler_seed: int = 0, address: str | None = None,
         num_cpus: int = 2, out: Path | None = None, progress: bool = True) -> dict[str, Any]:
    """Run the sweep and write the candidate; returns the ``--json`` report.

    Raises:
        ValueError: unknown task, fewer trials than seeds, or no CPU for the local Ray's workers.
    """
    from retrieval.database import DEFAULT_IMPEDANCE_DB, load_impedance_db
    from sim_bridge.scenes import scene_names

    t0 = time.perf_counter()
    if task not in scene_names():
        raise ValueError(f"unknown task {task!r}; tasks with a scene: {sorted(scene_names())}")
    if address is None and num_cpus < 1:
        raise ValueError(f"num_cpus {num_cpus}: a local Ray needs at least one CPU to run a trial")
    if n_trials < len(seeds):
        raise ValueError(f"--trials {n_trials} < number of seeds {len(seeds)}: every setting runs on every seed")
    db = load_impedance_db()
    raw_entry = next(e for e in json.loads(DEFAULT_IMPEDANCE_DB.read_text())["entries"] if e["id"] == task)
    grasp = db.by_id(task).trajectory == TrajectoryName.GRASP_LIFT
    plan_settings = settings(n_trials // len(seeds), grasp=grasp, sampler_seed=sampler_seed)
    plan = [(i, s, seed) for i, s in enumerate(plan_settings) for seed in seeds]
    results = _ray_trials(task, plan, address=address, num_cpus=num_cpus, progress=progress)
    candidate = build_candidate(task, results, plan_settings, seeds, sampler_seed=sampler_seed, raw_entry=raw_entry,
                                impedance_sha256=db.content_sha256, version=code_version())
    path: Path | None = None
    if candidate is not None:
        path = out or DEFAULT_OUT_DIR / f"{task}-{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(candidate, indent=1) + "\n", encoding="utf-8")
    return {
        "engine": "ray",
        "task": task,
        "address": address or "local",
        "seeds": list(seeds),
        "trials": [r.to_json() for r in results],
        "best": None if candidate is None else candidate["best"],
        "candidate_path": None if path is None else str(path),
        "wall_s": time.perf_counter() - t0,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.tune", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", required=True, help="task id (= scene), e.g. apply_pressure")
    parser.add_argument("--trials", type=positive_int, required=True, help="episodes in all (settings x seeds)")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="scene variation seeds (default 0 1)")
    parser.add_argument("--sampler-seed", type=int, default=0, help="order of the grid points after the baseline")
    parser.add_argument("--address", default=None, help="existing Ray cluster (default: start a local Ray)")
    parser.add_argument("--num-cpus", type=positive_int, default=2, help="workers of the local Ray (default 2)")
    parser.add_argument("--out", type=Path, default=None, help="candidate file (default build/tune/<task>-<utc>.json)")
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object on stdout")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        rep = tune(args.task, args.trials, seeds=args.seeds, sampler_seed=args.sampler_seed, address=args.address,
                   num_cpus=args.num_cpus, out=args.out, progress=not args.no_progress)
    except ValueError as exc:
        print(f"tune: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(rep))
    else:
        for t in rep["trials"]:
            print(f"setting {t['setting_index']} seed {t['seed']}: {'ok  ' if t['success'] else 'FAIL'} score "
                  f"{t['score']:.3f}  peak {t['peak_contact_force_n']:.1f} N  max|e_z| {t['max_abs_e_z_m'] * 100:.2f} cm  "
                  f"gains {t['gains']}")
        best = rep["best"]
        print(f"best: {best and best['arms']} (setting {best and best['setting']}, mean score "
              f"{best and round(best['mean_score'], 3)}); candidate {rep['candidate_path']}; {rep['wall_s']:.1f} s")
    return 0 if rep["candidate_path"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
