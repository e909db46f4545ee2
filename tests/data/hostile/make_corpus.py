"""Write the hostile scenario corpus (tests/test_hostile_scenarios.py reads the files).

Each file starts with ``# expect: TEXT`` (the error must contain TEXT and exit 2) or
``# expect: ok`` (it must run and write strict JSON). Run from anywhere:
``python tests/data/hostile/make_corpus.py``; the files are committed, this only regenerates them.
"""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

HERE = Path(__file__).parent

BASE = {
    "name": "hostile",
    "seed": 1,
    "horizon_s": 600,
    "grid": {"size": 10, "cell_m": 100},
    "clusters": [{"relay": [3, 3], "nodes": 5, "radius_m": 100, "traffic": {"profile": "constant", "rate": 0.01}}],
    "relays": {"buffer_bits": 100000},
    "link": {"rate_bps": 250000, "range_cells": 1},
    "mobile": {"platform": {"type": "uav", "speed_mps": 10}, "battery_j": 360000, "start": [0, 0], "recharge_power_w": 400},
    "safe_spots": [[0, 0]],
    "reward": {"data_threshold_bits": 50000, "energy_threshold_j": 1300},
}
BURSTY = {"profile": "bursty", "base_rate": 0.001, "burst_rate": 0.1, "mean_on_s": 900, "mean_off_s": 3600}


def at(data: dict, path: str, value) -> dict:
    """A copy of ``data`` with the dotted ``path`` (``clusters.0.nodes``) set to ``value``."""
    out = copy.deepcopy(data)
    node, keys = out, path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


def dump(data) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=10_000)


def edit(*pairs) -> str:
    data = BASE
    for path, value in zip(pairs[::2], pairs[1::2]):
        data = at(data, path, value)
    return dump(data)


def replace(old: str, new: str) -> str:
    text = dump(BASE)
    assert old in text, old
    return text.replace(old, new, 1)


def big_world(**changes) -> dict:
    data = copy.deepcopy(BASE)
    for path, value in changes.items():
        data = at(data, path.replace("__", "."), value)
    return data


def billion_laughs() -> str:
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    prev = "a"
    for name in "bcdefghi":
        lines.append(f"{name}: &{name} [" + ", ".join([f"*{prev}"] * 9) + "]")
        prev = name
    return "\n".join(lines) + "\nname: *i\n"


CASES: dict[str, tuple[str, str]] = {
    # --- non-finite numbers
    "inf_horizon": ("finite number", replace("horizon_s: 600", "horizon_s: .inf")),
    "nan_horizon": ("finite number", replace("horizon_s: 600", "horizon_s: .nan")),
    "inf_cell": ("grid.cell_m", replace("cell_m: 100", "cell_m: .inf")),
    "inf_rate": ("clusters[0].traffic.rate", replace("rate: 0.01", "rate: .inf")),
    "inf_battery": ("mobile.battery_j", replace("battery_j: 360000", "battery_j: .inf")),
    "inf_speed": ("mobile.platform.speed_mps", replace("speed_mps: 10", "speed_mps: .inf")),
    "inf_range": ("link.range_cells", replace("range_cells: 1", "range_cells: .inf")),
    "nan_reward": ("reward.r_ed", edit("reward.r_ed", float("nan"))),
    "neg_inf_threshold": ("reward.energy_threshold_j", replace("energy_threshold_j: 1300", "energy_threshold_j: -.inf")),
    "inf_radius": ("clusters[0].radius_m", replace("radius_m: 100", "radius_m: .inf")),
    "overflow_float": ("horizon_s", replace("horizon_s: 600", "horizon_s: 1e400")),
    "inf_recharge_power": ("mobile.recharge_power_w", replace("recharge_power_w: 400", "recharge_power_w: .inf")),
    "inf_active_from": ("clusters[0].active_from_s", edit("clusters.0.active_from_s", float("inf"))),
    "inf_migration": ("migration.rate_per_node_per_h", edit("migration", {"rate_per_node_per_h": float("inf")})),
    # --- out of bounds
    "nodes_1e9": ("clusters[0].nodes", edit("clusters.0.nodes", 1_000_000_000)),
    "count_1e6": ("clusters[0].count", edit("clusters.0", {"count": 1_000_000, "nodes": 1, "radius_m": 10, "traffic": {"profile": "constant", "rate": 0.01}})),
    "horizon_1e12": ("horizon_s", edit("horizon_s", 1e12)),
    "rate_1e9": ("clusters[0].traffic.rate", edit("clusters.0.traffic.rate", 1e9)),
    "migration_1e9": ("migration.rate_per_node_per_h", edit("migration", {"rate_per_node_per_h": 1e9})),
    "range_1e6": ("link.range_cells", edit("link.range_cells", 1e6)),
    "cell_1e-9": ("grid.cell_m", edit("grid.cell_m", 1e-9)),
    "speed_1e-300": ("mobile.platform.speed_mps", edit("mobile.platform.speed_mps", 1e-300)),
    "bursty_1e-9": ("mean_on_s", edit("clusters.0.traffic", {**BURSTY, "mean_on_s": 1e-9, "mean_off_s": 1e-9})),
    "buffer_1e30": ("relays.buffer_bits", edit("relays.buffer_bits", 10**30)),
    "packet_bits_huge": ("clusters[0].packet_bits", edit("clusters.0.packet_bits", 10**12)),
    "recharge_power_tiny": ("mobile.recharge_power_w", edit("mobile.recharge_power_w", 1e-9)),
    "grid_1e6": ("grid.size", edit("grid.size", 1_000_000)),
    "reward_1e300": ("reward.r_finish", edit("reward.r_finish", -1e300)),
    "altitude_huge": ("mobile.platform.altitude_m", edit("mobile.platform.altitude_m", 1e9)),
    "period_huge": ("period_s", edit("clusters.0.traffic", {"profile": "diurnal", "mean_rate": 0.01, "period_s": 1e20})),
    "seed_negative": ("seed", edit("seed", -1)),
    "seed_2_70": ("seed", edit("seed", 2**70)),
    "stranded_on_the_pad": ("mobile.recharge_below: 0.001 of battery_j (360 J) is less than two moves",
                            edit("mobile.recharge_below", 0.001)),
    "stranded_with_a_full_battery": ("mobile.battery_j: 1 of battery_j (2000 J) is less than two moves",
                                     edit("mobile.battery_j", 2000)),
    "table_point_after_period": ("points[1]: time 5000 s is not before period_s (1000 s)", edit(
        "clusters.0.traffic", {"profile": "piecewise", "points": [[0, 0.01], [5000, 1.0]], "period_s": 1000})),
    "table_5001_points": ("points", edit("clusters.0.traffic", {"profile": "piecewise", "points": [[float(i), 0.01] for i in range(5_001)]})),
    "safe_spots_1001": ("safe_spots", edit("safe_spots", [[i % 10, i // 10] for i in range(1001)])),
    "clusters_2000": ("clusters", edit("clusters", [{"nodes": 0, "radius_m": 1, "traffic": {"profile": "constant", "rate": 0}}] * 2000)),
    "moves_100": ("moves", edit("moves", ["north", "east", "south", "west"] * 25)),
    "description_huge": ("description", edit("description", "x" * 20_000)),
    # --- over the work budget (each field is in bounds, together they are not)
    "budget_nodes": ("IoT nodes in total", dump(big_world(grid__size=50, clusters__0={"count": 20, "nodes": 100_000, "radius_m": 100, "traffic": {"profile": "constant", "rate": 0.0}}))),
    "budget_packets": ("--max-packets", dump(big_world(horizon_s=86400, clusters__0__nodes=100_000, clusters__0__traffic={"profile": "constant", "rate": 10.0}))),
    "budget_packets_bursty_peak": ("--max-packets", dump(big_world(horizon_s=86400, clusters__0__nodes=50_000, clusters__0__traffic={**BURSTY, "burst_rate": 5.0}))),
    "budget_switches": ("switch", dump(big_world(horizon_s=86400, clusters__0__traffic={**BURSTY, "mean_on_s": 0.001, "mean_off_s": 0.001}))),
    "budget_migration": ("migration.rate_per_node_per_h", dump(big_world(horizon_s=86400, grid__size=40, clusters__0={"count": 500, "nodes": 100, "radius_m": 100, "traffic": {"profile": "constant", "rate": 0.0}}, migration={"rate_per_node_per_h": 100.0}))),
    "budget_range": ("table cells", dump(big_world(grid__size=500, clusters__0={"count": 400, "nodes": 1, "radius_m": 100, "traffic": {"profile": "constant", "rate": 0.0}}, link__range_cells=20.0))),
    "budget_slots": ("--max-slots", dump(big_world(horizon_s=86400, grid__cell_m=0.1, mobile__platform__speed_mps=100.0))),
    "budget_trace": ("trace cells", dump(big_world(horizon_s=4e6, grid__size=20, clusters__0={"count": 100, "nodes": 0, "radius_m": 100, "traffic": {"profile": "constant", "rate": 0.0}}))),
    # --- types
    "nodes_text": ("clusters[0].nodes", edit("clusters.0.nodes", "many")),
    "nodes_float": ("clusters[0].nodes", edit("clusters.0.nodes", 5.5)),
    "nodes_bool": ("clusters[0].nodes", edit("clusters.0.nodes", True)),
    "seed_float": ("seed", edit("seed", 1.5)),
    "horizon_list": ("horizon_s", edit("horizon_s", [600])),
    "grid_list": ("grid", edit("grid", [10, 100])),
    "clusters_empty": ("clusters", edit("clusters", [])),
    "clusters_mapping": ("clusters", edit("clusters", {"a": 1})),
    "horizon_timestamp": ("horizon_s", replace("horizon_s: 600", "horizon_s: 2001-12-14")),
    "name_binary": ("name", replace("name: hostile", "name: !!binary aG9zdGlsZQ==")),
    "name_number": ("name", edit("name", 123)),
    "relay_negative": ("clusters[0].relay", edit("clusters.0.relay", [-1, 3])),
    "hex_bigint": ("clusters[0].nodes", replace("nodes: 5", "nodes: 0x" + "f" * 5000)),
    "decimal_bigint": ("too many digits", replace("nodes: 5", "nodes: " + "9" * 5000)),
    # --- names that would leave runs/
    "name_escape": ("name", edit("name", "../../../tmp/escaped")),
    "name_empty": ("name", edit("name", "")),
    "name_absolute": ("name", edit("name", "/tmp/escaped")),
    "name_hidden": ("name", edit("name", ".hidden")),
    "name_nul": ("name", edit("name", "a\0b")),
    "name_spaces": ("name", edit("name", "my run")),
    "name_too_long": ("name", edit("name", "n" * 1_000)),
    "name_backslash": ("name", edit("name", "..\\..\\x")),
    # --- duplicates and conflicting cells
    "dup_top_key": ("duplicate key 'seed'", dump(BASE).replace("seed: 1\n", "seed: 1\nseed: 2\n", 1)),
    "dup_flow_key": ("duplicate key 'size'", replace("{size: 10, cell_m: 100}", "{size: 10, cell_m: 100, size: 12}")),
    "dup_relay_cells": ("already holds the relay", edit("clusters", BASE["clusters"] * 2)),
    "relay_on_safe_spot": ("safe_spots[0]", edit("clusters.0.relay", [0, 0])),
    "dup_safe_spots": ("safe_spots[1]", edit("safe_spots", [[0, 0], [0, 0]])),
    "relays_do_not_fit": ("do not fit", edit("grid.size", 2, "clusters.0", {"count": 4, "nodes": 1, "radius_m": 10, "traffic": {"profile": "constant", "rate": 0.01}})),
    "none_active_at_0": ("active from time 0", edit("clusters.0.active_from_s", 1e5)),
    # --- YAML bombs and structure
    "billion_laughs": ("aliases are expanded", billion_laughs()),
    "deep_flow_list": ("nested more than", "name: x\nclusters: " + "[" * 100_000 + "]" * 100_000 + "\n"),
    "deep_block_maps": ("nested more than", "".join(f"{' ' * 2 * i}k{i}:\n" for i in range(60)) + " " * 120 + "v: 1\n"),
    "recursive_alias": ("nested", "name: &a [*a]\n"),
    "two_documents": ("not valid YAML", dump(BASE) + "---\n" + dump(BASE)),
    "python_tag": ("not valid YAML", 'name: !!python/object/apply:os.system ["echo hi"]\n'),
    "syntax_error": ("not valid YAML", "name: [unclosed\n"),
    "unhashable_key": ("not valid YAML", "? [a, b]\n: 1\n"),
    "empty_file": ("must be a mapping", "\n"),
    "top_level_list": ("must be a mapping", "- 1\n- 2\n"),
    "unknown_key": ("Extra inputs", dump({**BASE, "horizon": 600})),
    "many_problems": ("more", dump({**BASE, **{f"extra_{i}": i for i in range(200)}})),
    # --- valid but unusual: must run and write strict JSON
    "ok_base": ("ok", dump(BASE)),
    "ok_no_traffic": ("ok", edit("clusters.0.traffic.rate", 0.0)),
    "ok_range_zero": ("ok", edit("link.range_cells", 0.0)),
    "ok_big_battery": ("ok", edit("mobile.battery_j", 1e10)),
    "ok_tiny_diurnal_period": ("ok", edit("clusters.0.traffic", {"profile": "diurnal", "mean_rate": 0.01, "period_s": 1e-3})),
    "ok_ugv": ("ok", edit("mobile.platform", {"type": "ugv"}, "horizon_s", 2000)),
    "ok_merge_keys": ("ok", (
        "name: merge\nhorizon_s: 600\ngrid: {size: 10, cell_m: 100}\n"
        "clusters:\n  - &c {relay: [3, 3], nodes: 5, radius_m: 100, traffic: {profile: constant, rate: 0.01}}\n"
        "  - {<<: *c, relay: [6, 6]}\n"
        "relays: {buffer_bits: 100000}\nlink: {rate_bps: 250000}\n"
        "mobile: {platform: {type: uav}, battery_j: 360000, recharge_power_w: 400}\n"
        "safe_spots: [[0, 0]]\nreward: {data_threshold_bits: 50000, energy_threshold_j: 1300}\n"
    )),
}


def main() -> None:
    for old in HERE.glob("*.yaml"):
        old.unlink()
    for name, (expect, text) in CASES.items():
        (HERE / f"{name}.yaml").write_text(f"# expect: {expect}\n{text}", encoding="utf-8")
    (HERE / "not_utf8.yaml").write_bytes(b"# expect: not a UTF-8 text file\nname: caf\xe9\n")
    print(f"wrote {len(CASES) + 1} files to {HERE}")


if __name__ == "__main__":
    main()
