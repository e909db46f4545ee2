"""Per-episode metrics (the keys of metrics.json) computed from a finished Simulation."""

from __future__ import annotations

import numpy as np

from simulator.energy import rx_energy_j
from simulator.model import Simulation

HEADLINE = (
    "collection_ratio",
    "bits_per_joule",
    "energy_used_j",
    "data_dropped_bits",
    "latency_mean_s",
    "latency_p95_s",
    "depleted",
)


def _r(x: float, nd: int = 6) -> float:
    """Round for a stable, readable JSON (values are deterministic anyway)."""
    return float(round(float(x), nd))


def episode_metrics(sim: Simulation) -> dict:
    bank = sim.bank
    generated = bank.generated_bits()
    gen, col = int(generated.sum()), int(bank.collected_bits.sum())
    drop, buf = bank.dropped_total_bits, bank.buffered_total_bits
    lat = np.concatenate(bank.latencies) if bank.latencies else np.zeros(0)
    packets = bank.received_packets()
    relay_rx = rx_energy_j(sim.scenario.radio, float((packets * bank.packet_bits).sum()))
    per_relay = [
        {
            "id": k,
            "cell": list(map(int, sim.relay_cells[k])),
            "generated_bits": int(generated[k]),
            "collected_bits": int(bank.collected_bits[k]),
            "dropped_bits": int(bank.dropped_bits[k]),
            "buffered_bits": int(bank.buffered_bits[k]),
            "visits": int(sim.visits[k]),
            "collections": int(sim.collections[k]),
        }
        for k in range(bank.count)
    ]
    return {
        "scenario": sim.scenario.name,
        "seed": sim.scenario.seed,
        "data_generated_bits": gen,
        "data_collected_bits": col,
        "data_dropped_bits": drop,
        "data_buffered_bits": buf,
        "collection_ratio": _r(col / gen if gen else 0.0),
        "energy_used_j": _r(sim.energy_used_j, 3),
        "bits_per_joule": _r(col / sim.energy_used_j if sim.energy_used_j > 0 else 0.0),
        # No packet delivered: no latency (null), rather than a flattering 0.
        "latency_mean_s": _r(lat.mean(), 3) if len(lat) else None,
        "latency_p95_s": _r(np.percentile(lat, 95), 3) if len(lat) else None,
        "packets_delivered": int(len(lat)),
        "recharges": sim.recharges,
        "recharge_time_s": _r(sim.recharge_time_s, 3),
        "distance_m": _r(sim.distance_m, 3),
        "depleted": sim.depleted,
        "total_reward": _r(sim.total_reward),
        "slots": sim.slots,
        "refused_moves": sim.refused_moves,
        "end_time_s": _r(sim.end_time_s if sim.end_time_s is not None else sim.env.now, 3),
        "final_energy_j": _r(sim.energy_j, 3),
        "migrations": int((sim.plan.switch_time <= (sim.end_time_s or sim.env.now)).sum()),
        "node_radio_energy_j": _r(bank.received_node_energy_j()),
        "relay_radio_energy_j": _r(relay_rx + sim.relay_tx_j),
        "mobile_rx_energy_j": _r(sim.mobile_rx_j),
        "relays": per_relay,
    }
