# diurnal.yaml - the headline scenario.
# One simulated day over a 2 km x 2 km field: six clusters whose IoT nodes follow a daily
# (cosine) activity cycle, each cluster peaking at a different hour, with nodes migrating between
# clusters now and then. A rotary-wing UAV collects from the relays and recharges at two pads.
# Tests: does a planner follow the activity (busy clusters often, idle ones rarely, park at night)
# and collect more data per joule than a fixed tour, without overflowing buffers?
name: diurnal
description: six clusters with phase-shifted diurnal traffic and node migration, one day
seed: 1
horizon_s: 86400
grid: {size: 20, cell_m: 100}
clusters:
  - {relay: [3, 15], nodes: 25, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.01, amplitude: 0.9, peak_hour: 8}}
  - {relay: [10, 17], nodes: 25, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.01, amplitude: 0.9, peak_hour: 11}}
  - {relay: [16, 13], nodes: 25, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.01, amplitude: 0.9, peak_hour: 14}}
  - {relay: [15, 4], nodes: 25, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.01, amplitude: 0.9, peak_hour: 17}}
  - {relay: [8, 6], nodes: 25, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.01, amplitude: 0.9, peak_hour: 20}}
  - {relay: [4, 3], nodes: 25, radius_m: 150, traffic: {profile: diurnal, mean_rate: 0.01, amplitude: 0.9, peak_hour: 2}}
relays: {buffer_bits: 2_000_000}
link: {rate_bps: 250_000, range_cells: 1.0}
mobile:
  platform: {type: uav, speed_mps: 10, altitude_m: 50}
  battery_j: 360_000          # ~100 Wh pack
  start: [10, 10]
  recharge_power_w: 400
safe_spots: [[10, 10], [1, 18]]
moves: [north, east, south, west, hover]
migration: {rate_per_node_per_h: 0.05}
reward: {data_threshold_bits: 50_000, energy_threshold_j: 1300}  # a cruising slot (~1.26 kJ) is frugal, hovering in the air (~1.68 kJ) is not
