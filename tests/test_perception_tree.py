"""The question-tree file: the shipped tree is valid, and every kind of mistake is named by file and node."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from lcm_types.tasks import TaskId
from perception.errors import QuestionTreeError
from perception.tree import DEFAULT_TREE, ChoiceNode, Leaf, QuestionNode, load_question_tree, parse_question_tree

TASK_IDS = {str(t) for t in TaskId}  # the catalogue


@pytest.fixture(scope="module")
def doc() -> dict[str, Any]:
    return json.loads(DEFAULT_TREE.read_text())


def test_shipped_tree_loads_and_covers_every_task_once() -> None:
    tree = load_question_tree()
    assert tree.version and tree.root in tree.nodes
    assert set(tree.task_ids) == TASK_IDS
    assert {leaf.task_id for leaf in tree.leaves()} == TASK_IDS
    assert any(isinstance(n, ChoiceNode) for n in tree.nodes.values()), "some questions are batchable"
    ids = [q.id for q in tree.questions()]
    assert len(ids) == len(set(ids))
    assert all(q.text.endswith("?") for q in tree.questions())
    assert all(isinstance(n, QuestionNode | ChoiceNode | Leaf) for n in tree.nodes.values())


def _node(doc: dict[str, Any], node_id: str) -> dict[str, Any]:
    return next(n for n in doc["nodes"] if n["id"] == node_id)


def _mutations() -> list[tuple[str, Any, str | None, str]]:
    """(name, mutate(doc), node named in the error or None, message fragment)."""

    def set_field(node_id: str, key: str, value: Any) -> Any:
        return lambda d: _node(d, node_id).__setitem__(key, value)

    def drop_field(node_id: str, key: str) -> Any:
        return lambda d: _node(d, node_id).pop(key)

    cup, plate, choice = "leaf_grasp_rigid_cup", "plate_on_table", "right_hand_object"
    egg_label = "gently grasp the fragile egg from the table and lift it"
    return [
        ("wrong schema", lambda d: d.__setitem__("schema", "other"), None, "'schema' must be"),
        ("future version", lambda d: d.__setitem__("schema_version", 2), None, "not supported"),
        ("missing version", lambda d: d.pop("version"), None, "missing field 'version'"),
        ("unknown top key", lambda d: d.__setitem__("extra", 1), None, "unknown field 'extra'"),
        ("bad root", lambda d: d.__setitem__("root", "nope"), None, "root 'nope' is not a node id"),
        ("dangling target", set_field(plate, "yes", "nowhere"), plate, "target 'nowhere' is not a node id"),
        ("missing no", drop_field(plate, "no"), plate, "missing field 'no'"),
        ("bad kind", set_field(plate, "kind", "maybe"), plate, "'kind' must be one of"),
        ("typo key", set_field(plate, "questoin", "x?"), plate, "unknown field 'questoin'"),
        ("no question mark", set_field(plate, "question", "Is there a plate"), plate, "must end with '?'"),
        ("bad predicate op", set_field(plate, "predicate", {"near": "plate"}), plate, "unknown operator 'near'"),
        ("bad hand", set_field("left_hand_holds_object", "predicate", {"held": {"hand": "middle", "kind": "*"}}),
         "left_hand_holds_object", "held.hand"),
        ("unknown task id", set_field(cup, "task_id", "grasp_metal"), cup, "not in task_ids"),
        ("empty label", set_field(cup, "label", " "), cup, "non-empty string"),
        ("reserved label", set_field(cup, "label", "unknown"), cup, "reserved"),
        ("duplicate label", set_field(cup, "label", egg_label), cup, "also the label of"),
        ("shared node", set_field("curved_surface_on_table", "no", plate), "curved_surface_on_table", "already a target"),
        ("cycle", set_field(plate, "no", choice), plate, "already a target"),
        ("loop to root", set_field(plate, "no", "left_hand_holds_object"), plate, "is the root"),
        ("choice with one option", lambda d: _node(d, choice).__setitem__("options", _node(d, choice)["options"][:1]),
         choice, "at least two"),
        ("duplicate option id", lambda d: _node(d, "object_on_table")["options"][1].__setitem__("id", "egg_on_table"),
         "object_on_table", "not unique"),
        ("duplicate node id", lambda d: d["nodes"].append(copy.deepcopy(_node(d, cup))), cup, "duplicate id"),
    ]


@pytest.mark.parametrize("case", _mutations(), ids=[m[0] for m in _mutations()])
def test_invalid_tree_is_rejected_naming_file_and_node(doc: dict[str, Any], case: tuple[str, Any, str | None, str],
                                                       tmp_path: Path) -> None:
    _, mutate, node, fragment = case
    bad = copy.deepcopy(doc)
    mutate(bad)
    path = tmp_path / "tree.json"
    path.write_text(json.dumps(bad))
    with pytest.raises(QuestionTreeError) as info:
        load_question_tree(path)
    err = info.value
    assert err.file == str(path) and str(path) in str(err)
    assert fragment in str(err), str(err)
    if node is not None:
        assert err.node == node, str(err)
        assert repr(node) in str(err)


def test_unreachable_node_and_missing_task_are_rejected(doc: dict[str, Any]) -> None:
    bad = copy.deepcopy(doc)
    _node(bad, "plate_on_table")["yes"] = "unknown"  # leaf_place_single is now orphaned
    with pytest.raises(QuestionTreeError, match="'leaf_place_single': not reachable from the root"):
        parse_question_tree(bad, "t.json")
    bad["nodes"] = [n for n in bad["nodes"] if n["id"] != "leaf_place_single"]
    with pytest.raises(QuestionTreeError, match=r"task ids with no leaf: \['place_single'\]"):
        parse_question_tree(bad, "t.json")


def test_unreadable_or_non_json_file(tmp_path: Path) -> None:
    with pytest.raises(QuestionTreeError, match="cannot read"):
        load_question_tree(tmp_path / "missing.json")
    broken = tmp_path / "broken.json"
    broken.write_text("{ not json")
    with pytest.raises(QuestionTreeError, match=r"broken\.json: not valid JSON"):
        load_question_tree(broken)
