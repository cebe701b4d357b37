"""``make eval``: the paper's evaluation reproduced in simulation.

1. **Table 1** (per task scene and arm): the full pipeline as separate processes in lockstep
   (:func:`launcher.demo.demo_stack`: sim -> perception -> retrieval -> controller), one episode per
   scene and seed; K_z, D_z, mean / max |e_z|, max |F_virt,z|, plus what only simulation measures:
   the peak real contact force on the hand, the correlation of |F_virt| with it, and success
   (:mod:`launcher.success`).
2. **Retrieval accuracy** over seeded image variations of every task: the head-camera image of
   each (scene, seed) is rendered, the question tree runs on it with the chosen perception backend,
   the label goes through the two retrieval stages, and the result is correct when the task entry
   and every arm's gripper entry are the scene's (the paper's criterion). The ``ood_*`` scenes (no
   task) are checked too: right when retrieval publishes its flagged default. The backend is named
   in the output. With the default ``simcnn`` the labels come from the image (seeds 0..N-1, which
   its training never used: it trains on seeds >= 1000); with the scene oracle the figure measures
   the tree + retrieval, *not* perception.
3. Plots: the Fig. 4 analogue (desired vs measured x, y, z over time, surface following) and the
   Fig. 3 analogue (correct / incorrect per task).

Writes ``results/eval.json`` (``table1``: rows; ``retrieval``: accuracy), ``results/eval.md``,
``results/*.png`` and, unless ``--no-recordings``, one Rerun recording per task of its seed-0
episode, ``results/<task>_seed0.rrd`` (recorded live by :mod:`launcher.record`; git-ignored, open
with ``.venv/bin/rerun results/<task>_seed0.rrd``). Exit code 1 if any episode failed, or any
retrieval was wrong with the scene oracle, or (a backend that reads the image) fewer than 95 % of
the task-scene images or of the ``ood_*`` images were right.
"""

from __future__ import annotations

import argparse
import functools
import io
import itertools
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from launcher.demo import demo_stack
from launcher.supervisor import run_stack
from lcm_types.joints import Arm
from lcm_types.tasks import TaskId
from perception.simcnn.seeds import parse_seed_range
from runtime.cli_args import non_negative_int, positive_int
from runtime.scene_description import SceneDescription

__all__ = ["MIN_PIPELINE_ACCURACY", "PAPER_TABLE1", "expected_grippers", "retrieval_passes", "run_retrieval_eval", "run_table1",
           "write_report"]

# Paper Table 1 (the catalogue tasks it reports; optional per task): (task id, arm) -> (K_z, D_z,
# mean |e_z| [m], max |e_z| [m], max |F_virt,z| [arb.]).
PAPER_TABLE1: dict[tuple[str, str], tuple[float, float, float, float, float]] = {
    (TaskId.FOLLOW_SURFACE, "right"): (3.0, 2.0, 0.016, 0.024, 0.103),
    (TaskId.APPLY_PRESSURE, "right"): (5.0, 3.0, 0.017, 0.035, 0.334),
    (TaskId.DUAL_PLACEMENT, "right"): (2.0, 1.0, 0.013, 0.034, 0.089),
    (TaskId.DUAL_PLACEMENT, "left"): (6.0, 1.5, 0.009, 0.013, 0.176),
    (TaskId.TOOL_POKE, "right"): (2.0, 1.5, 0.006, 0.016, 0.183),
    (TaskId.GRASP_RIGID, "right"): (4.0, 1.5, 0.013, 0.022, 0.153),
}
PAPER_MAX_E_Z_M = 0.035
MIN_PIPELINE_ACCURACY = 0.95  # a learned backend passes the retrieval part at >= 95 % right


def expected_grippers(scene_description: str) -> dict[str, str | None]:
    """The gripper entry per arm the second stage should pick for a scene: what each hand holds,
    else (single-arm grasps) the scene's target object; None where no gripper applies."""
    desc = SceneDescription.from_json(scene_description)
    held = {"left": desc.held_name("left"), "right": desc.held_name("right")}
    if held["left"] is not None:
        return held
    if held["right"] is not None:
        return {"right": held["right"]}
    return {"right": desc.target if desc.target in _gripper_ids() else None}


@functools.cache
def _gripper_ids() -> frozenset[str]:
    from retrieval.database import load_gripper_db

    return frozenset(e.id for e in load_gripper_db().entries)


# -- Table 1 -------------------------------------------------------------------------------------
def run_table1(scenes: list[str], seeds: list[int], backend: str, work: Path, log: Any, *,
               record_dir: Path | None = None, controller_config: Path | None = None) -> tuple[list[dict[str, Any]], dict]:
    """One full-pipeline episode per (scene, seed). Returns the rows and the raw episode results.

    With ``record_dir``, each scene's seed-0 episode is also recorded live to ``<scene>_seed0.rrd`` there.
    """
    rows: list[dict[str, Any]] = []
    episodes: dict[str, Any] = {}
    for scene in scenes:
        for seed in seeds:
            out_json = work / f"episode_{scene}_{seed}.json"
            t0 = time.monotonic()
            buf = io.StringIO()
            record = record_dir / f"{scene}_seed0.rrd" if record_dir is not None and seed == 0 else None
            rc = run_stack(demo_stack(scene, seed, backend, json_out=out_json, progress=False, record=record,
                                      controller_config=controller_config), out=buf,
                           install_signal_handlers=False)
            wall = time.monotonic() - t0
            if not out_json.exists():
                (work / f"episode_{scene}_{seed}.log").write_text(buf.getvalue())
                print(f"  {scene:<17} seed {seed}: NO RESULT (exit {rc}, {wall:.0f} s); log in {work}", file=log)
                # the work folder may be temporary: the stack's last lines say why, here
                print("\n".join(f"    | {line}" for line in buf.getvalue().splitlines()[-40:]), file=log)
                rows.append({"task": scene, "seed": seed, "arm": "right", "success": False,
                             "error": f"stack exited {rc} without a result"})
                continue
            res = json.loads(out_json.read_text())
            episodes[f"{scene}/{seed}"] = res
            for arm, m in sorted(res["arms"].items()):
                rows.append({
                    "task": scene, "seed": seed, "arm": arm, "task_id_retrieved": res["task_id"],
                    "K_z": m["K_z"], "D_z": m["D_z"], "mean_abs_e_z_m": m["mean_abs_e_z_m"],
                    "max_abs_e_z_m": m["max_abs_e_z_m"], "max_abs_F_virt_z": m["max_abs_F_virt_z"],
                    "max_contact_force_N": m["max_contact_force_N"], "f_virt_contact_corr": m["f_virt_contact_corr"],
                    "f_virt_meas_contact_corr": m.get("f_virt_meas_contact_corr", float("nan")),
                    "f_ext_contact_corr": m["f_ext_contact_corr"], "f_ext_rms_error_N": m["f_ext_rms_error_N"],
                    "contact_ticks": m["contact_ticks"], "force_limited_ticks": m.get("force_limited_ticks", 0),
                    "success": bool(res["success"]), "success_reason": res["success_reason"], "ticks": m["ticks"],
                })
            if not res["arms"]:
                rows.append({"task": scene, "seed": seed, "arm": "right", "task_id_retrieved": res["task_id"],
                             "success": False, "success_reason": res["success_reason"] or "no task ran"})
            print(f"  {scene:<17} seed {seed}: {'ok  ' if res['success'] else 'FAIL'} {res['success_reason']} "
                  f"({wall:.0f} s)", file=log, flush=True)
    return rows, episodes


# -- retrieval accuracy ----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Case:
    scene: str
    seed: int
    label: str
    task_id: str
    grippers: dict[str, str | None]
    expected: dict[str, str | None]
    ood: bool = False  # an ood_* scene: right only when retrieval published its default (task_id "")

    @property
    def correct(self) -> bool:
        if self.ood:
            return self.task_id == ""
        return self.task_id == self.scene and self.grippers == self.expected


def run_retrieval_eval(scenes: list[str], seeds: list[int], backend_spec: str, log: Any, *,
                       settle_periods: int = 10) -> dict[str, Any]:
    """Image -> question tree -> two-stage retrieval for every (scene, seed); ``ood_*`` scenes expect the default.

    The image is rendered after ``settle_periods`` control periods of the start-pose hold (0: the
    state a sim bridge publishes its first frame of, at t = 0)."""
    from PIL import Image

    from perception.backends import make_backend
    from perception.backends.base import Observation
    from perception.infer import infer_task
    from perception.tree import load_question_tree
    from retrieval.loader import RetrieverConfig, load_retriever
    from sim_bridge.camera import HeadCamera
    from sim_bridge.scenes import OOD_SCENES
    from sim_bridge.sim import G1Sim

    backend = make_backend(backend_spec)
    tree = load_question_tree()
    retriever, _ = load_retriever(RetrieverConfig())
    cases: list[_Case] = []
    for scene in scenes:
        for seed in seeds:
            sim = G1Sim(scene, seed)
            for _ in range(settle_periods):  # the objects at rest on the table, as the training set renders them
                sim.advance()
            cam = HeadCamera(sim.model, 640, 480)
            try:
                image = Image.fromarray(cam.render(sim.data))
            finally:
                cam.close()
            raw = sim.truth.message().scene_description
            scene_doc = SceneDescription.from_json(raw) if backend.is_oracle else None
            inference = infer_task(tree, backend, Observation(image, scene_doc))
            result = retriever.query(inference.label)
            grippers = {("left" if a.arm == Arm.LEFT else "right"): (a.gripper.gripper_id or None) for a in result.arms}
            task_id = "" if result.is_default else (result.task_id or "")
            ood = scene in OOD_SCENES
            case = _Case(scene, seed, inference.label, task_id, grippers, {} if ood else expected_grippers(raw), ood)
            cases.append(case)
            if not case.correct:
                want = "the flagged default" if ood else f"{scene} {case.expected}"
                print(f"  retrieval WRONG {scene} seed {seed}: {case.label!r} -> {case.task_id or 'OOD'} {case.grippers} "
                      f"(expected {want})", file=log)
    per_task = {s: {"correct": sum(c.correct for c in cases if c.scene == s),
                    "total": sum(1 for c in cases if c.scene == s)} for s in scenes}
    task_cases = [c for c in cases if not c.ood]
    ood_cases = [c for c in cases if c.ood]
    if backend.is_oracle:
        note = ("scene oracle: answers read from simulator ground truth, not the image; this measures the question "
                "tree + retrieval, NOT perception accuracy")
    else:
        note = f"{backend.name}: answers from the rendered image, seeds {seeds[0]}..{seeds[-1]}"
        if backend.name.startswith("simcnn"):
            note += " (never used in its training, which renders seeds >= 1000)"
    return {
        "backend": backend.name, "is_oracle": bool(backend.is_oracle), "note": note,
        "correct": sum(c.correct for c in cases), "total": len(cases), "per_task": per_task,
        "task_correct": sum(c.correct for c in task_cases), "task_total": len(task_cases),
        "ood_default": sum(c.correct for c in ood_cases), "ood_total": len(ood_cases),
        "cases": [{"scene": c.scene, "seed": c.seed, "label": c.label, "task_id": c.task_id, "grippers": c.grippers,
                   "expected_grippers": c.expected, "correct": c.correct} for c in cases],
    }


# -- report ----------------------------------------------------------------------------------------
def _plots(out: Path, episodes: dict[str, Any], retrieval: dict[str, Any]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from g1_description.robot import CONTROL_PERIOD_S

    made = []
    follow = next((v for k, v in sorted(episodes.items()) if k.startswith(f"{TaskId.FOLLOW_SURFACE}/")), None)
    if follow and "right" in follow["series"]:
        s = follow["series"]["right"]
        x_ref, x = np.asarray(s["x_ref"]), np.asarray(s["x"])
        t = np.arange(len(x)) * CONTROL_PERIOD_S
        fig, axes = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        for i, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
            ax.plot(t, x_ref[:, i], "--", label=f"desired {name}")
            ax.plot(t, x[:, i], label=f"measured {name}")
            ax.set_ylabel(f"{name} [m]")
            ax.legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("time since task start [s]")
        fig.suptitle("Surface following, right hand (sim): desired vs measured")
        fig.tight_layout()
        fig.savefig(out / "fig4_follow_surface_xyz.png", dpi=110)
        plt.close(fig)
        made.append("fig4_follow_surface_xyz.png")
    tasks = list(retrieval["per_task"])
    ok = [retrieval["per_task"][k]["correct"] for k in tasks]
    bad = [retrieval["per_task"][k]["total"] - retrieval["per_task"][k]["correct"] for k in tasks]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    ax.bar(tasks, ok, label="correct", color="tab:green")
    ax.bar(tasks, bad, bottom=ok, label="incorrect", color="tab:red")
    ax.set_ylabel("images")
    ax.set_title(f"Retrieval per task ({retrieval['backend']}): {retrieval['correct']}/{retrieval['total']} correct")
    ax.tick_params(axis="x", rotation=30)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "fig3_retrieval.png", dpi=110)
    plt.close(fig)
    made.append("fig3_retrieval.png")
    return made


# -- external force figures and the K sweep -------------------------------------------------------
CONTACT_ROW_MIN_TICKS = 5  # a row "has contact" when the true external force exceeded 1 N on this many ticks


def _median(values: list[Any]) -> float:
    vals = sorted(v for v in values if v is not None and not math.isnan(v))
    if not vals:
        return float("nan")
    n = len(vals)
    return vals[n // 2] if n % 2 else 0.5 * (vals[n // 2 - 1] + vals[n // 2])


def _force_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians over the rows with contact (>= CONTACT_ROW_MIN_TICKS contact ticks) and the peak force."""
    contact = [r for r in rows if r.get("contact_ticks", 0) >= CONTACT_ROW_MIN_TICKS]
    return {"contact_rows": len(contact),
            "median_f_ext_contact_corr": _median([r.get("f_ext_contact_corr") for r in contact]),
            "median_f_ext_rms_error_N": _median([r.get("f_ext_rms_error_N") for r in contact]),
            "median_f_virt_contact_corr": _median([r.get("f_virt_contact_corr") for r in contact]),
            "median_f_virt_meas_contact_corr": _median([r.get("f_virt_meas_contact_corr") for r in contact]),
            "max_contact_force_N": max((r.get("max_contact_force_N", 0.0) for r in rows), default=0.0)}


def _force_summary(rows: list[dict[str, Any]], meta: dict[str, Any]) -> list[str]:
    s = _force_stats(rows)
    return [f"Controller impedance mode **{meta.get('impedance_mode', '?')}**. Over the {s['contact_rows']} rows with "
            f"contact (true external force > 1 N on >= {CONTACT_ROW_MIN_TICKS} ticks): median corr(|F_ext|, contact) "
            f"{s['median_f_ext_contact_corr']:.2f}, median F_ext rms error {s['median_f_ext_rms_error_N']:.1f} N, "
            f"median corr(|F_virt|, contact) {s['median_f_virt_contact_corr']:.2f} (F_virt = K e_c + D ė_c, the "
            f"impedance model's spring-damper force; K e + D ė on the measured error instead: "
            f"{s['median_f_virt_meas_contact_corr']:.2f}); largest peak contact force "
            f"{s['max_contact_force_N']:.1f} N. Contact force = |net external force on the hand and what it holds| "
            "(every contact from another entity + the held object's weight; the grip's squeeze cancels), averaged "
            "over each 20 ms control period (the 10 physics steps the state's tau_est also averages)."]


K_SWEEP_K_Z = (2.0, 5.0, 10.0)


def run_k_sweep(seeds: list[int], modes: tuple[str, ...] = ("force", "paper"), log: Any = None) -> list[dict[str, Any]]:
    """apply_pressure at K_z = 2, 5, 10 (paper units; D_z the database's), in process (``run_task_episode``).

    Per (mode, K_z): the mean over seeds of the mean true contact force over the contact ticks
    (> 1 N) of the task, and the peak over seeds."""
    from launcher.sim_episode import run_task_episode
    from rt_controller.config import ControllerConfig

    out = []
    for mode in modes:
        for k_z in K_SWEEP_K_Z:
            means, peaks, d_z = [], [], float("nan")

            def adjust(gs: Any, k_z: float = k_z) -> None:
                for a in gs.arms:
                    a.K = [a.K[0], a.K[1], k_z]

            for seed in seeds:
                rec = run_task_episode(TaskId.APPLY_PRESSURE, seed, cfg=ControllerConfig(impedance_mode=mode), adjust=adjust)
                arm = next(int(a.arm) for a in rec.gain_set.arms)
                d_z = float(rec.gain_set.arms[0].D[2])
                f = [float(s.gt.hand_contact_force[arm]) for s in rec.samples]
                c = [v for v in f if v > 1.0]
                means.append(sum(c) / len(c) if c else 0.0)
                peaks.append(max(f, default=0.0))
                if log is not None:
                    print(f"  k_sweep {mode} K_z {k_z:g} seed {seed}: mean {means[-1]:.1f} N peak {peaks[-1]:.1f} N "
                          f"({'ok' if rec.outcome.success else 'FAIL'})", file=log, flush=True)
            out.append({"mode": mode, "K_z": k_z, "D_z": d_z, "seeds": list(seeds),
                        "mean_contact_force_N": sum(means) / len(means), "peak_contact_force_N": max(peaks),
                        "per_seed_mean_N": means, "per_seed_peak_N": peaks})
    return out


def _k_sweep_lines(sweep: list[dict[str, Any]] | None) -> list[str]:
    if not sweep:
        return []
    lines = ["## K sweep (apply_pressure, in process, 3 seeds)", "",
             "| mode | K_z | D_z | mean contact force [N] | peak contact force [N] |", "|---|---|---|---|---|"]
    lines += [f"| {r['mode']} | {r['K_z']:g} | {r['D_z']:g} | {r['mean_contact_force_N']:.1f} | "
              f"{r['peak_contact_force_N']:.1f} |" for r in sweep]
    for mode in sorted({r["mode"] for r in sweep}):
        m = [r["mean_contact_force_N"] for r in sweep if r["mode"] == mode]
        rising = all(b > a for a, b in itertools.pairwise(m))
        lines.append(f"\n{mode}: mean contact force {'rises strictly' if rising else 'does NOT rise strictly'} with K_z.")
    return lines


def _k_sweep_plot(out: Path, sweep: list[dict[str, Any]]) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5))
    for mode in sorted({r["mode"] for r in sweep}):
        rs = [r for r in sweep if r["mode"] == mode]
        ax.plot([r["K_z"] for r in rs], [r["mean_contact_force_N"] for r in rs], "o-", label=f"{mode}: mean")
        ax.plot([r["K_z"] for r in rs], [r["peak_contact_force_N"] for r in rs], "x--", label=f"{mode}: peak")
    ax.set_xlabel("K_z [virtual N/m]")
    ax.set_ylabel("contact force [N]")
    ax.set_title("apply_pressure: contact force vs K_z")
    ax.legend(fontsize=8)
    fig.tight_layout()
    name = "k_sweep.png"
    fig.savefig(out / name, dpi=100)
    plt.close(fig)
    return name


def _fmt(v: Any, scale: float = 1.0, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v * scale:.{digits}f}"


def write_report(out: Path, rows: list[dict[str, Any]], retrieval: dict[str, Any], episodes: dict[str, Any],
                 meta: dict[str, Any]) -> None:
    """``eval.json``, ``eval.md`` and the plots under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    plots = _plots(out, episodes, retrieval)
    sweep = meta.pop("k_sweep", None)
    if sweep:
        plots.append(_k_sweep_plot(out, sweep))
    (out / "eval.json").write_text(json.dumps({"meta": meta, "table1": rows, "retrieval": retrieval, "plots": plots,
                                               "k_sweep": sweep, "force_summary": _force_stats(rows)},
                                              indent=1, default=float))
    meta = {**meta, "k_sweep": sweep}
    lines = [
        "# Evaluation in simulation", "",
        f"Generated by `make eval` ({meta['command']}) on {meta['date']}; perception backend "
        f"**{retrieval['backend']}**{' (ORACLE: ground truth, not a VLM)' if retrieval['is_oracle'] else ''}.", "",
        "## Table 1 reproduced (sim)", "",
        "| task | seed | arm | K_z | D_z | mean abs e_z [cm] | max abs e_z [cm] | max abs F_virt,z | peak contact [N] "
        "| corr(F_virt, contact) | corr(K e + D ė measured, contact) | corr(F_ext, contact) | F_ext rms err [N] | success "
        "| paper mean / max e_z [cm], max F |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        paper = PAPER_TABLE1.get((r["task"], r["arm"]))
        ptxt = f"{paper[2] * 100:.1f} / {paper[3] * 100:.1f}, {paper[4]:.3f}" if paper else "–"
        lines.append(f"| {r['task']} | {r['seed']} | {r['arm']} | {_fmt(r.get('K_z'), digits=1)} | "
                     f"{_fmt(r.get('D_z'), digits=1)} | "
                     f"{_fmt(r.get('mean_abs_e_z_m'), 100, 2)} | {_fmt(r.get('max_abs_e_z_m'), 100, 2)} | "
                     f"{_fmt(r.get('max_abs_F_virt_z'))} | {_fmt(r.get('max_contact_force_N'), digits=1)} | "
                     f"{_fmt(r.get('f_virt_contact_corr'), digits=2)} | {_fmt(r.get('f_virt_meas_contact_corr'), digits=2)} | "
                     f"{_fmt(r.get('f_ext_contact_corr'), digits=2)} | "
                     f"{_fmt(r.get('f_ext_rms_error_N'), digits=1)} | {'yes' if r['success'] else '**no**'} | {ptxt} |")
    within = [r for r in rows if r.get("max_abs_e_z_m") is not None and r["max_abs_e_z_m"] <= PAPER_MAX_E_Z_M]
    lines += ["", f"{len(within)}/{len(rows)} rows within the paper's band (max |e_z| ≤ 3.5 cm); "
              f"{sum(r['success'] for r in rows)}/{len(rows)} rows succeeded.", "",
              *_force_summary(rows, meta), "",
              *_k_sweep_lines(meta.get("k_sweep")), "",
              "## Retrieval over seeded image variations", "",
              f"{retrieval['correct']}/{retrieval['total']} correct ({retrieval['note']}): task scenes "
              f"{retrieval.get('task_correct', '-')}/{retrieval.get('task_total', '-')} (label, task entry and gripper "
              f"entry per arm right), ood_* scenes {retrieval.get('ood_default', '-')}/{retrieval.get('ood_total', '-')} "
              "(flagged default published).", "",
              "| task | correct | total |", "|---|---|---|"]
    lines += [f"| {k} | {v['correct']} | {v['total']} |" for k, v in retrieval["per_task"].items()]
    lines += ["", *[f"![{p}]({p})" for p in plots], ""]
    (out / "eval.md").write_text("\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m launcher.evaluate", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results"), help="output folder")
    parser.add_argument("--scenes", nargs="*", help="scenes (default: all)")
    parser.add_argument("--table-seeds", type=non_negative_int, default=1, help="episodes per scene for Table 1 (seeds 0..N-1)")
    parser.add_argument("--retrieval-seeds", type=non_negative_int, default=5, help="image variations per scene (seeds 0..N-1)")
    parser.add_argument("--no-ood", action="store_true", help="retrieval: leave out the ood_* scenes")
    parser.add_argument("--backend", default="simcnn",
                        help="perception backend: simcnn[:WEIGHTS] | oracle | molmo[:DIR] | local:DIR")
    parser.add_argument("--no-recordings", action="store_true", help="no Rerun recording of each task's seed-0 episode")
    parser.add_argument("--impedance-mode", choices=("force", "paper"), default=None,
                        help="controller impedance mode for Table 1 (default: the controller's default, force)")
    parser.add_argument("--k-sweep-seeds", type=non_negative_int, default=3,
                        help="seeds of the apply_pressure K_z sweep (0: none)")
    parser.add_argument("--placement-sweep", action="store_true",
                        help="only the placement sweep: every task scene at each of --seeds through the whole chain, "
                             "in process per row, on Ray; writes --out/placement.{json,md,png} and prints (with "
                             "--json) one JSON object")
    parser.add_argument("--seeds", type=parse_seed_range, default=parse_seed_range("500:502"), metavar="A:B",
                        help="placement sweep seeds A..B-1, for --placement-sweep and the full run's small sweep "
                             "(default 500:502)")
    parser.add_argument("--address", default=None, help="placement sweep: a Ray cluster's address (default: local)")
    parser.add_argument("--num-cpus", type=positive_int, default=2, help="placement sweep: local Ray workers")
    parser.add_argument("--json", action="store_true", help="placement sweep: print the JSON object on stdout")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    os.environ.setdefault("MUJOCO_GL", "egl")
    if args.placement_sweep:
        return _placement_main(args)
    from sim_bridge.scenes import OOD_SCENES, ood_scene_names, scene_names

    scenes = [s for s in (args.scenes or scene_names()) if s not in OOD_SCENES]
    retrieval_scenes = list(args.scenes or scene_names()) + ([] if args.no_ood or args.scenes else ood_scene_names())
    log = sys.stdout
    with tempfile.TemporaryDirectory(prefix="hvlm-eval-") as tmp:
        print(f"Table 1: {len(scenes)} scenes x {args.table_seeds} seed(s), full pipeline as processes", file=log)
        cfg_file = None
        if args.impedance_mode is not None:
            cfg_file = Path(tmp) / "controller.toml"
            cfg_file.write_text(f'impedance_mode = "{args.impedance_mode}"\n')
        rows, episodes = run_table1(scenes, list(range(args.table_seeds)), args.backend, Path(tmp), log,
                                    record_dir=None if args.no_recordings else args.out, controller_config=cfg_file)
        failed_logs = {p.name: p.read_text()[-4000:] for p in Path(tmp).glob("*.log")}
    print(f"Retrieval: {len(retrieval_scenes)} scenes x {args.retrieval_seeds} image variations", file=log)
    retrieval = run_retrieval_eval(retrieval_scenes, list(range(args.retrieval_seeds)), args.backend, log)
    meta: dict[str, Any] = {"command": " ".join(["python -m launcher.evaluate", *(argv if argv is not None else sys.argv[1:])]),
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "failed_episode_logs": failed_logs,
            "recordings": [] if args.no_recordings else [name for s in scenes
                                                         if (args.out / (name := f"{s}_seed0.rrd")).exists()]}
    from rt_controller.config import ControllerConfig

    meta["impedance_mode"] = args.impedance_mode or ControllerConfig().impedance_mode
    if args.k_sweep_seeds > 0:
        print(f"K sweep: apply_pressure K_z {K_SWEEP_K_Z} x {args.k_sweep_seeds} seeds x 2 modes (in process)", file=log)
        meta["k_sweep"] = run_k_sweep(list(range(args.k_sweep_seeds)), log=log)
    meta["placement"] = _placement_section(args, scenes, log)
    write_report(args.out, rows, retrieval, episodes, meta)
    n_ok = sum(r["success"] for r in rows)
    print(f"Table 1: {n_ok}/{len(rows)} rows succeeded; retrieval {retrieval['correct']}/{retrieval['total']} "
          f"({retrieval['backend']}: task scenes {retrieval['task_correct']}/{retrieval['task_total']}, ood_* -> default "
          f"{retrieval['ood_default']}/{retrieval['ood_total']}); placement sweep {meta['placement']['success']}/"
          f"{meta['placement']['rows']}; wrote {args.out / 'eval.json'}, {args.out / 'eval.md'}, "
          f"{args.out / 'placement.md'}", file=log)
    return 0 if n_ok == len(rows) and retrieval_passes(retrieval) else 1


def _placement_section(args: argparse.Namespace, scenes: list[str], log: Any) -> dict[str, Any]:
    """A full run's small placement sweep: results/placement.{json,md,png}; returns its summary."""
    from launcher.placement import run_sweep, to_json_doc
    from launcher.placement import write_report as write_placement

    print(f"Placement sweep: {len(scenes)} scenes x seeds {args.seeds} ({args.backend}, in process, Ray)", file=log)
    rows = run_sweep(scenes, args.seeds.seeds(), args.backend, num_cpus=args.num_cpus, progress=not args.no_progress)
    doc = to_json_doc(rows, backend=rows[0].backend if rows else args.backend, seeds=str(args.seeds))
    doc["command"] = "make eval: " + " ".join(["python -m launcher.evaluate", *sys.argv[1:]])
    write_placement(args.out, doc)
    summary: dict[str, Any] = doc["summary"]
    return summary


def _placement_main(args: argparse.Namespace) -> int:
    """``--placement-sweep``: the rows on Ray, written to ``--out`` (placement.json / .md / .png) and
    printed as one JSON object (``--json``) or a summary line per task."""
    from launcher.placement import run_sweep, to_json_doc
    from launcher.placement import write_report as write_placement
    from sim_bridge.scenes import OOD_SCENES, scene_names

    scenes = [s for s in (args.scenes or scene_names()) if s not in OOD_SCENES]
    seeds = args.seeds.seeds()
    rows = run_sweep(scenes, seeds, args.backend, address=args.address, num_cpus=args.num_cpus,
                     progress=not args.no_progress)
    doc = to_json_doc(rows, backend=rows[0].backend if rows else args.backend, seeds=f"{seeds[0]}:{seeds[-1] + 1}")
    doc["command"] = " ".join(["python -m launcher.evaluate", *sys.argv[1:]])
    write_placement(args.out, doc)
    if args.json:
        print(json.dumps(doc, indent=1))
    else:
        s = doc["summary"]
        for task, t in s["per_task"].items():
            print(f"  {task:<17} {t['success']}/{t['total']}")
        for r in rows:
            if not r.success:
                print(f"  FAIL {r.task} seed {r.seed}: {r.reason} (error {r.localisation_error_cm} cm)")
        print(f"placement sweep {doc['backend']}: {s['success']}/{s['rows']} rows ({100 * s['success_rate']:.1f} %, "
              f"Wilson 95 % {100 * s['success_rate_wilson95'][0]:.1f}-{100 * s['success_rate_wilson95'][1]:.1f} %); "
              f"localisation median {s['localisation_error_cm_median']} cm, p95 {s['localisation_error_cm_p95']} cm; "
              f"wrong task {s['wrong_task']}, unknown {s['unknown']}")
    return 0


def retrieval_passes(retrieval: dict[str, Any]) -> bool:
    """The scene oracle must be right on every image; a perception model from pixels on at least
    :data:`MIN_PIPELINE_ACCURACY` of the task-scene images and of the ``ood_*`` images."""
    if retrieval["is_oracle"]:
        return bool(retrieval["correct"] == retrieval["total"])
    return all(got >= MIN_PIPELINE_ACCURACY * total for got, total in
               ((retrieval["task_correct"], retrieval["task_total"]), (retrieval["ood_default"], retrieval["ood_total"])))


if __name__ == "__main__":
    raise SystemExit(main())
