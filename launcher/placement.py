"""The placement sweep: every task scene at each seed through the whole chain, objects where the seed puts them.

One row is one ``(scene, seed)``, in process (:func:`run_row`): the sim bridge's first frame (colour
and aligned depth, at t = 0) → the question tree and the backend's object positions
(:mod:`perception.localise`) → two-stage retrieval → a gain set → the controller, started with a
START that carries those positions, in lockstep with MuJoCo → the task's success rule. A row
records the label, the retrieved task, the localisation error of every object (its estimate against
the ground-truth footprint centre, horizontally) and the outcome with its reason.

:func:`run_sweep` runs the rows on Ray (local by default, a cluster with ``address``) with a progress
bar; :func:`summarise` gives the success rate with its Wilson 95 % interval, per task, the
localisation error's median and p95, and how many rows got a wrong task or ``"unknown"``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

__all__ = ["PlacementRow", "first_frame", "run_row", "run_sweep", "summarise", "to_json_doc", "wilson_interval", "write_report"]


@dataclass
class PlacementRow:
    """One scene and seed of the sweep (JSON-ready through :func:`dataclasses.asdict`)."""

    task: str
    seed: int
    backend: str
    label: str = ""
    task_id_retrieved: str = ""
    success: bool = False
    reason: str = ""
    localisation_error_cm: dict[str, float] = field(default_factory=dict)
    localisation_reason: str = ""
    positions: dict[str, list[float]] = field(default_factory=dict)
    wall_s: float = 0.0

    @property
    def wrong_task(self) -> bool:
        """A task other than the scene's was retrieved (worse than "unknown")."""
        return bool(self.task_id_retrieved) and self.task_id_retrieved != self.task

    @property
    def unknown(self) -> bool:
        """No task was retrieved (the label was "unknown" or out of distribution)."""
        return not self.task_id_retrieved


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % for ``z`` 1.96); (0, 1) for n = 0."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@functools.cache
def _backend(spec: str) -> Any:
    """One backend per worker process and spec: the model loads once."""
    from perception.backends import make_backend

    return make_backend(spec, threads=1)


@functools.cache
def _retriever() -> Any:
    """One retriever per worker process (the embedding model loads once)."""
    from retrieval.loader import RetrieverConfig, load_retriever

    return load_retriever(RetrieverConfig())[0]


def first_frame(sim: Any, scene: str, seed: int) -> tuple[Any, Any]:
    """The sim bridge's first frame of ``sim`` (its state now): the 640 x 480 colour image (PIL) and the
    camera with its aligned depth (:class:`perception.localise.CameraView`)."""
    from PIL import Image

    from perception.localise import CameraView
    from sim_bridge.camera import HeadCamera

    cam = HeadCamera(sim.model, 640, 480)
    try:
        return (Image.fromarray(cam.render(sim.data)),
                CameraView.from_depth_message(cam.depth_message(sim.data, scene, seed, 0)))
    finally:
        cam.close()


def run_row(scene: str, seed: int, backend_spec: str) -> PlacementRow:
    """One row of the sweep, in this process (see the module docstring)."""
    import os
    import time

    os.environ.setdefault("MUJOCO_GL", "egl")

    from launcher.sim_episode import run_task_episode
    from perception.backends.base import Observation
    from perception.infer import infer_task
    from perception.tree import load_question_tree
    from retrieval.gain_set import to_gain_set
    from runtime.scene_description import SceneDescription
    from sim_bridge.sim import G1Sim

    t0 = time.perf_counter()
    backend = _backend(backend_spec)
    row = PlacementRow(scene, int(seed), backend.name)
    sim = G1Sim(scene, seed)
    image, view = first_frame(sim, scene, seed)
    truth = SceneDescription.from_json(sim.truth.message().scene_description)
    result = infer_task(load_question_tree(), backend, Observation(image, truth if backend.is_oracle else None,
                                                                     camera=view))
    row.label, row.localisation_reason = result.label, result.localisation_reason
    retrieved = _retriever().query(result.label)
    gs = to_gain_set(retrieved, seq=1, label_seq=1, utime=1000)
    row.task_id_retrieved = "" if retrieved.is_default else (retrieved.task_id or "")
    _errors(row, result.objects, truth)
    if row.task_id_retrieved != scene:
        row.reason = f"retrieved {row.task_id_retrieved or 'no task'!r} from label {result.label!r}"
    else:
        rec = run_task_episode(scene, seed, gs, objects=[o.to_message() for o in result.objects])
        row.success, row.reason = bool(rec.ran and rec.outcome.success), rec.outcome.reason
    row.wall_s = time.perf_counter() - t0
    return row


def _errors(row: PlacementRow, estimates: Sequence[Any], truth: Any) -> None:
    """Each estimate's horizontal error against the ground-truth footprint of the object it names."""
    from perception.localise import oracle_pick
    from perception.tree import Locate

    for est in estimates:
        arm = "left" if est.arm == 0 else "right"
        row.positions[arm] = [round(float(v), 4) for v in est.position]
        side = ""
        if sum(1 for o in truth.objects if o.kind == est.object and o.held_by is None) > 1:
            side = arm
        obj = oracle_pick(Locate(est.arm, est.object, side), truth)
        if obj is not None:
            err = math.hypot(est.position[0] - obj.position[0], est.position[1] - obj.position[1])
            row.localisation_error_cm[arm] = round(100.0 * err, 3)


def run_sweep(scenes: Sequence[str], seeds: Sequence[int], backend_spec: str, *, address: str | None = None,
              num_cpus: int = 2, progress: bool = True) -> list[PlacementRow]:
    """Every (scene, seed) row on Ray (local with ``num_cpus`` workers, or the cluster at ``address``)."""
    from launcher.ray_jobs import run_jobs

    rows = run_jobs(run_row, [(s, k, backend_spec) for s in scenes for k in seeds], address=address, num_cpus=num_cpus,
                    progress=progress, desc="placement sweep", unit="row",
                    postfix=lambda r: f"{r.task} {r.seed} {'ok' if r.success else 'FAIL'}")
    order = {s: i for i, s in enumerate(scenes)}
    return sorted(rows, key=lambda r: (order[r.task], r.seed))


def summarise(rows: Sequence[PlacementRow]) -> dict[str, Any]:
    """``success_rate``, its Wilson 95 % interval, per task, localisation error median / p95 [cm],
    ``wrong_task`` and ``unknown`` counts."""
    n, ok = len(rows), sum(r.success for r in rows)
    errors = [e for r in rows for e in r.localisation_error_cm.values()]
    per_task: dict[str, dict[str, Any]] = {}
    for r in rows:
        t = per_task.setdefault(r.task, {"success": 0, "total": 0})
        t["success"] += int(r.success)
        t["total"] += 1
    for t in per_task.values():
        t["success_rate"] = t["success"] / t["total"]
    lo, hi = wilson_interval(ok, n)
    return {
        "rows": n, "success": ok, "success_rate": ok / n if n else float("nan"), "success_rate_wilson95": [lo, hi],
        "per_task": per_task,
        "localisation_error_cm_median": float(np.median(errors)) if errors else float("nan"),
        "localisation_error_cm_p95": float(np.percentile(errors, 95)) if errors else float("nan"),
        "localised_objects": len(errors),
        "wrong_task": sum(r.wrong_task for r in rows), "unknown": sum(r.unknown for r in rows),
    }


def to_json_doc(rows: Sequence[PlacementRow], *, backend: str, seeds: str) -> dict[str, Any]:
    """The sweep's JSON object: ``rows`` and ``summary`` (NaN as null)."""
    def clean(v: Any) -> Any:
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [clean(x) for x in v]
        return v

    return clean({"backend": backend, "seeds": seeds, "rows": [asdict(r) for r in rows], "summary": summarise(rows)})


def write_report(out: Any, doc: dict[str, Any]) -> list[str]:
    """``placement.json``, ``placement.md`` and ``placement.png`` (success per task, localisation error
    histogram) under ``out``; returns the files written."""
    import json
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "placement.json").write_text(json.dumps(doc, indent=1) + "\n")
    s = doc["summary"]
    lo, hi = s["success_rate_wilson95"]

    def cm(v: Any) -> str:
        return "-" if v is None else f"{v:.2f}"

    lines = [f"# Placement sweep ({doc['backend']}, seeds {doc['seeds']})", "",
             "Every task scene at each seed, objects where the seed places them, through the whole chain in process "
             "(first frame → label + object positions → retrieval → controller → MuJoCo); generated by "
             f"`{doc.get('command', 'python -m launcher.evaluate')}` (`launcher/placement.py`).", "",
             f"- success: {s['success']}/{s['rows']} rows ({100 * s['success_rate']:.1f} %, Wilson 95 % "
             f"{100 * lo:.1f}–{100 * hi:.1f} %)",
             f"- localisation error (horizontal, {s['localised_objects']} objects): median "
             f"{cm(s['localisation_error_cm_median'])} cm, p95 {cm(s['localisation_error_cm_p95'])} cm",
             f"- wrong task: {s['wrong_task']}, unknown: {s['unknown']}", "",
             "| task | success | rows |", "|---|---|---|"]
    lines += [f"| {t} | {v['success']} | {v['total']} |" for t, v in s["per_task"].items()]
    fails = [r for r in doc["rows"] if not r["success"]]
    if fails:
        lines += ["", "Failures:", ""]
        lines += [f"- {r['task']} seed {r['seed']}: {r['reason']} (localisation error {r['localisation_error_cm']} cm"
                  f"{'; ' + r['localisation_reason'] if r['localisation_reason'] else ''})" for r in fails]
    (out / "placement.md").write_text("\n".join(lines) + "\n")
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.6))
    tasks = list(s["per_task"])
    a.bar(range(len(tasks)), [s["per_task"][t]["success_rate"] for t in tasks], color="tab:green")
    a.set_xticks(range(len(tasks)), tasks, rotation=40, ha="right", fontsize=8)
    a.set_ylim(0, 1.05)
    a.set_ylabel("success rate")
    a.set_title(f"placement sweep ({doc['backend']})", fontsize=9)
    errors = [e for r in doc["rows"] for e in r["localisation_error_cm"].values() if e is not None]
    b.hist(errors or [0.0], bins=30, color="tab:blue")
    b.set_xlabel("localisation error [cm] (horizontal)")
    b.set_ylabel("objects")
    fig.tight_layout()
    fig.savefig(out / "placement.png", dpi=110)
    plt.close(fig)
    return [str(out / n) for n in ("placement.json", "placement.md", "placement.png")]
