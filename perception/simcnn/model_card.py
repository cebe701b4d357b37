"""The model card: what the committed weights are, what they were trained and checked on, as measured.

``model_card.json`` (machine-readable; the tests read it, perception/README.md points to it) and ``MODEL_CARD.md``
(the same, for people) sit next to the weights. Every figure in it is written by the code that
measured it (:mod:`perception.simcnn.__main__`), never by hand.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

__all__ = ["read_card", "write_card"]

_NOTE = ("Trained on MuJoCo renders of the project's simulator only. Its accuracy says nothing about real "
         "camera images: fine-tune it on labelled real images first (perception/README.md).")


def read_card(folder: Path) -> dict[str, Any]:
    """The card in ``folder`` (``{}`` when there is none)."""
    path = Path(folder) / "model_card.json"
    return json.loads(path.read_text()) if path.exists() else {}


def _eval_lines(title: str, ev: dict[str, Any]) -> list[str]:
    lines = [f"## {title}", "", f"Seeds {ev['seeds']} of every scene ({ev['images']} images; {ev.get('note', '')}).", ""]
    s = ev.get("summary")
    if s:
        lines += [f"* task scenes: **{s['task_correct']}/{s['task_total']}** walks end at the right task "
             f"({100 * s['task_correct'] / max(1, s['task_total']):.1f} %); {s['task_wrong_task']} at a wrong task, "
             f"{s['task_unknown']} in \"unknown\"",
                  f"* `ood_*` scenes: **{s['ood_unknown']}/{s['ood_total']}** end in \"unknown\"", "",
                  "| scene | right | total | unknown |", "|---|---|---|---|"]
        lines += [f"| {k} | {v['correct']} | {v['total']} | {v['unknown']} |" for k, v in s["per_scene"].items()]
    if "confusion" in ev:
        lines += ["", "Per question (answered yes / no through the band; `unknown` = inside the band):", "",
                  "| question | TP | FP | TN | FN | unknown |", "|---|---|---|---|---|---|"]
        lines += [f"| {q} | {c['tp']} | {c['fp']} | {c['tn']} | {c['fn']} | {c['unknown']} |"
                  for q, c in ev["confusion"].items()]
    if ev.get("errors"):
        lines += ["", "Wrong walks: " + "; ".join(f"{e['scene']} seed {e['seed']} -> {e['label']!r}" for e in ev["errors"])]
    return [*lines, ""]


def write_card(folder: Path, card: dict[str, Any]) -> None:
    """Write ``model_card.json`` and ``MODEL_CARD.md`` into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    card = {"note": _NOTE, **card}
    (folder / "model_card.json").write_text(json.dumps(card, indent=1) + "\n")
    t = card["training"]
    lines = [f"# simcnn model card: `simcnn:{card['content_hash']}`", "", f"**{_NOTE}**", "",
             f"* weights: `{card['weights_file']}` ({card['weights_bytes']} bytes, SHA-256 prefix `{card['content_hash']}`)",
             f"* trained: {card['date']} by `{t['command']}`",
             f"* network: {card['network']}",
             f"* input: head-camera RGB resized to {card['input_size'][0]}x{card['input_size'][1]} px; "
             f"outputs: p(yes) for {len(card['question_ids'])} questions of question tree `{card['tree_version']}`",
             f"* uncertainty band: p(yes) in ({card['band'][0]}, {card['band'][1]}) is answered UNKNOWN",
             *([f"* keypoints: validation pixel error at the 192x144 input, median "
                f"{card['keypoint_error_px']['median']:.2f} px, p95 {card['keypoint_error_px']['p95']:.2f} px "
                "(a pixel there is about 5 mm on the table)"] if card.get("keypoint_error_px") else []),
             f"* data: sim renders (fingerprint `{t['sim_fingerprint']}`) of scenes {', '.join(t['scenes'])}",
             f"* training seeds {t['train_seeds']} ({t['train_images']} images), validation seeds {t['val_seeds']} "
             f"({t['val_images']} images); seeds 0-999 (make eval, Table 1, tests) are never used",
             f"* {t['epochs']} epochs, best validation epoch {t['best_epoch']}, training {t['train_seconds']:.0f} s "
             f"(+ rendering {t['render_seconds']:.0f} s) on {t['machine']}", ""]
    if "extra_train_seeds" in t:
        lines.insert(-1, "* extra training seeds: " + ", ".join(f"{k} {v}" for k, v in t["extra_train_seeds"].items()))
    if "init" in t:
        lines.insert(-1, f"* fine-tuned from `{t['init']}`")
    if "init_training" in t:
        it = t["init_training"]
        lines.insert(-1, f"* which was trained by `{it['command']}` (training seeds {it['train_seeds']}, validation "
                         f"seeds {it['val_seeds']}, {it['epochs']} epochs, {it['train_seconds']:.0f} s on {it['machine']})")
    lines += _eval_lines("Validation (seeds the training never saw)", card["validation"])
    if "test" in card:
        lines += _eval_lines("Test (a third seed range, used once after training)", card["test"])
    (folder / "MODEL_CARD.md").write_text("\n".join(lines))
