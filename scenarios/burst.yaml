# burst.yaml - event-driven traffic.
# Eight clusters that are nearly silent most of the time and burst (an event in the area) for
# about 15 minutes every few hours, at random, independently.
# Tests: reacting to bursts before buffers overflow, and not flying rounds over silent clusters.
name: burst
description: eight clusters with rare 15-minute bursts, 12 hours
seed: 1
horizon_s: 43200
grid: {size: 20, cell_m: 100}
clusters:
  - {relay: [3, 16], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [10, 18], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [17, 15], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [17, 6], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [12, 2], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [5, 3], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [7, 10], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
  - {relay: [14, 10], nodes: 20, radius_m: 150, traffic: {profile: bursty, base_rate: 0.001, burst_rate: 0.1, mean_on_s: 900, mean_off_s: 10800}}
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
