"""The backend interface: answer one yes/no question about one observation.

A backend is anything that implements :meth:`Backend.ask` (and, where it can do better than a
loop, :meth:`Backend.ask_batch` for independent questions; where it can locate an object in the
image, :meth:`Backend.point`). VLM backends read the image and the question text; the scene oracle
reads the simulator's scene description and the question's predicate. Every answer carries the raw
text verbatim, the parsed answer, the yes-probability where the backend exposes one (else -1) and
the wall time spent on it.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

from PIL import Image

from perception.answer_parsing import Answer
from perception.errors import BackendError, PointingError
from perception.localise import CameraView, Localisation, from_surface_pixel
from perception.pointing import PointAnswer, to_pixel
from perception.tree import Leaf, Question
from runtime.scene_description import SceneDescription

__all__ = ["NO_PROBABILITY", "POINTING_SIGMA_M", "Backend", "BackendAnswer", "Observation", "elapsed_ms_since"]

NO_PROBABILITY = -1.0  # published when a backend exposes no probability
# [m] 1-sigma position error of a pointing answer's depth point: it lies on the object's visible
# surface, up to the object's radius (a few cm) toward the camera from its centre.
POINTING_SIGMA_M = 0.015


@dataclass(frozen=True)
class Observation:
    """What the tree is run on.

    Attributes:
        image: the RGB camera image, or None (the oracle does not need one).
        scene: the simulator's scene description, or None (VLM backends ignore it).
        utime: [us] camera utime of the image, -1 for an image file.
        seq: camera frame seq, -1 for an image file.
        camera: the frame's camera (intrinsics, pose in the world, aligned depth), or None: objects
            cannot be localised then (perception.localise).
    """

    image: Image.Image | None
    scene: SceneDescription | None = None
    utime: int = -1
    seq: int = -1
    camera: CameraView | None = None


@dataclass(frozen=True)
class BackendAnswer:
    """One answer.

    Attributes:
        answer: parsed YES / NO / UNKNOWN.
        raw_text: what the backend produced, verbatim (for a VLM: the new tokens, decoded).
        probability: [0, 1] probability of "yes" where exposed, else :data:`NO_PROBABILITY`.
        elapsed_ms: [ms] wall time of this question (a batch's time is split evenly over its questions).
    """

    answer: Answer
    raw_text: str
    probability: float = NO_PROBABILITY
    elapsed_ms: float = 0.0


class Backend(ABC):
    """Answers yes/no questions about an observation.

    Attributes:
        name: published in ``task_label_t.backend``, e.g. ``"scene-oracle"``.
        is_oracle: True when answers come from simulator ground truth, not from the image.
    """

    name: str = "backend"
    is_oracle: bool = False

    @abstractmethod
    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        """Answer ``question`` about ``observation``.

        Args:
            observation: the image (and, for the oracle, the scene description).
            question: the tree question (text for a VLM, predicate for the oracle).
            instruction: sentence appended to the question text for a VLM (the tree's ``answer_instruction``).

        Raises:
            BackendError: the backend could not answer (the inference then ends as "unknown").
        """

    def ask_batch(self, observation: Observation, questions: Sequence[Question], instruction: str = "") -> list[BackendAnswer]:
        """Answer independent questions about the same observation (default: one :meth:`ask` each).

        Backends that can run several prompts in one forward pass override this.
        """
        return [self.ask(observation, q, instruction) for q in questions]

    def point(self, image: Image.Image, object_words: str) -> PointAnswer:
        """Locate an object in the image (default: this backend cannot; a pointing VLM overrides this).

        Args:
            image: the RGB camera image.
            object_words: what to point to, e.g. ``"red cup"`` (see :func:`perception.pointing.point_prompt`).

        Returns:
            The parsed point(s), percentages of the image width and height.

        Raises:
            BackendError: always here: this backend cannot point.
            PointingError: (overrides) the answer is not one well-formed point element, e.g. a prose refusal.
        """
        raise BackendError(f"backend {self.name} cannot point")

    def locate(self, observation: Observation, leaf: Leaf) -> Localisation:
        """Where the objects ``leaf``'s task is laid out from are (:mod:`perception.localise`).

        The default asks :meth:`point` for each object (a pointing VLM) and takes the depth's point
        at the answer's pixel; a backend that cannot point localises nothing (the reason says why).

        Raises:
            BackendError: the backend failed (the inference keeps its label; the reason is published).
        """
        if not leaf.locate:
            return Localisation()
        if observation.image is None or observation.camera is None:
            return Localisation((), "no image with a camera pose and depth (HEAD_CAMERA_DEPTH) to localise from")
        found, reasons = [], []
        width, height = observation.image.size
        for spec in leaf.locate:
            try:
                answer = self.point(observation.image, spec.words)
            except PointingError as exc:
                reasons.append(f"{spec.words}: {exc}")
                continue
            u, v = to_pixel(answer.points[0], width, height)
            cam = observation.camera
            u, v = (u + 0.5) * cam.width / width - 0.5, (v + 0.5) * cam.height / height - 0.5
            est, why = from_surface_pixel(spec, u, v, cam, sigma_m=POINTING_SIGMA_M, method=f"{self.name}-point+depth")
            if est is None:
                reasons.append(why)
            else:
                found.append(est)
        return Localisation(tuple(found), "; ".join(reasons))

    def close(self) -> None:  # noqa: B027 - optional hook, most backends hold nothing
        """Release what the backend holds (GPU memory); the default does nothing."""


def elapsed_ms_since(t0: float) -> float:
    """[ms] since ``t0`` (a :func:`time.perf_counter` value)."""
    return (time.perf_counter() - t0) * 1e3
