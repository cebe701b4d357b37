"""The data set: labelled images on disk, rendered from the simulator or supplied by a user.

A :class:`LabelledImage` is an image file plus the yes/no answer to some (or all) tree questions.
Two sources give them:

* :func:`render_sim_dataset` renders head-camera frames of ``(scene, seed)`` pairs with the
  simulator (after a 0.2 s settle: the objects at rest), stores them **already
  resized** to the network input (:func:`perception.simcnn.preprocess.resize_image`) as PNG under
  ``<cache>/<sim fingerprint>/<scene>/seed<N>.png`` with a ``.json`` side file (scene, seed,
  answers), and labels every question from ground truth (:mod:`perception.simcnn.labels`). The
  fingerprint hashes the sim sources that decide what an image looks like, so a changed scene
  never reuses stale renders. Frames already on disk are not rendered again.
* :func:`load_labelled_folder` reads a user's folder of images (real camera images, say) and a
  JSON file of answers per image (see its docstring); questions without an answer are masked
  out of the loss, so a partial labelling is enough to fine-tune.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from importlib import resources
from multiprocessing import get_context
from pathlib import Path

import numpy as np
from PIL import Image

from perception.errors import PerceptionError
from perception.simcnn.preprocess import INPUT_HEIGHT, INPUT_WIDTH, resize_image

__all__ = [
    "IMAGE_SUFFIXES",
    "LabelledImage",
    "answer_arrays",
    "keypoint_array",
    "load_image_array",
    "load_labelled_folder",
    "render_sim_dataset",
    "sim_fingerprint",
]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")
_SIM_SOURCES = ("scenes.py", "scene_model.py", "objects.py", "camera.py", "sim.py")
_LABEL_VERSION = "keypoints-1"  # what the side files hold (part of the fingerprint: a new label kind re-renders)
_SETTLE_PERIODS = 10  # 10 x 20 ms, as make eval's retrieval check (the sim bridge's first frame is at t = 0)


@dataclass(frozen=True)
class LabelledImage:
    """One training / evaluation image.

    Attributes:
        path: the image file.
        answers: question id -> True (yes) / False (no); questions not in it are unlabelled.
        scene, seed: where a sim render came from (None for a user's image).
        keypoints: per arm (0 left, 1 right), the pixel (u, v) at the network input size of the
            footprint centre of the object that arm's task acts on; an arm without one is absent;
            None: not labelled (a user's image).
    """

    path: Path
    answers: dict[str, bool]
    scene: str | None = None
    seed: int | None = None
    keypoints: dict[int, tuple[float, float]] | None = None


def sim_fingerprint() -> str:
    """12 hex digits of the SHA-256 of the sim sources that decide what a render looks like."""
    h = hashlib.sha256(_LABEL_VERSION.encode())
    pkg = resources.files("sim_bridge")
    for name in _SIM_SOURCES:
        h.update(name.encode())
        h.update((pkg / name).read_bytes())
    return h.hexdigest()[:12]


def _render_one(job: tuple[str, int, str]) -> tuple[str, int, str]:
    """Worker: render ``(scene, seed)`` into ``out_dir`` (PNG + JSON side file); returns the job."""
    scene, seed, out_dir = job
    os.environ.setdefault("MUJOCO_GL", "egl")
    from perception.localise import CameraView
    from perception.simcnn.labels import scene_answers, scene_keypoints
    from perception.tree import load_question_tree
    from runtime.scene_description import SceneDescription
    from sim_bridge.camera import HeadCamera
    from sim_bridge.sim import G1Sim

    sim = G1Sim(scene, seed)
    for _ in range(_SETTLE_PERIODS):
        sim.advance()
    cam = HeadCamera(sim.model, 640, 480)
    try:
        rgb = cam.render(sim.data)
        view = CameraView(cam.width, cam.height, cam.intrinsics, *cam.optical_pose(sim.data))
    finally:
        cam.close()
    desc = sim.truth.message().scene_description
    tree = load_question_tree()
    scene_desc = SceneDescription.from_json(desc)
    answers = scene_answers(tree, scene_desc)
    folder = Path(out_dir) / scene
    folder.mkdir(parents=True, exist_ok=True)
    png = folder / f"seed{seed}.png"
    resize_image(Image.fromarray(rgb)).save(png)
    tmp = png.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"scene": scene, "seed": seed, "answers": answers, "scene_description": json.loads(desc),
                               "keypoints": scene_keypoints(tree, scene_desc, view)}))
    tmp.replace(png.with_suffix(".json"))  # the side file appears last: a half-written pair is never "cached"
    return job


def render_sim_dataset(scenes: Sequence[str], seeds: Sequence[int], cache_dir: Path, *, workers: int = 1,
                       progress: Callable[[int, int], None] | None = None) -> list[LabelledImage]:
    """Render (or reuse) every ``(scene, seed)`` frame and return them labelled, scene-major order.

    Args:
        scenes: sim scene names (task scenes and ``ood_*`` scenes).
        seeds: variation seeds, the same for every scene.
        cache_dir: root of the render cache (a fingerprint folder is made under it).
        workers: render processes (each has its own EGL context).
        progress: called as ``progress(done, total)`` after each frame.
    """
    out = Path(cache_dir) / sim_fingerprint()
    jobs = [(s, int(n), str(out)) for s in scenes for n in seeds]
    todo = [j for j in jobs if not (out / j[0] / f"seed{j[1]}.json").exists()]
    done = len(jobs) - len(todo)
    if progress:
        progress(done, len(jobs))
    if todo:
        if workers <= 1:
            for j in todo:
                _render_one(j)
                done += 1
                if progress:
                    progress(done, len(jobs))
        else:
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                for _ in pool.map(_render_one, todo, chunksize=4):
                    done += 1
                    if progress:
                        progress(done, len(jobs))
    items = []
    for scene, seed, _ in jobs:
        side = json.loads((out / scene / f"seed{seed}.json").read_text())
        kps = {int(arm): (float(uv[0]), float(uv[1])) for arm, uv in side.get("keypoints", {}).items()}
        items.append(LabelledImage(out / scene / f"seed{seed}.png", {k: bool(v) for k, v in side["answers"].items()},
                                   scene, seed, kps))
    return items


def _answer(value: object, where: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("yes", "no"):
        return value.strip().lower() == "yes"
    raise PerceptionError(f"{where}: answer must be true/false or \"yes\"/\"no\", got {value!r}")


def load_labelled_folder(folder: Path, answers_file: Path, question_ids: Sequence[str]) -> list[LabelledImage]:
    """A user's labelled images, e.g. real head-camera frames for fine-tuning.

    ``answers_file`` is a JSON object: image file name (relative to ``folder``) -> object of
    question id -> ``"yes"`` / ``"no"`` (or true / false). Example::

        {"kitchen_001.png": {"left_hand_holds_object": "no", "right_hand_holds_object": "yes",
                             "right_hand_holds_fork": "yes", "right_hand_holds_massage_ball": "no"}}

    Questions an image has no answer for are left out of its loss.

    Raises:
        PerceptionError: unreadable / malformed answers file, a missing image, an unknown question id.
    """
    try:
        doc = json.loads(Path(answers_file).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PerceptionError(f"cannot read answers file {answers_file}: {exc}") from None
    if not isinstance(doc, dict) or not doc:
        raise PerceptionError(f"{answers_file}: expected a non-empty JSON object: image name -> answers")
    known = set(question_ids)
    items = []
    for name, answers in sorted(doc.items()):
        path = Path(folder) / name
        if not path.is_file():
            raise PerceptionError(f"{answers_file}: image {name!r} is not a file in {folder}")
        if not isinstance(answers, dict) or not answers:
            raise PerceptionError(f"{answers_file}: {name!r}: expected an object of question id -> yes/no")
        unknown = sorted(set(answers) - known)
        if unknown:
            raise PerceptionError(f"{answers_file}: {name!r}: unknown question ids {unknown} (known: {sorted(known)})")
        items.append(LabelledImage(path, {q: _answer(v, f"{answers_file}: {name!r}.{q}") for q, v in answers.items()}))
    return items


def load_image_array(items: Sequence[LabelledImage]) -> np.ndarray:
    """The images of ``items`` resized to the network input, uint8 of shape (N, INPUT_HEIGHT, INPUT_WIDTH, 3)."""
    out = np.empty((len(items), INPUT_HEIGHT, INPUT_WIDTH, 3), np.uint8)
    for i, it in enumerate(items):
        try:
            with Image.open(it.path) as img:
                out[i] = np.asarray(resize_image(img))
        except OSError as exc:
            raise PerceptionError(f"cannot read image {it.path}: {exc}") from None
    return out


def keypoint_array(items: Sequence[LabelledImage], arms: int = 2) -> np.ndarray:
    """Keypoint targets, float32 of shape (N, arms, 2) at the network input size; NaN where an image has none."""
    out = np.full((len(items), arms, 2), np.nan, np.float32)
    for i, it in enumerate(items):
        for arm, uv in (it.keypoints or {}).items():
            if 0 <= arm < arms:
                out[i, arm] = uv
    return out


def answer_arrays(items: Sequence[LabelledImage], question_ids: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """Targets and mask, float32 of shape (N, Q) each: target 1 = yes; mask 1 = the answer is known."""
    target = np.zeros((len(items), len(question_ids)), np.float32)
    mask = np.zeros_like(target)
    for i, it in enumerate(items):
        for j, q in enumerate(question_ids):
            if q in it.answers:
                target[i, j] = float(it.answers[q])
                mask[i, j] = 1.0
    return target, mask
