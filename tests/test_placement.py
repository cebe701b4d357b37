"""The placement sweep: its statistics, its JSON, and a small real run of the same code on Ray."""

from __future__ import annotations

import json
import math

import pytest

from launcher.placement import PlacementRow, run_sweep, summarise, to_json_doc, wilson_interval, write_report


def test_wilson_interval_matches_the_formula_and_its_edges() -> None:
    lo, hi = wilson_interval(95, 100)
    assert lo == pytest.approx(0.8882, abs=1e-3) and hi == pytest.approx(0.9785, abs=1e-3)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0 and 0.69 < lo < 0.73
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and 0.27 < hi < 0.31


def test_the_summary_counts_wrong_tasks_unknowns_and_localisation_errors() -> None:
    rows = [
        PlacementRow("grasp_rigid", 1, "b", task_id_retrieved="grasp_rigid", success=True,
                     localisation_error_cm={"right": 0.4}),
        PlacementRow("grasp_rigid", 2, "b", task_id_retrieved="grasp_rigid", success=False,
                     localisation_error_cm={"right": 2.0}),
        PlacementRow("dual_placement", 1, "b", task_id_retrieved="dual_placement", success=True,
                     localisation_error_cm={"left": 0.2, "right": 0.6}),
        PlacementRow("tool_poke", 1, "b", task_id_retrieved="grasp_soft"),
        PlacementRow("tool_poke", 2, "b", task_id_retrieved=""),
    ]
    s = summarise(rows)
    assert s["rows"] == 5 and s["success"] == 2 and s["success_rate"] == pytest.approx(0.4)
    assert s["wrong_task"] == 1 and s["unknown"] == 1
    assert s["localised_objects"] == 4 and s["localisation_error_cm_median"] == pytest.approx(0.5)
    assert s["per_task"]["grasp_rigid"] == {"success": 1, "total": 2, "success_rate": 0.5}
    lo, hi = s["success_rate_wilson95"]
    assert lo < 0.4 < hi


def test_the_json_has_rows_and_summary_and_no_nan(tmp_path) -> None:  # type: ignore[no-untyped-def]
    doc = to_json_doc([PlacementRow("tool_poke", 1, "b")], backend="b", seeds="1:2")
    text = json.dumps(doc, allow_nan=False)  # raises on NaN
    back = json.loads(text)
    assert set(back) == {"backend", "seeds", "rows", "summary"}
    assert back["summary"]["localisation_error_cm_median"] is None
    files = write_report(tmp_path, doc)
    assert all((tmp_path / name).exists() for name in ("placement.json", "placement.md", "placement.png")), files
    assert "tool_poke seed 1" in (tmp_path / "placement.md").read_text()


@pytest.mark.physics
@pytest.mark.process
@pytest.mark.slow
def test_a_small_sweep_runs_the_whole_chain_on_ray() -> None:
    """One scene, one seed, the scene oracle, one local Ray worker: image → label + positions →
    retrieval → controller → MuJoCo (the oracle's two plates: tests/test_localise.py)."""
    rows = run_sweep(["place_single"], [4200], "oracle", num_cpus=1, progress=False)
    assert [(r.task, r.seed) for r in rows] == [("place_single", 4200)]
    for r in rows:
        assert r.backend == "scene-oracle" and r.task_id_retrieved == r.task, r
        assert r.localisation_error_cm and all(e < 0.05 for e in r.localisation_error_cm.values()), r
        assert r.reason and not r.localisation_reason
        assert all(math.isfinite(v) for pos in r.positions.values() for v in pos)
    assert sorted(rows[0].positions) == ["right"]
