"""retrieval.cli: argument handling, the JSON outputs and the exit codes (tiny embedder injected).

The real model runs through the CLI in test_retrieval_process.py (``serve``); here the slow model
load is replaced so the command paths themselves are tested quickly.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from retrieval import cli
from retrieval.hashing_embedder import HashingEmbedder
from retrieval.loader import RetrieverConfig, load_retriever


@pytest.fixture
def run(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Any:
    def fake_load(config: RetrieverConfig, embedder: Any = None) -> Any:
        return load_retriever(config, embedder=HashingEmbedder())

    monkeypatch.setattr(cli, "load_retriever", fake_load)

    def _run(*argv: str) -> tuple[int, str, str]:
        rc = cli.main([*argv, "--index-dir", str(tmp_path / "index"), "--ood-floor", "0.5"])
        out = capsys.readouterr()
        return rc, out.out, out.err

    return _run


def test_build_then_query_json(run: Any) -> None:
    rc, out, _ = run("build")
    assert rc == 0 and "index rebuilt" in out
    rc, out, _ = run("query", "pick up an egg", "--json")
    assert rc == 0
    doc = json.loads(out)  # exactly one JSON object
    assert doc["task_id"] == "grasp_fragile" and doc["out_of_distribution"] is False
    assert doc["gripper"]["right"]["id"] == "egg" and doc["K"]["right"] == [2.0, 2.0, 2.0]


def test_query_text_output_says_out_of_distribution(run: Any) -> None:
    rc, out, _ = run("query", "zebra quantum saxophone")
    assert rc == 0 and "OUT OF DISTRIBUTION" in out and "must not start a task" in out


def test_eval_json_and_exit_code(run: Any, tmp_path: Path) -> None:
    good = tmp_path / "good.jsonl"
    good.write_text(json.dumps({"text": "pick up an egg", "task_id": "grasp_fragile", "gripper": {"right": "egg"}}) + "\n")
    rc, out, _ = run("eval", str(good), "--json")
    doc = json.loads(out)
    assert rc == 0 and doc["passed"]
    for key in ("n", "stage1_accuracy", "stage2_accuracy", "ood_detected", "ood_total", "false_ood", "cases"):
        assert key in doc
    assert set(doc["cases"][0]) >= {"text", "expected", "got", "scores", "ok"}
    bad = tmp_path / "bad.jsonl"
    bad.write_text(json.dumps({"text": "pick up an egg", "task_id": "place_single"}) + "\n")
    rc, out, _ = run("eval", str(bad))
    assert rc == 1 and "FAILED" in out and "confusion task: place_single -> grasp_fragile" in out


def test_calibrate_prints_a_suggested_floor(run: Any, tmp_path: Path) -> None:
    cases = tmp_path / "cal.jsonl"
    cases.write_text(
        json.dumps({"text": "pick up an egg", "task_id": "grasp_fragile"})
        + "\n"
        + json.dumps({"text": "zebra quantum saxophone", "task_id": None})
        + "\n"
    )
    rc, out, _ = run("calibrate", str(cases), "--json")
    doc = json.loads(out)
    assert rc == 0 and doc["separable"] and doc["ood_max"] < doc["suggested_floor"] < doc["in_distribution_min"]


def test_errors_exit_2_with_one_line(run: Any, tmp_path: Path) -> None:
    bad_db = tmp_path / "imp.json"
    bad_db.write_text('{"schema": "hvlm.impedance_db", "schema_version": 1, "entries": [{"id": "x"}]}')
    rc, _, err = run("query", "pick up an egg", "--impedance-db", str(bad_db))
    assert rc == 2 and err.startswith("retrieval: error: imp.json: entry 'x' (index 0): field 'arms': missing field")
    rc, _, err = run("eval", str(tmp_path / "missing.jsonl"))
    assert rc == 2 and "cannot read" in err
