# city.yaml - a city of IoT nodes.
# 500 relays placed at random (from the seed) on a 200 x 200 grid of 300 m cells (a 60 km square),
# 2,000 nodes each (1,000,000 IoT nodes), diurnal traffic with a random peak hour per cluster at a
# mean of 0.001 packets/s per node (one report every ~17 minutes: ~86 million packets a day),
# light migration, one day. A UAV at 5 m/s crosses a cell in a 60 s slot (1,440 slots).
# Tests: the streamed traffic at scale (docs/model.md, "Limits"; bench/scale.py): peak memory
# bounded by the chunk and the relays, not by the packets of the day.
name: city
description: 500 random relays, 1,000,000 nodes, 200x200 grid, diurnal traffic, one day
seed: 1
horizon_s: 86400
grid: {size: 200, cell_m: 300}
clusters:
  - {count: 500, nodes: 2000, radius_m: 400, traffic: {profile: diurnal, mean_rate: 0.001, amplitude: 0.8, peak_hour: random}}
relays: {buffer_bits: 2_000_000}
link: {rate_bps: 250_000, range_cells: 1.5}
mobile:
  platform: {type: uav, speed_mps: 5, altitude_m: 50}
  battery_j: 1_440_000         # ~400 Wh
  start: [100, 100]
  recharge_power_w: 1600
safe_spots: [[100, 100], [33, 33], [166, 33], [33, 166], [166, 166]]
moves: [north, east, south, west, hover]
migration: {rate_per_node_per_h: 0.001}
reward: {data_threshold_bits: 50_000, energy_threshold_j: 10_000}
