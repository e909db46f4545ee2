# large.yaml - scale.
# 50 relays placed at random (from the seed) on a 50 x 50 grid (5 km square), 20 nodes each
# (1000 IoT nodes), diurnal traffic with a random peak hour per cluster, light migration, one day.
# Tests: simulator speed (a simulated day in seconds of wall time), TSP with more than 20 relays,
# and whether a planner trained on small worlds still copes.
name: large
description: 50 random relays, 1000 nodes, 50x50 grid, diurnal traffic, one day
seed: 1
horizon_s: 86400
grid: {size: 50, cell_m: 100}
clusters:
  - {count: 50, nodes: 20, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.005, amplitude: 0.8, peak_hour: random}}
relays: {buffer_bits: 2_000_000}
link: {rate_bps: 250_000, range_cells: 1.5}
mobile:
  platform: {type: uav, speed_mps: 10, altitude_m: 50}
  battery_j: 720_000
  start: [25, 25]
  recharge_power_w: 800
safe_spots: [[25, 25], [8, 8], [41, 8], [8, 41], [41, 41]]
moves: [north, east, south, west, hover]
migration: {rate_per_node_per_h: 0.02}
reward: {data_threshold_bits: 50_000, energy_threshold_j: 1300}  # a cruising slot (~1.26 kJ) is frugal, hovering in the air (~1.68 kJ) is not
