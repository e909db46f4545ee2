# migration.yaml - heavy node migration.
# Nodes change cluster about once an hour, so clusters empty and swell; populations start very
# uneven, and a seventh cluster appears after six hours (its relay joins the observation then).
# Tests: adaptation to where the data is now, without retraining; tours re-solved when the relay
# set changes; no data lost to buffers that swell faster than expected.
name: migration
description: uneven clusters with heavy migration and a cluster appearing at 6 h, 12 hours
seed: 1
horizon_s: 43200
grid: {size: 20, cell_m: 100}
clusters:
  - {relay: [2, 16], nodes: 70, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [11, 18], nodes: 5, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [17, 12], nodes: 40, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [16, 3], nodes: 5, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [8, 7], nodes: 20, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [3, 2], nodes: 10, radius_m: 150, traffic: {profile: constant, rate: 0.01}}
  - {relay: [12, 11], nodes: 30, radius_m: 150, traffic: {profile: constant, rate: 0.01}, active_from_s: 21600}
relays: {buffer_bits: 2_000_000}
link: {rate_bps: 250_000, range_cells: 1.0}
mobile:
  platform: {type: uav, speed_mps: 10, altitude_m: 50}
  battery_j: 360_000
  start: [10, 10]
  recharge_power_w: 400
safe_spots: [[10, 10], [1, 18]]
moves: [north, east, south, west, hover]
migration: {rate_per_node_per_h: 1.0}
reward: {data_threshold_bits: 50_000, energy_threshold_j: 1300}  # a cruising slot (~1.26 kJ) is frugal, hovering in the air (~1.68 kJ) is not
