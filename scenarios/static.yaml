# static.yaml - the control case.
# Constant traffic, no migration, fixed relays: the world a fixed TSP tour is built for.
# Tests: the baseline numbers every planner should reach when nothing changes; learned planners
# should not do worse than the static ones here.
name: static
description: six clusters with constant traffic and no migration, 12 hours
seed: 1
horizon_s: 43200
grid: {size: 20, cell_m: 100}
clusters:
  - {relay: [3, 15], nodes: 25, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [10, 17], nodes: 25, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [16, 13], nodes: 25, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [15, 4], nodes: 25, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [8, 6], nodes: 25, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [4, 3], nodes: 25, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
relays: {buffer_bits: 2_000_000}
link: {rate_bps: 250_000, range_cells: 1.0}
mobile:
  platform: {type: uav, speed_mps: 10, altitude_m: 50}
  battery_j: 360_000
  start: [10, 10]
  recharge_power_w: 400
safe_spots: [[10, 10], [1, 18]]
moves: [north, east, south, west, hover]
reward: {data_threshold_bits: 50_000, energy_threshold_j: 1300}  # a cruising slot (~1.26 kJ) is frugal, hovering in the air (~1.68 kJ) is not
