"""Command line: ``python -m perception serve|infer|tiny-vlm``.

* ``serve --backend oracle|molmo[:SOURCE]|local:FOLDER [--once] [--min-interval S]``: subscribe
  HEAD_CAMERA_RGB (and SIM_GROUND_TRUTH for the oracle), publish TASK_LABEL.
* ``infer IMAGE.png --backend ... [--scene-description FILE.json] [--json]``: one image file.
* ``tiny-vlm DIR``: write a tiny random LLaVA folder (for smoke runs of ``--backend local:DIR``).

Exit codes: 0 ok, 2 bad arguments/input, 3 backend unavailable here (e.g. no GPU, no weights).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path

from perception.errors import BackendUnavailableError, PerceptionError
from perception.tree import DEFAULT_TREE

__all__ = ["main"]

_log = logging.getLogger("perception")


def _backend_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backend", default="oracle",
                   help="oracle (scene ground truth, sim/CI default) | molmo (weights in $HVLM_MOLMO_PATH) | "
                        "molmo:FOLDER_OR_REPO | local:FOLDER (any AutoModelForImageTextToText folder)")
    p.add_argument("--allow-hub", action="store_true", help="molmo: allow a hub repo id (never implied)")
    p.add_argument("--device", default="auto", help="auto | cpu | cuda[:N]")
    p.add_argument("--max-new-tokens", type=int, default=None, help="VLM generation length")
    p.add_argument("--tree", type=Path, default=DEFAULT_TREE, help="question-tree JSON file")
    p.add_argument("--log-level", default="INFO")


def _print_result(result: object, as_json: bool) -> None:
    from perception.infer import InferenceResult

    assert isinstance(result, InferenceResult)
    if as_json:
        print(json.dumps(result.to_dict(), indent=2))
        return
    oracle = "  [ORACLE: answers read from simulator ground truth, not from the image]" if result.is_oracle else ""
    print(f"backend: {result.backend}{oracle}")
    print(f"tree:    {result.tree_version}")
    for i, s in enumerate(result.trace, 1):
        p = f"{s.probability:.3f}" if s.probability >= 0 else "  -  "
        print(f"  {i:2d}. [{s.question_id}] {s.question}")
        print(f"      -> {s.answer.name:<7} p(yes)={p}  {s.elapsed_ms:8.3f} ms  raw={s.raw_answer!r}")
    where = f"leaf {result.leaf_id}, task {result.task_id}" if result.leaf_id else result.unknown_reason
    print(f"label:   {result.label!r}  ({where})")
    print(f"time:    {result.inference_ms:.3f} ms")


def _cmd_infer(args: argparse.Namespace) -> int:
    from PIL import Image

    from perception.backends import Observation, make_backend
    from perception.infer import infer_task
    from perception.scene_description import parse_scene_description
    from perception.tree import load_question_tree

    tree = load_question_tree(args.tree)
    try:
        with Image.open(args.image) as img:
            image = img.convert("RGB")
    except (OSError, ValueError) as exc:
        print(f"perception infer: cannot read image {args.image}: {exc}", file=sys.stderr)
        return 2
    scene = None
    if args.scene_description is not None:
        try:
            scene = parse_scene_description(Path(args.scene_description).read_text(encoding="utf-8"))
        except OSError as exc:
            print(f"perception infer: cannot read {args.scene_description}: {exc}", file=sys.stderr)
            return 2
    backend = make_backend(args.backend, allow_hub=args.allow_hub, device=args.device, max_new_tokens=args.max_new_tokens)
    if backend.is_oracle and scene is None:
        print("perception infer: the scene oracle answers from a scene description: pass --scene-description FILE.json",
              file=sys.stderr)
        return 2
    result = infer_task(tree, backend, Observation(image, scene))
    _print_result(result, args.json)
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    from lcm_types.bus import open_lcm
    from lcm_types.errors import LcmBusError
    from perception.backends import make_backend
    from perception.node import PerceptionNode
    from perception.tree import load_question_tree

    tree = load_question_tree(args.tree)
    backend = make_backend(args.backend, allow_hub=args.allow_hub, device=args.device, max_new_tokens=args.max_new_tokens)
    try:
        lc = open_lcm()
    except LcmBusError as exc:
        print(f"perception serve: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    node = PerceptionNode(lc, tree, backend, once=args.once, min_interval_s=args.min_interval)
    _log.info("ready: backend %s%s, tree %s; subscribed %s%s", backend.name, " (ORACLE)" if backend.is_oracle else "",
              tree.version, "HEAD_CAMERA_RGB", " + SIM_GROUND_TRUTH" if backend.is_oracle else "")
    print("READY", flush=True)
    stats = node.run(stop)
    _log.info("stopped: %s", stats)
    return 0


def _cmd_tiny_vlm(args: argparse.Namespace) -> int:
    from perception.tiny_vlm import build_tiny_vlm

    out = build_tiny_vlm(args.dir, chat_template=not args.no_chat_template)
    print(f"wrote a tiny RANDOM LLaVA model to {out} (answers are meaningless; for smoke tests of --backend local:{out})")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m perception``."""
    parser = argparse.ArgumentParser(prog="python -m perception", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="subscribe HEAD_CAMERA_RGB, publish TASK_LABEL")
    _backend_args(serve)
    serve.add_argument("--once", action="store_true", help="infer on the first usable frame, publish, exit")
    serve.add_argument("--min-interval", type=float, default=0.0,
                       help="[s] drop frames sooner than this after the last accepted one")
    infer = sub.add_parser("infer", help="run the tree on an image file")
    infer.add_argument("image", type=Path)
    _backend_args(infer)
    infer.add_argument("--scene-description", type=Path, default=None, help="scene description JSON file (oracle)")
    infer.add_argument("--json", action="store_true", help="print the result as JSON")
    tiny = sub.add_parser("tiny-vlm", help="write a tiny random LLaVA model folder")
    tiny.add_argument("dir", type=Path)
    tiny.add_argument("--no-chat-template", action="store_true")
    tiny.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    logging.basicConfig(level=args.log_level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return {"serve": _cmd_serve, "infer": _cmd_infer, "tiny-vlm": _cmd_tiny_vlm}[args.command](args)
    except BackendUnavailableError as exc:
        print(f"perception: {exc}", file=sys.stderr)
        return 3
    except PerceptionError as exc:
        print(f"perception: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
