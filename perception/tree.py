"""The question tree: hierarchical yes/no questions whose leaves are task labels, loaded from data.

The tree lives in a versioned JSON file (default ``perception/data/question_tree.json``). It is
parsed and validated once at load; every problem raises :class:`QuestionTreeError` naming the file
and the node. Node kinds:

* ``question``: one yes/no question (``question``, ``predicate``) with ``yes`` and ``no`` targets;
* ``choice``: independent questions (``options``: ``id``, ``question``, ``predicate``, ``then``) that a
  backend may answer in one batch; the single option answered yes is followed, ``none`` when all
  are no; more than one yes, or any unknown, ends in the "unknown" label (never a guess);
* ``leaf``: a task ``label`` (what retrieval embeds) and the ``task_id`` it is meant to retrieve.

A target may be the reserved id ``"unknown"``: the tree knows no task for that branch. The tree
must really be a tree: every node but the root is the target of exactly one edge, and every node
is reachable from the root.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Final

from perception.errors import QuestionTreeError
from perception.predicates import Predicate, parse_predicate
from runtime.bounded_json import BoundedInputError, load_json_file

__all__ = [
    "DEFAULT_TREE",
    "SCHEMA",
    "SCHEMA_VERSION",
    "UNKNOWN",
    "ChoiceNode",
    "ChoiceOption",
    "Leaf",
    "Locate",
    "Node",
    "Question",
    "QuestionNode",
    "QuestionTree",
    "load_question_tree",
    "parse_question_tree",
]

SCHEMA: Final = "hvlm.question_tree"
SCHEMA_VERSION: Final = 1
UNKNOWN: Final = "unknown"  # reserved target id and the label published when no task is inferred
DEFAULT_TREE: Final = Path(str(resources.files("perception") / "data" / "question_tree.json"))

_TOP_REQUIRED = {"schema", "schema_version", "version", "root", "task_ids", "nodes"}
_TOP_OPTIONAL = {"comment", "answer_instruction"}
_NODE_KEYS = {
    "question": ({"id", "kind", "question", "predicate", "yes", "no"}, {"comment"}),
    "choice": ({"id", "kind", "options", "none"}, {"comment"}),
    "leaf": ({"id", "kind", "label", "task_id"}, {"comment", "locate"}),
}
_OPTION_KEYS = {"id", "question", "predicate", "then"}


@dataclass(frozen=True)
class Question:
    """One yes/no question: ``id`` (unique in the tree), the ``text`` sent to a VLM, and the
    ``predicate`` the scene oracle evaluates."""

    id: str
    text: str
    predicate: Predicate


@dataclass(frozen=True)
class QuestionNode:
    """Ask ``question``; go to ``yes`` or ``no`` (node ids or :data:`UNKNOWN`)."""

    id: str
    question: Question
    yes: str
    no: str


@dataclass(frozen=True)
class ChoiceOption:
    """One option of a choice node: its question and the target when it is the single yes."""

    question: Question
    then: str


@dataclass(frozen=True)
class ChoiceNode:
    """Ask every option's question (independent: batchable); follow the single yes, else ``none``."""

    id: str
    options: tuple[ChoiceOption, ...]
    none: str


@dataclass(frozen=True)
class Locate:
    """One object a leaf's task is laid out from: the ``arm`` (0 left, 1 right) whose segments act on
    it, its ``object`` kind (e.g. ``"plate"``), and ``side`` (``"left"`` / ``"right"``: of several
    objects of that kind, the one farthest to that side; ``""``: the only one)."""

    arm: int
    object: str
    side: str = ""

    @property
    def words(self) -> str:
        """The object in words, e.g. ``"curved surface"`` (what a VLM is asked to point at)."""
        return self.object.replace("_", " ")


@dataclass(frozen=True)
class Leaf:
    """A task label (what retrieval embeds), the task id it is meant to retrieve (tests only), and
    the objects its task is laid out from (:class:`Locate`, at most one per arm)."""

    id: str
    label: str
    task_id: str
    locate: tuple[Locate, ...] = ()


Node = QuestionNode | ChoiceNode | Leaf


@dataclass(frozen=True)
class QuestionTree:
    """A validated question tree.

    Attributes:
        version: the file's ``version`` string (published as ``question_tree_version``).
        root: id of the first node.
        nodes: every node by id.
        task_ids: the task ids the leaves may name.
        answer_instruction: sentence VLM backends append to each question (e.g. "Answer with yes or no.").
        source: where it was loaded from.
    """

    version: str
    root: str
    nodes: dict[str, Node]
    task_ids: tuple[str, ...]
    answer_instruction: str
    source: str

    def leaves(self) -> list[Leaf]:
        """Every leaf, in file order."""
        return [n for n in self.nodes.values() if isinstance(n, Leaf)]

    def questions(self) -> Iterator[Question]:
        """Every question (question nodes and choice options), in file order."""
        for n in self.nodes.values():
            if isinstance(n, QuestionNode):
                yield n.question
            elif isinstance(n, ChoiceNode):
                yield from (o.question for o in n.options)

    def leaf_for_task(self, task_id: str) -> Leaf:
        """The (first) leaf whose ``task_id`` is ``task_id``.

        Raises:
            KeyError: no leaf names it.
        """
        for leaf in self.leaves():
            if leaf.task_id == task_id:
                return leaf
        raise KeyError(task_id)


def _string(file: str, node: str | None, obj: dict[str, Any], key: str) -> str:
    value = obj[key]
    if not isinstance(value, str) or not value.strip():
        raise QuestionTreeError(file, node, f"field {key!r} must be a non-empty string, got {value!r}")
    return value


def _keys(file: str, node: str | None, obj: Any, required: set[str], optional: set[str]) -> None:
    if not isinstance(obj, dict):
        raise QuestionTreeError(file, node, f"expected a JSON object, got {type(obj).__name__}")
    for key in sorted(required - obj.keys()):
        raise QuestionTreeError(file, node, f"missing field {key!r}")
    for key in sorted(obj.keys() - required - optional):
        raise QuestionTreeError(file, node, f"unknown field {key!r} (allowed: {sorted(required | optional)})")


def _question(file: str, node: str, obj: dict[str, Any], qid: str) -> Question:
    text = _string(file, node, obj, "question")
    if not text.rstrip().endswith("?"):
        raise QuestionTreeError(file, node, f"question {text!r} must end with '?'")
    try:
        predicate = parse_predicate(obj["predicate"])
    except ValueError as exc:
        raise QuestionTreeError(file, node, str(exc)) from None
    return Question(qid, text, predicate)


def _node(file: str, index: int, raw: Any) -> Node:
    where = raw.get("id") if isinstance(raw, dict) and isinstance(raw.get("id"), str) else f"nodes[{index}]"
    if not isinstance(raw, dict):
        raise QuestionTreeError(file, where, f"expected a JSON object, got {type(raw).__name__}")
    kind = raw.get("kind")
    if kind not in _NODE_KEYS:
        raise QuestionTreeError(file, where, f"'kind' must be one of {sorted(_NODE_KEYS)}, got {kind!r}")
    required, optional = _NODE_KEYS[kind]
    _keys(file, where, raw, required, optional)
    node_id = _string(file, where, raw, "id")
    if node_id == UNKNOWN:
        raise QuestionTreeError(file, where, f"{UNKNOWN!r} is a reserved target id")
    if kind == "question":
        return QuestionNode(node_id, _question(file, node_id, raw, node_id),
                            _string(file, node_id, raw, "yes"), _string(file, node_id, raw, "no"))
    if kind == "choice":
        raw_options = raw["options"]
        if not isinstance(raw_options, list) or len(raw_options) < 2:
            raise QuestionTreeError(file, node_id, "'options' must be a list of at least two options")
        options = []
        for j, opt in enumerate(raw_options):
            opt_where = f"{node_id}.options[{j}]"
            _keys(file, opt_where, opt, _OPTION_KEYS, {"comment"})
            qid = _string(file, opt_where, opt, "id")
            options.append(ChoiceOption(_question(file, opt_where, opt, qid), _string(file, opt_where, opt, "then")))
        return ChoiceNode(node_id, tuple(options), _string(file, node_id, raw, "none"))
    return Leaf(node_id, _string(file, node_id, raw, "label"), _string(file, node_id, raw, "task_id"),
                _locate(file, node_id, raw.get("locate", [])))


_ARMS: Final = {"left": 0, "right": 1}
_LOCATE_KEYS: Final = {"arm", "object"}


def _locate(file: str, where: str, raw: Any) -> tuple[Locate, ...]:
    if not isinstance(raw, list) or len(raw) > len(_ARMS):
        raise QuestionTreeError(file, where, f"'locate' must be a list of at most {len(_ARMS)} objects (one per arm)")
    out: list[Locate] = []
    for j, item in enumerate(raw):
        at = f"{where}.locate[{j}]"
        _keys(file, at, item, _LOCATE_KEYS, {"side", "comment"})
        arm, obj, side = item["arm"], item["object"], item.get("side", "")
        if arm not in _ARMS:
            raise QuestionTreeError(file, at, f"'arm' must be one of {sorted(_ARMS)}, got {arm!r}")
        if not isinstance(obj, str) or not obj or not obj.replace("_", "").isalnum():
            raise QuestionTreeError(file, at, f"'object' must be an object kind (letters, digits, _), got {obj!r}")
        if side not in ("", *_ARMS):
            raise QuestionTreeError(file, at, f"'side' must be 'left', 'right' or absent, got {side!r}")
        if any(o.arm == _ARMS[arm] for o in out):
            raise QuestionTreeError(file, at, f"two objects for the {arm} arm")
        out.append(Locate(_ARMS[arm], obj, side))
    return tuple(out)


def _targets(node: Node) -> list[str]:
    if isinstance(node, QuestionNode):
        return [node.yes, node.no]
    if isinstance(node, ChoiceNode):
        return [*(o.then for o in node.options), node.none]
    return []


def parse_question_tree(doc: Any, source: str = "<memory>") -> QuestionTree:
    """Validate a decoded tree document and build the :class:`QuestionTree`.

    Raises:
        QuestionTreeError: wrong schema/version, a malformed node, a duplicate id, a dangling or
            shared target, an unreachable node, a leaf whose ``task_id`` is not in ``task_ids``, a
            task id with no leaf, or a duplicate label.
    """
    version, root, task_ids, instruction = _header(source, doc)
    nodes = _collect_nodes(source, doc["nodes"])
    if root not in nodes:
        raise QuestionTreeError(source, None, f"root {root!r} is not a node id")
    _check_edges(source, nodes, root)
    _check_reachable(source, nodes, root)
    _check_leaves(source, nodes, task_ids)
    return QuestionTree(version, root, nodes, tuple(task_ids), instruction, source)


def _header(source: str, doc: Any) -> tuple[str, str, list[str], str]:
    """The top-level fields: version, root, task ids, answer instruction (``nodes`` checked to be a list)."""
    _keys(source, None, doc, _TOP_REQUIRED, _TOP_OPTIONAL)
    if doc["schema"] != SCHEMA:
        raise QuestionTreeError(source, None, f"'schema' must be {SCHEMA!r}, got {doc['schema']!r}")
    if doc["schema_version"] != SCHEMA_VERSION:
        raise QuestionTreeError(source, None,
                                f"'schema_version' {doc['schema_version']!r} is not supported (expected {SCHEMA_VERSION})")
    version = _string(source, None, doc, "version")
    root = _string(source, None, doc, "root")
    task_ids = doc["task_ids"]
    if not isinstance(task_ids, list) or not task_ids or not all(isinstance(t, str) and t for t in task_ids):
        raise QuestionTreeError(source, None, "'task_ids' must be a non-empty list of strings")
    instruction = doc.get("answer_instruction", "")
    if not isinstance(instruction, str):
        raise QuestionTreeError(source, None, "'answer_instruction' must be a string")
    if not isinstance(doc["nodes"], list) or not doc["nodes"]:
        raise QuestionTreeError(source, None, "'nodes' must be a non-empty list")
    return version, root, task_ids, instruction


def _collect_nodes(source: str, raw_nodes: list[Any]) -> dict[str, Node]:
    """Every node by id; node ids and choice-option ids unique together (and never the reserved id)."""
    nodes: dict[str, Node] = {}
    question_ids: set[str] = set()
    for i, raw in enumerate(raw_nodes):
        node = _node(source, i, raw)
        if node.id in nodes or node.id in question_ids:
            raise QuestionTreeError(source, node.id, "duplicate id")
        nodes[node.id] = node
        if isinstance(node, ChoiceNode):
            for opt in node.options:
                qid = opt.question.id
                if qid in nodes or qid in question_ids or qid == UNKNOWN:
                    raise QuestionTreeError(source, node.id, f"option id {qid!r} is not unique (or reserved)")
                question_ids.add(qid)
    clash = question_ids & nodes.keys()
    if clash:
        raise QuestionTreeError(source, sorted(clash)[0], "id used both by a node and by a choice option")
    return nodes


def _check_edges(source: str, nodes: dict[str, Node], root: str) -> None:
    """Every target is a node (or the reserved id), never the root, and the target of one edge only."""
    parents: dict[str, str] = {}
    for node in nodes.values():
        for target in _targets(node):
            if target == UNKNOWN:
                continue
            if target not in nodes:
                raise QuestionTreeError(source, node.id, f"target {target!r} is not a node id (or {UNKNOWN!r})")
            if target == root:
                raise QuestionTreeError(source, node.id, f"target {target!r} is the root: the tree has a cycle")
            if target in parents or target == node.id:
                owner = parents.get(target, node.id)
                raise QuestionTreeError(source, node.id, f"target {target!r} is already a target of {owner!r}: "
                                        "a tree must not share nodes or loop")
            parents[target] = node.id


def _check_reachable(source: str, nodes: dict[str, Node], root: str) -> None:
    """Every node is reached from the root (with one parent per node and the root parentless, this
    also rules out cycles)."""
    reached: set[str] = set()
    stack = [root]
    while stack:
        nid = stack.pop()
        if nid in reached:
            raise QuestionTreeError(source, nid, "reached twice: the tree has a cycle")
        reached.add(nid)
        stack.extend(t for t in _targets(nodes[nid]) if t != UNKNOWN)
    for nid in nodes:
        if nid not in reached:
            raise QuestionTreeError(source, nid, "not reachable from the root")


def _check_leaves(source: str, nodes: dict[str, Node], task_ids: list[str]) -> None:
    """Each leaf names a known task id with a label of its own; each task id has a leaf."""
    known = set(task_ids)
    labels: dict[str, str] = {}
    for leaf in (n for n in nodes.values() if isinstance(n, Leaf)):
        if leaf.task_id not in known:
            raise QuestionTreeError(source, leaf.id, f"task_id {leaf.task_id!r} is not in task_ids {sorted(known)}")
        if leaf.label.strip().lower() == UNKNOWN:
            raise QuestionTreeError(source, leaf.id, f"label {UNKNOWN!r} is reserved")
        if leaf.label in labels:
            raise QuestionTreeError(source, leaf.id, f"label {leaf.label!r} is also the label of {labels[leaf.label]!r}")
        labels[leaf.label] = leaf.id
    missing = known - {n.task_id for n in nodes.values() if isinstance(n, Leaf)}
    if missing:
        raise QuestionTreeError(source, None, f"task ids with no leaf: {sorted(missing)}")


def load_question_tree(path: str | Path = DEFAULT_TREE) -> QuestionTree:
    """Load and validate the tree file at ``path`` (default: the packaged tree).

    Raises:
        QuestionTreeError: the file is missing, not JSON, or invalid (see :func:`parse_question_tree`).
    """
    path = Path(path)
    try:  # bounded: size, UTF-8, nesting, numbers, duplicate keys (runtime.bounded_json)
        doc = load_json_file(path)
    except BoundedInputError as exc:
        raise QuestionTreeError(str(path), exc.field, exc.reason) from None
    return parse_question_tree(doc, str(path))
