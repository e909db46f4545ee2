"""How the headline metrics are shown: label, unit scale and digits (tables and figures)."""

from __future__ import annotations

# metric -> (label, scale applied to the raw value, digits)
SHOWN = {
    "collection_ratio": ("collection ratio", 1.0, 4),
    "bits_per_joule": ("bits per joule", 1.0, 2),
    "energy_used_j": ("energy used (kJ)", 1e-3, 1),
    "data_dropped_bits": ("data dropped (Mbit)", 1e-6, 3),
    "latency_mean_s": ("latency mean (s)", 1.0, 1),
    "latency_p95_s": ("latency p95 (s)", 1.0, 1),
    "depleted": ("depletion failures", 1.0, 0),
}


def label(metric: str) -> str:
    return SHOWN.get(metric, (metric, 1.0, 3))[0]


def scale(metric: str) -> float:
    return SHOWN.get(metric, (metric, 1.0, 3))[1]


def fmt(metric: str, value: float | None, digits: int | None = None) -> str:
    if value is None:
        return "–"
    _, k, nd = SHOWN.get(metric, (metric, 1.0, 3))
    return f"{value * k:,.{nd if digits is None else digits}f}"
