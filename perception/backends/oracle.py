"""The scene oracle: answers each question from the simulator's ground truth, not from the image.

This is the offline default for sim and CI, where no VLM weights exist. It is named
``"scene-oracle"``, sets ``is_oracle = True`` (published in every ``task_label_t``), prefixes
every raw answer with ``[ORACLE]`` and logs a warning when it is created, so that no figure
produced with it can be mistaken for VLM accuracy. It exposes no probability (-1): a ground-truth
lookup is not a model confidence. Its object positions (:meth:`SceneOracleBackend.locate`) are the
ground truth too, flagged the same way (``object_estimate_t.is_oracle``).
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

from perception.answer_parsing import Answer
from perception.backends.base import NO_PROBABILITY, Backend, BackendAnswer, Observation, elapsed_ms_since
from perception.errors import BackendError
from perception.localise import Localisation, ObjectEstimate, describe_missing, oracle_pick
from perception.tree import Leaf, Question

__all__ = ["ORACLE_NAME", "ORACLE_WARNING", "SceneOracleBackend"]

ORACLE_NAME = "scene-oracle"
ORACLE_WARNING = (
    "SCENE ORACLE: answers come from the simulator's ground-truth scene description, NOT from the image. "
    "Labels produced this way say nothing about VLM accuracy (task_label_t.is_oracle = true)."
)
_log = logging.getLogger(__name__)


class SceneOracleBackend(Backend):
    """Evaluates each question's predicate on ``observation.scene``."""

    name = ORACLE_NAME
    is_oracle = True

    def __init__(self) -> None:
        _log.warning(ORACLE_WARNING)

    def ask(self, observation: Observation, question: Question, instruction: str = "") -> BackendAnswer:
        """Answer from the scene description (``instruction`` is ignored).

        Raises:
            BackendError: the observation has no scene description.
        """
        t0 = time.perf_counter()
        if observation.scene is None:
            raise BackendError(f"{ORACLE_NAME}: no scene description to answer {question.id!r} "
                               "(needs SIM_GROUND_TRUTH or --scene-description)")
        value = question.predicate.evaluate(observation.scene)
        raw = f"[ORACLE] {'yes' if value else 'no'} ({question.predicate.describe()})"
        return BackendAnswer(Answer.YES if value else Answer.NO, raw, NO_PROBABILITY, elapsed_ms_since(t0))

    def locate(self, observation: Observation, leaf: Leaf) -> Localisation:
        """The objects' ground-truth footprint centres (x, y of the body, z the table top), flagged as an
        oracle (``is_oracle``, method ``"scene-oracle"``, uncertainty 0); the pixel is their projection
        when the observation has a camera, else (-1, -1)."""
        scene = observation.scene
        if scene is None:
            return Localisation((), f"{ORACLE_NAME}: no scene description to localise from")
        found = []
        for spec in leaf.locate:
            obj = oracle_pick(spec, scene)
            if obj is None:
                continue
            z = scene.table_top_z if math.isfinite(scene.table_top_z) else obj.position[2]
            point = np.array([obj.position[0], obj.position[1], z])
            pixel = (-1.0, -1.0)
            if observation.camera is not None:
                uv = observation.camera.project(point)
                if np.all(np.isfinite(uv)):
                    pixel = (float(uv[0]), float(uv[1]))
            found.append(ObjectEstimate(spec.arm, spec.object, (float(point[0]), float(point[1]), float(z)), pixel,
                                        NO_PROBABILITY, 0.0, ORACLE_NAME, is_oracle=True))
        return Localisation(tuple(found), describe_missing(leaf.locate, found))
