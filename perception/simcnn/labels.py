"""Training targets from the simulator's ground truth: one yes/no per tree question.

The answer to each question is its predicate evaluated on the scene description, the same
predicates the scene oracle evaluates (:mod:`perception.predicates`). So the network is trained to
answer from pixels what the oracle answers from ground truth, for *every* question of the tree,
not only those a walk would ask. The keypoint targets are the projected ground-truth footprint
centres of the objects the task is laid out from (:func:`scene_keypoints`).
"""

from __future__ import annotations

import math

import numpy as np

from perception.localise import CameraView, oracle_pick
from perception.simcnn.preprocess import INPUT_HEIGHT, INPUT_WIDTH
from perception.tree import UNKNOWN, Leaf, QuestionNode, QuestionTree
from runtime.scene_description import SceneDescription

__all__ = ["oracle_leaf", "question_ids", "scene_answers", "scene_keypoints"]


def question_ids(tree: QuestionTree) -> list[str]:
    """Every question id of ``tree`` in file order: the network's output order."""
    return [q.id for q in tree.questions()]


def scene_answers(tree: QuestionTree, scene: SceneDescription) -> dict[str, bool]:
    """question id -> True (yes) / False (no) for ``scene``, for every question of ``tree``."""
    return {q.id: bool(q.predicate.evaluate(scene)) for q in tree.questions()}


def oracle_leaf(tree: QuestionTree, scene: SceneDescription) -> Leaf | None:
    """The leaf the tree reaches when every question is answered from ground truth (None: "unknown")."""
    node_id = tree.root
    for _ in range(len(tree.nodes) + 1):  # a validated tree has no cycle; bounded all the same
        if node_id == UNKNOWN:
            return None
        node = tree.nodes[node_id]
        if isinstance(node, Leaf):
            return node
        if isinstance(node, QuestionNode):
            node_id = node.yes if node.question.predicate.evaluate(scene) else node.no
            continue
        yes = [o for o in node.options if o.question.predicate.evaluate(scene)]
        node_id = yes[0].then if len(yes) == 1 else (node.none if not yes else UNKNOWN)
    return None


def scene_keypoints(tree: QuestionTree, scene: SceneDescription, view: CameraView) -> dict[str, list[float]]:
    """Per arm (key ``"0"`` left, ``"1"`` right), the pixel [u, v] at the network input size of the
    footprint centre (x, y of the object, z the table top) of the object the scene's task lays that
    arm out from (its leaf's ``locate``); arms without one, or whose point is off the image, are absent."""
    leaf = oracle_leaf(tree, scene)
    if leaf is None:
        return {}
    out: dict[str, list[float]] = {}
    sx, sy = INPUT_WIDTH / view.width, INPUT_HEIGHT / view.height
    for spec in leaf.locate:
        obj = oracle_pick(spec, scene)
        if obj is None:
            continue
        z = scene.table_top_z if math.isfinite(scene.table_top_z) else obj.position[2]
        u, v = (float(c) for c in view.project(np.array([obj.position[0], obj.position[1], z])))
        if math.isfinite(u) and math.isfinite(v) and view.in_image(u, v):
            out[str(spec.arm)] = [(u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5]
    return out
