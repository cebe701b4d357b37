"""The general lexicons of retrieval (pure functions) and their effect on the real model.

* the action class of a request is its first action phrase; state phrases and negated verbs do not
  count; a both-hands marker makes it bimanual; a task entry's class follows from its aliases;
* object synonyms widen a gripper entry's names; off-domain words are found by stem;
* on all-MiniLM-L6-v2: verbs MiniLM ties to no task still retrieve it when an object is named, an
  off-domain request with a task verb is flagged (and never interpolated), a material alone does not
  pass the gripper floor.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from lcm_types.joints import Arm
from retrieval.database import load_gripper_db, load_impedance_db
from retrieval.lexicon import OFF_DOMAIN_WORDS, action_class, entry_action_class, has_any, lexical_text, object_synonyms
from retrieval.retriever import Retriever
from retrieval.st_embedder import SentenceTransformerEmbedder
from retrieval.store import load_or_build


@pytest.mark.parametrize(
    ("text", "cls"),
    [
        ("hoist the mug", "grasp"),
        ("you're holding a tomato, leave it on the board", "place"),
        ("pick up the tomato without squishing it", "grasp"),
        ("squash the ball into the pad", "press"),
        ("prod the banana with a fork", "poke"),
        ("caress the lumpy surface", "surface"),
        ("with both hands put down the bottle and the egg", "bimanual"),
        ("what a lovely day", None),
    ],
)
def test_action_class(text: str, cls: str | None) -> None:
    assert action_class(text) == cls


def test_state_and_negation_are_cut() -> None:
    assert "holding" not in lexical_text("you are holding the egg")
    assert "squishing" not in lexical_text("lift it without squishing it")


def test_entry_classes_follow_the_aliases() -> None:
    classes = {e.id: entry_action_class(e.aliases) for e in load_impedance_db().entries}
    assert classes == {
        "follow_surface": "surface", "apply_pressure": "press", "dual_placement": "bimanual", "tool_poke": "poke",
        "grasp_rigid": "grasp", "grasp_soft": "grasp", "grasp_deformable": "grasp", "grasp_fragile": "grasp",
        "place_single": "place",
    }


def test_synonyms_and_off_domain() -> None:
    assert "drinking vessel" in object_synonyms(("cup", "mug"))
    assert object_synonyms(("stapler",)) == ()
    assert has_any("remind me to call mom", OFF_DOMAIN_WORDS)
    assert not has_any("put the egg on the plate", OFF_DOMAIN_WORDS)


@pytest.fixture(scope="module")
def retriever(tmp_path_factory: pytest.TempPathFactory) -> Retriever:
    embedder = SentenceTransformerEmbedder()
    kb, _ = load_or_build(load_impedance_db(), load_gripper_db(), embedder, tmp_path_factory.mktemp("index"))
    return Retriever(embedder, kb)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("text", "task", "gripper"),
    [
        ("would you scoop up the stoneware mug", "grasp_rigid", "cup"),
        ("deposit the ripe tomato onto the plate", "place_single", "tomato"),
        ("squash the trigger point ball into the pad", "apply_pressure", "massage_ball"),
    ],
)
def test_verbs_minilm_does_not_tie_still_retrieve(retriever: Retriever, text: str, task: str, gripper: str) -> None:
    r = retriever.query(text)
    assert not r.out_of_distribution and r.task_id == task
    right = r.arm(Arm.RIGHT)
    assert right is not None and right.gripper.gripper_id == gripper


@pytest.mark.slow
def test_off_domain_is_flagged_and_never_interpolated(retriever: Retriever) -> None:
    interp = Retriever(retriever.embedder, retriever.kb, options=replace(retriever.options, interpolate=True,
                                                                          interp_floor=-1.0))
    for text in ("press the elevator button", "put the kettle on", "pick a movie for the evening"):
        r = interp.query(text)
        assert r.out_of_distribution and r.is_default and not r.interpolated and r.reason == "off_domain", text


@pytest.mark.slow
def test_a_weak_off_domain_word_does_not_veto_a_structured_request(retriever: Retriever) -> None:
    r = retriever.query("put the cup in the dishwasher")
    assert not r.out_of_distribution and r.task_id == "place_single"
    assert retriever.query("trace the line along the lid with your hand").task_id == "follow_surface"
    assert retriever.query("switch on the oven").reason == "off_domain"


@pytest.mark.slow
def test_a_material_alone_does_not_pass_the_gripper_floor(retriever: Retriever) -> None:
    right = retriever.query("pick up the wooden spoon").arm(Arm.RIGHT)
    assert right is not None and right.gripper.gripper_id is None and right.gripper.below_floor
