"""Ground-truth contact aggregation (pure) and the entity resolution on a real scene."""

from __future__ import annotations

import numpy as np

from sim_bridge.contacts import ContactRecord, aggregate_contacts, max_normal_force_on
from sim_bridge.sim import G1Sim


def _rec(a: str, b: str, bodies: tuple[int, int], f: list[float], n: float) -> ContactRecord:
    return ContactRecord(a, b, bodies[0], bodies[1], np.array(f), n, np.array([0.0, 0.0, float(n)]))


def test_aggregate_sums_per_pair_orders_hands_first_and_flips_the_force() -> None:
    recs = [_rec("egg", "right_hand", (5, 9), [0.0, 2.0, 0.0], 2.0),
            _rec("right_hand", "egg", (10, 5), [0.0, 3.0, 0.0], 3.0),
            _rec("egg", "table", (5, 0), [0.0, 0.0, 0.6], 0.6),
            _rec("robot", "robot", (1, 2), [1.0, 0.0, 0.0], 1.0)]
    agg = aggregate_contacts(recs)
    assert [(c.body_a, c.body_b) for c in agg] == [("right_hand", "egg"), ("egg", "table")]
    np.testing.assert_allclose(agg[0].force, [0.0, 1.0, 0.0])  # -2 (flipped) + 3
    assert agg[0].normal_force == 5.0
    np.testing.assert_allclose(agg[0].position, [0.0, 0.0, 2.5])
    # Two jaws (bodies 9 and 10) squeezing the egg: the squeeze is the larger per-body force, not the sum.
    assert max_normal_force_on(recs, 5) == 3.0


def test_resting_object_is_pushed_up_by_the_table() -> None:
    sim = G1Sim("grasp_rigid", 0)
    for _ in range(10):
        sim.advance()
    gt = sim.ground_truth()
    target = sim.variation.target
    on_table = next(c for c in gt.contacts if (c.body_a, c.body_b) == (target, "table"))
    mass = sim.model.body_subtreemass[sim.model.body(target).id]
    assert abs(on_table.force[2] - mass * 9.81) < 0.05 * mass * 9.81
    assert gt.hand_contact_force == [0.0, 0.0]
    assert {o.name for o in gt.objects} == {o.name for o in sim.variation.objects}


def test_contacts_filtered_by_geoms_are_exactly_the_unfiltered_ones_touching_them() -> None:
    sim = G1Sim("grasp_rigid", 0)
    for _ in range(10):
        sim.advance()
    everything = sim.contact_records()
    assert len(everything) >= 2  # the objects rest on the table
    target = sim.variation.target
    geoms = set(sim._object_geoms[target])
    body = sim.model.body(target).id
    kept = sim.contact_records(geoms)
    want = [r for r in everything if body in (r.body_a, r.body_b)]
    assert kept and len(kept) < len(everything)
    assert [(r.entity_a, r.entity_b, r.body_a, r.body_b, r.normal_force) for r in kept] == \
        [(r.entity_a, r.entity_b, r.body_a, r.body_b, r.normal_force) for r in want]
    for a, b in zip(kept, want, strict=True):
        assert a.force_on_a.tobytes() == b.force_on_a.tobytes() and a.position.tobytes() == b.position.tobytes()
    assert sim.contact_records(set()) == []
