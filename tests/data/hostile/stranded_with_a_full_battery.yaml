# expect: mobile.battery_j: 1 of battery_j (2000 J) is less than two moves
name: hostile
seed: 1
horizon_s: 600
grid: {size: 10, cell_m: 100}
clusters:
- relay: [3, 3]
  nodes: 5
  radius_m: 100
  traffic: {profile: constant, rate: 0.01}
relays: {buffer_bits: 100000}
link: {rate_bps: 250000, range_cells: 1}
mobile:
  platform: {type: uav, speed_mps: 10}
  battery_j: 2000
  start: [0, 0]
  recharge_power_w: 400
safe_spots:
- [0, 0]
reward: {data_threshold_bits: 50000, energy_threshold_j: 1300}
