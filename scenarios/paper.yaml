# paper.yaml - the source paper's setting.
# The paper's four moves only (no hover), its threshold reward, a small grid with five cluster
# heads of different activity and one safe spot. A ground robot here, to exercise the UGV model.
# Tests: the paper-faithful action space (there is no way to wait: every slot is a move) and the
# r_ed / r_sd / r_ee / r_ne / r_move / r_finish reward.
name: paper
description: paper-faithful four moves and threshold reward, UGV, 10x10 grid, 5 clusters, 6 hours
seed: 1
horizon_s: 21600
grid: {size: 10, cell_m: 20}
clusters:
  - {relay: [1, 8], nodes: 10, radius_m: 30, traffic: {profile: constant, rate: 0.02}}
  - {relay: [8, 8], nodes: 10, radius_m: 30, traffic: {profile: constant, rate: 0.005}}
  - {relay: [5, 5], nodes: 10, radius_m: 30, traffic: {profile: constant, rate: 0.0}}
  - {relay: [8, 1], nodes: 10, radius_m: 30, traffic: {profile: constant, rate: 0.03}}
  - {relay: [2, 2], nodes: 10, radius_m: 30, traffic: {profile: constant, rate: 0.01}}
relays: {buffer_bits: 500_000}
link: {rate_bps: 250_000, range_cells: 0.0}
mobile:
  platform: {type: ugv, speed_mps: 0.5, move_j_per_m: 25, idle_w: 5}
  battery_j: 50_000
  start: [0, 0]
  recharge_power_w: 100
safe_spots: [[0, 0]]
moves: [north, east, south, west]
reward:
  data_threshold_bits: 10_000
  energy_threshold_j: 750   # a move (700 J) is frugal
  r_ed: 1.0
  r_sd: 0.5
  r_ee: 0.1
  r_ne: -0.5
  r_move: -0.2
  r_finish: -100
