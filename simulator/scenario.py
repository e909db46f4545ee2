"""The Scenario contract and its loader: one validated description of a world, from YAML.

The models live in ``simulator.scenario_model`` (bounds in ``simulator.scenario_limits``), safe
file and YAML reading in ``simulator.scenario_yaml``, loading in ``simulator.scenario_load`` and
the work budget in ``simulator.budget``; this module is the one place to import them from.
"""

from __future__ import annotations

from simulator.scenario_load import field_path, format_validation_error, load_scenario, parse_scenario
from simulator.scenario_model import (
    UAV,
    UGV,
    BurstyTraffic,
    Cell,
    Cluster,
    ConstantTraffic,
    DiurnalTraffic,
    Grid,
    Link,
    Migration,
    Mobile,
    PiecewiseTraffic,
    Platform,
    Radio,
    Relays,
    Reward,
    Scenario,
    ScenarioError,
    Strict,
    Traffic,
)

__all__ = [
    "UAV", "UGV", "BurstyTraffic", "Cell", "Cluster", "ConstantTraffic", "DiurnalTraffic", "Grid", "Link",
    "Migration", "Mobile", "PiecewiseTraffic", "Platform", "Radio", "Relays", "Reward", "Scenario",
    "ScenarioError", "Strict", "Traffic", "field_path", "format_validation_error", "load_scenario",
    "parse_scenario",
]
