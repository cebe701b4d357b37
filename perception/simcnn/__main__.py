"""``python -m perception.simcnn train|evaluate|finetune``: make, check and adapt the simcnn model.

* ``train``: render the sim data set (every task scene and every ``ood_*`` scene; training and
  validation seed ranges, cached under ``build/perception_data/``), train, and write the weights
  and the model card into ``perception/data/simcnn/`` (what ``make train-perception`` runs).
* ``evaluate``: render a seed range the training never used and walk the tree with the model on
  every image through the real backend (:class:`perception.backends.simcnn.SimCnnBackend`): task
  accuracy per scene and ``ood_*`` -> ``"unknown"``. ``--update-card`` records it as the card's test figure.
* ``finetune``: continue training on a folder of labelled images (e.g. real camera frames) and a
  JSON of answers per image (:func:`perception.simcnn.dataset.load_labelled_folder`).

Exit codes: 0 ok, 2 bad input.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

from perception.simcnn.band import DEFAULT_BAND
from runtime.cli_args import positive_float, positive_int

__all__ = ["main"]

_DEFAULT_OUT = Path("perception/data/simcnn")
_DEFAULT_CACHE = Path("build/perception_data")


def _machine() -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"{os.cpu_count()} CPUs, load average {load} at the end"


def _render(scenes: list[str], seeds: list[int], cache: Path, *, workers: int, what: str, progress: bool) -> list[Any]:
    from tqdm import tqdm

    from perception.simcnn.dataset import render_sim_dataset

    bar = tqdm(total=len(scenes) * len(seeds), desc=f"render {what}", unit="img", file=sys.stderr, disable=not progress)

    def step(done: int, total: int) -> None:
        bar.n = done
        bar.refresh()

    try:
        return render_sim_dataset(scenes, seeds, cache, workers=workers, progress=step)
    finally:
        bar.close()


def _arrays(items: list[Any], qids: list[str]) -> Any:
    from perception.simcnn.dataset import answer_arrays, keypoint_array, load_image_array
    from perception.simcnn.train import ArraySet

    target, mask = answer_arrays(items, qids)
    labelled = any(it.keypoints is not None for it in items)
    return ArraySet(load_image_array(items), target, mask, keypoint_array(items) if labelled else None)


def _evaluation(model: Any, items: list[Any], data: Any, qids: list[str], band: Any, *, seeds: str, note: str) -> dict[str, Any]:
    from perception.simcnn.metrics import predict, question_confusion, summarise_outcomes, task_outcomes
    from perception.tree import load_question_tree

    p = predict(model, data.images)
    outcomes = task_outcomes(p, [it.scene for it in items], [it.seed for it in items], load_question_tree(),
                             question_ids=qids, band=band)
    return {"seeds": seeds, "images": len(items), "note": note, "summary": summarise_outcomes(outcomes),
            "confusion": question_confusion(p, data.target, data.mask, qids, band),
            "errors": [{"scene": o.scene, "seed": o.seed, "label": o.label, "reason": o.unknown_reason}
                       for o in outcomes if not o.correct]}


def _print_summary(title: str, ev: dict[str, Any]) -> None:
    s = ev["summary"]
    print(f"{title}: task scenes {s['task_correct']}/{s['task_total']} right "
          f"({100 * s['task_correct'] / max(1, s['task_total']):.1f} %, {s['task_wrong_task']} wrong task, "
          f"{s['task_unknown']} unknown); ood scenes {s['ood_unknown']}/{s['ood_total']} -> unknown")
    for scene, v in s["per_scene"].items():
        print(f"  {scene:<18} {v['correct']:3d}/{v['total']:<3d} (unknown {v['unknown']})")
    for e in ev.get("errors", []):
        print(f"  wrong: {e['scene']} seed {e['seed']}: {e['label']!r} {e['reason']}")


def _card(model_hash: str, weights: Path, qids: list[str], tree_version: str, band: Any, *, training: dict[str, Any],
          validation: dict[str, Any]) -> dict[str, Any]:
    from perception.simcnn.preprocess import INPUT_HEIGHT, INPUT_WIDTH
    from perception.simcnn.weights import load_weights

    loaded = load_weights(weights)
    n_params = sum(p.numel() for p in loaded.model.parameters())
    head = (f" + a keypoint head ({loaded.model.num_keypoints} keypoints: the footprint centre of each arm's task "
            f"object, stride-4 heat map + offsets)" if loaded.model.num_keypoints else "")
    return {"content_hash": model_hash, "weights_file": weights.name, "weights_bytes": weights.stat().st_size,
            "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "network": f"5 conv blocks (3x3 conv, batch norm, ReLU) + 3x4 average pool + 2 linear layers{head}, "
                       f"{n_params} parameters",
            "keypoint_error_px": dict(loaded.keypoint_error_px),
            "input_size": [INPUT_WIDTH, INPUT_HEIGHT], "question_ids": qids, "tree_version": tree_version,
            "band": [band.low, band.high], "training": training, "validation": validation}


def _cmd_train(args: argparse.Namespace) -> int:
    from perception.simcnn.band import UncertaintyBand
    from perception.simcnn.dataset import sim_fingerprint
    from perception.simcnn.labels import question_ids
    from perception.simcnn.model_card import write_card
    from perception.simcnn.train import TrainConfig, train_model
    from perception.simcnn.weights import save_weights
    from perception.tree import load_question_tree
    from sim_bridge.scenes import all_scene_names

    tree = load_question_tree()
    qids = question_ids(tree)
    scenes = args.scenes or all_scene_names()
    band = UncertaintyBand(*args.uncertainty_band)
    if set(args.train_seeds.seeds()) & set(args.val_seeds.seeds()) or min(args.train_seeds.start, args.val_seeds.start) < 1000:
        print("perception.simcnn train: training and validation seeds must be disjoint and >= 1000 "
              "(0-999 are the evaluation's)", file=sys.stderr)
        return 2
    for scene, seeds in args.extra_train:
        if min(seeds.start, 1000) < 1000 or set(seeds.seeds()) & set(args.val_seeds.seeds()):
            print(f"perception.simcnn train: --extra-train {scene}:{seeds} must be >= 1000 and miss the validation seeds",
                  file=sys.stderr)
            return 2
    init = None
    if args.init is not None:
        from perception.simcnn.weights import load_weights

        init = load_weights(args.init)
        if list(init.question_ids) != qids:
            print(f"perception.simcnn train: {args.init} answers other questions than the tree", file=sys.stderr)
            return 2
    t0 = time.monotonic()
    train_items = _render(scenes, args.train_seeds.seeds(), args.cache, workers=args.workers, what="train",
                          progress=not args.no_progress)
    for scene, seeds in args.extra_train:
        train_items += _render([scene], seeds.seeds(), args.cache, workers=args.workers, what=f"train {scene}",
                               progress=not args.no_progress)
    val_items = _render(scenes, args.val_seeds.seeds(), args.cache, workers=args.workers, what="val",
                        progress=not args.no_progress)
    render_s = time.monotonic() - t0
    print(f"data: {len(train_items)} training images (seeds {args.train_seeds}), {len(val_items)} validation images "
          f"(seeds {args.val_seeds}), {len(scenes)} scenes, {len(qids)} questions; rendering {render_s:.0f} s", flush=True)
    train_set, val_set = _arrays(train_items, qids), _arrays(val_items, qids)
    config = TrainConfig(epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, seed=args.seed, threads=args.threads)
    result = train_model(train_set, config, val=val_set, init=init.model if init else None, progress=not args.no_progress)
    validation = _evaluation(result.model, val_items, val_set, qids, band, seeds=str(args.val_seeds),
                             note="validation: model selection on these seeds")
    _print_summary("validation", validation)
    weights = args.out / "simcnn.pt"
    best = result.history[result.best_epoch - 1] if result.history else {}
    kp_err = {key: float(best[f"val_keypoint_error_px_{key}"]) for key in ("median", "p95")
              if f"val_keypoint_error_px_{key}" in best}
    model_hash = save_weights(result.model, qids, tree.version, weights, keypoint_error_px=kp_err)
    training = {"command": "python -m perception.simcnn train " + " ".join(sys.argv[2:] if args.argv is None else args.argv),
                "scenes": scenes, "train_seeds": str(args.train_seeds), "val_seeds": str(args.val_seeds),
                "train_images": len(train_items), "val_images": len(val_items), "sim_fingerprint": sim_fingerprint(),
                "epochs": config.epochs, "batch_size": config.batch_size, "lr": config.lr, "seed": config.seed,
                "best_epoch": result.best_epoch, "train_seconds": result.seconds, "render_seconds": render_s,
                "machine": _machine(), "history": result.history}
    if args.extra_train:
        training["extra_train_seeds"] = {scene: str(seeds) for scene, seeds in args.extra_train}
    if init is not None:
        from perception.simcnn.model_card import read_card

        training["init"] = f"simcnn:{init.content_hash}"
        previous = read_card(init.path.parent)
        if previous.get("content_hash") == init.content_hash:  # how the starting point was made
            training["init_training"] = previous["training"]
    write_card(args.out, _card(model_hash, weights, qids, tree.version, band, training=training, validation=validation))
    print(f"wrote {weights} (simcnn:{model_hash}, {weights.stat().st_size} bytes) and {args.out / 'MODEL_CARD.md'}; "
          f"training {result.seconds:.0f} s, rendering {render_s:.0f} s")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from PIL import Image

    from perception.backends.base import Observation
    from perception.backends.simcnn import SimCnnBackend
    from perception.infer import infer_task
    from perception.simcnn.band import UncertaintyBand
    from perception.simcnn.metrics import TaskOutcome, expected_task, summarise_outcomes
    from perception.simcnn.model_card import read_card, write_card
    from perception.tree import load_question_tree
    from sim_bridge.scenes import all_scene_names

    if args.seeds.start < 1000:
        print(f"perception.simcnn evaluate: note: seeds {args.seeds} are below 1000 (never trained on)", file=sys.stderr)
    card_seeds = read_card(Path(args.weights).parent if args.weights else _DEFAULT_OUT).get("training", {})
    for key in ("train_seeds", "val_seeds"):
        if key in card_seeds:
            start, stop = (int(x) for x in card_seeds[key].split(":"))
            if set(range(start, stop)) & set(args.seeds.seeds()):
                print(f"perception.simcnn evaluate: seeds {args.seeds} overlap the model's {key} {card_seeds[key]}",
                      file=sys.stderr)
                return 2
    tree = load_question_tree()
    backend = SimCnnBackend(args.weights, band=UncertaintyBand(*args.uncertainty_band), threads=args.threads)
    scenes = args.scenes or all_scene_names()
    items = _render(scenes, args.seeds.seeds(), args.cache, workers=args.workers, what="test",
                    progress=not args.no_progress)
    outcomes = []
    for it in items:
        with Image.open(it.path) as img:
            r = infer_task(tree, backend, Observation(img.convert("RGB")))
        outcomes.append(TaskOutcome(str(it.scene), it.seed, expected_task(str(it.scene), tree), r.label, r.task_id,
                                    r.unknown_reason))
    ev = {"seeds": str(args.seeds), "images": len(items), "note": f"{backend.name}, through the backend, used once",
          "summary": summarise_outcomes(outcomes),
          "errors": [{"scene": o.scene, "seed": o.seed, "label": o.label, "reason": o.unknown_reason}
                     for o in outcomes if not o.correct]}
    _print_summary(f"test {backend.name} seeds {args.seeds}", ev)
    if args.update_card:
        folder = backend.loaded.path.parent
        card = read_card(folder)
        if card.get("content_hash") != backend.loaded.content_hash:
            print(f"perception.simcnn evaluate: the card in {folder} is not for {backend.name}", file=sys.stderr)
            return 2
        card.pop("note", None)
        card["test"] = ev
        write_card(folder, card)
        print(f"recorded as the test figure in {folder / 'MODEL_CARD.md'}")
    return 0


def _cmd_finetune(args: argparse.Namespace) -> int:
    from perception.errors import PerceptionError
    from perception.simcnn.band import UncertaintyBand
    from perception.simcnn.dataset import load_labelled_folder
    from perception.simcnn.metrics import predict, question_confusion
    from perception.simcnn.model_card import write_card
    from perception.simcnn.train import TrainConfig, train_model
    from perception.simcnn.weights import load_weights, save_weights

    start = load_weights(args.init) if args.init else load_weights()
    qids = list(start.question_ids)
    try:
        items = load_labelled_folder(args.images, args.answers, qids)
    except PerceptionError as exc:
        print(f"perception.simcnn finetune: {exc}", file=sys.stderr)
        return 2
    n_val = round(len(items) * args.val_fraction)
    val_items, train_items = items[:n_val], items[n_val:]
    if len(train_items) < 2:
        print("perception.simcnn finetune: need at least 2 training images", file=sys.stderr)
        return 2
    band = UncertaintyBand(*args.uncertainty_band)
    train_set = _arrays(train_items, qids)
    val_set = _arrays(val_items, qids) if val_items else None
    config = TrainConfig(epochs=args.epochs, lr=args.lr, batch_size=args.batch_size, seed=args.seed, threads=args.threads)
    result = train_model(train_set, config, val=val_set, init=start.model, progress=not args.no_progress)
    weights = args.out / "simcnn.pt"
    model_hash = save_weights(result.model, qids, start.tree_version, weights)
    validation: dict[str, Any] = {"seeds": "-", "images": len(val_items), "note": "held-out part of the labelled folder"}
    if val_set is not None:
        validation["confusion"] = question_confusion(predict(result.model, val_set.images), val_set.target, val_set.mask,
                                                     qids, band)
    training = {"command": "python -m perception.simcnn finetune " + " ".join(sys.argv[2:] if args.argv is None else args.argv),
                "init": f"simcnn:{start.content_hash}", "scenes": [f"labelled folder {args.images}"],
                "train_seeds": "-", "val_seeds": "-", "train_images": len(train_items), "val_images": len(val_items),
                "sim_fingerprint": "-", "epochs": config.epochs, "batch_size": config.batch_size, "lr": config.lr,
                "seed": config.seed, "best_epoch": result.best_epoch, "train_seconds": result.seconds,
                "render_seconds": 0.0, "machine": _machine(), "history": result.history}
    write_card(args.out, _card(model_hash, weights, qids, start.tree_version, band, training=training,
                          validation=validation))
    print(f"wrote {weights} (simcnn:{model_hash}); use it with --backend simcnn:{args.out}")
    return 0


def _scene_seeds(text: str) -> tuple[str, Any]:
    from perception.simcnn.seeds import parse_seed_range

    scene, _, seeds = text.partition(":")
    if not scene or not seeds:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SCENE:START:STOP")
    try:
        return scene, parse_seed_range(seeds)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _parser() -> argparse.ArgumentParser:
    from perception.simcnn.seeds import TEST_SEED_START, TRAIN_SEED_START, VAL_SEED_START, parse_seed_range

    parser = argparse.ArgumentParser(prog="python -m perception.simcnn", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--uncertainty-band", type=float, nargs=2, default=(DEFAULT_BAND.low, DEFAULT_BAND.high),
                       metavar=("LOW", "HIGH"))
        p.add_argument("--threads", type=positive_int, default=None, help="torch threads (default: torch's)")
        p.add_argument("--no-progress", action="store_true", help="no progress bars")

    def sim(p: argparse.ArgumentParser) -> None:
        p.add_argument("--scenes", nargs="*", help="sim scenes (default: every task scene and every ood_* scene)")
        p.add_argument("--cache", type=Path, default=_DEFAULT_CACHE, help="render cache folder")
        p.add_argument("--workers", type=positive_int, default=2, help="render processes")

    def training(p: argparse.ArgumentParser, epochs: int, lr: float) -> None:
        p.add_argument("--epochs", type=positive_int, default=epochs)
        p.add_argument("--lr", type=positive_float, default=lr)
        p.add_argument("--batch-size", type=positive_int, default=32)
        p.add_argument("--seed", type=int, default=0)

    tr = sub.add_parser("train", help="render, train, write weights + model card")
    common(tr)
    sim(tr)
    training(tr, 30, 3e-3)
    tr.add_argument("--train-seeds", type=parse_seed_range,
                    default=parse_seed_range(f"{TRAIN_SEED_START}:{TRAIN_SEED_START + 100}"))
    tr.add_argument("--val-seeds", type=parse_seed_range, default=parse_seed_range(f"{VAL_SEED_START}:{VAL_SEED_START + 20}"))
    tr.add_argument("--out", type=Path, default=_DEFAULT_OUT, help="where the weights and the model card go")
    tr.add_argument("--init", type=Path, default=None, help="start from these weights (a second, fine-tuning stage)")
    tr.add_argument("--extra-train", type=_scene_seeds, action="append", default=[], metavar="SCENE:START:STOP",
                    help="more training seeds of one scene (repeatable), e.g. grasp_soft:1100:1150")
    ev = sub.add_parser("evaluate", help="task accuracy on an unseen seed range, through the backend")
    common(ev)
    sim(ev)
    ev.add_argument("--weights", default=None, help="weights file or folder (default: the committed model)")
    ev.add_argument("--seeds", type=parse_seed_range, default=parse_seed_range(f"{TEST_SEED_START}:{TEST_SEED_START + 20}"))
    ev.add_argument("--update-card", action="store_true", help="record the result as the model card's test figure")
    ft = sub.add_parser("finetune", help="continue training on labelled images (folder + answers JSON)")
    common(ft)
    training(ft, 10, 5e-4)
    ft.add_argument("--images", type=Path, required=True, help="folder of images")
    ft.add_argument("--answers", type=Path, required=True, help="JSON: image name -> {question id: yes|no}")
    ft.add_argument("--init", type=Path, default=None, help="weights to start from (default: the committed model)")
    ft.add_argument("--val-fraction", type=float, default=0.2, help="first fraction of the images (by name) held out")
    ft.add_argument("--out", type=Path, required=True, help="folder for the fine-tuned weights and card")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m perception.simcnn``."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    args = _parser().parse_args(argv)
    args.argv = argv
    return {"train": _cmd_train, "evaluate": _cmd_evaluate, "finetune": _cmd_finetune}[args.command](args)


if __name__ == "__main__":
    raise SystemExit(main())
