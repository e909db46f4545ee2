"""The quality-floor check used to select dqn-target models (simulator.app.evaluate --floor)."""

from __future__ import annotations

from simulator.app.evaluate import floor_report


def _rows(model_bits: list[float], model_collection: float) -> list[dict]:
    rows = []
    for seed, bits in zip((1, 2, 3), model_bits):
        for planner, b, c, m in (("greedy", 10.0, 0.99, None), ("tsp", 9.0, 0.97, None),
                                 ("dqn-target", bits, model_collection, "m")):
            rows.append({"scenario": "s", "planner": planner, "seed": seed, "model": m,
                         "bits_per_joule": b, "collection_ratio": c, "depleted": False})
    return rows


def test_floor_passes_only_above_both_on_every_seed_and_within_two_points():
    assert floor_report(_rows([12, 11, 10.5], 0.975), ["m"], ["s"])[0].startswith("PASS")
    assert floor_report(_rows([12, 11, 9.5], 0.99), ["m"], ["s"])[0].startswith("fail")  # one seed below greedy
    assert floor_report(_rows([30, 30, 30], 0.969), ["m"], ["s"])[0].startswith("fail")  # 2.1 points below
