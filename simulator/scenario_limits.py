"""Upper (and a few lower) bounds on every scenario field, each with its reason.

docs/model.md ("Limits") lists the same numbers. They are far beyond any physical use, and exist so
that a scenario file cannot make the simulator allocate without bound, loop without end, or
overflow the exact integer bookkeeping of bits. The work a scenario implies as a whole (packets,
slots, tables) is bounded separately by ``simulator.budget``.
"""

from __future__ import annotations

# --- the file itself --------------------------------------------------------------------------
MAX_FILE_BYTES = 256_000  # a scenario is a few kB (shipped: under 2 kB); PyYAML reads ~100 kB/s
MAX_YAML_DEPTH = 20  # nesting of mappings/lists; a scenario needs 5
MAX_YAML_NODES = 100_000  # values after expanding aliases (stops "billion laughs" bombs)

# --- names ------------------------------------------------------------------------------------
NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"  # becomes part of runs/<name>-<planner>-<seed>
MAX_DESCRIPTION_CHARS = 10_000
MAX_SEED = 2**63 - 1  # numpy's SeedSequence takes any non-negative int; int64 keeps JSON readers exact

# --- time (seconds) ---------------------------------------------------------------------------
MAX_TIME_S = 31_536_000.0  # 365 days: horizons, periods, activation times, table times
MIN_ON_OFF_S = 1e-3  # mean bursty on/off duration; the budget bounds the number of switches

# --- space ------------------------------------------------------------------------------------
MAX_GRID = 500  # M: M x M cells; relay placement lists the free cells (250,000)
MIN_CELL_M, MAX_CELL_M = 0.1, 10_000.0  # a cell smaller than the vehicle, or bigger than 10 km
MAX_RADIUS_M = 100_000.0  # cluster disk
MAX_ALTITUDE_M = 10_000.0
MAX_RANGE_CELLS = 20.0  # the planners' range geometry costs ~r^4 (navigation.reduction_table); the service takes <= 20

# --- counts -----------------------------------------------------------------------------------
MAX_CLUSTER_ENTRIES = 1_000  # entries in `clusters`
MAX_RELAYS = 1_000  # K after `count` expansion: observations and trace rows are O(K) per slot
MAX_NODES_PER_CLUSTER = 100_000
MAX_SAFE_SPOTS = 1_000
MAX_TABLE_POINTS = 5_000  # piecewise traffic table (a point every 10 minutes for a month)

# --- rates, sizes and energies ----------------------------------------------------------------
MAX_RATE = 1_000.0  # packets/s per node: 1 Mbit/s of 1 kbit packets, beyond any IoT radio
MAX_MIGRATION_PER_H = 3_600.0  # one migration per node per second
MAX_PACKET_BITS = 1_000_000  # 125 kB, larger than any IoT frame (802.15.4: 127 B, LoRa: 255 B)
MAX_BUFFER_BITS = 10**12  # 125 GB; keeps packets x bits far inside int64
MAX_LINK_BPS = 1e10  # 10 Gbit/s
MIN_SPEED_MPS, MAX_SPEED_MPS = 0.01, 100.0  # keeps the slot between 1 ms and 1e6 s
MAX_BATTERY_J = 1e10  # 2.8 MWh, a hundred electric cars
MAX_POWER_W = 1e7  # recharge power, propulsion parameters
MAX_ENERGY_USED_J = MAX_BATTERY_J + MAX_POWER_W * MAX_TIME_S  # a full battery and a horizon of charging (Observation.energy_used_j)
MIN_RECHARGE_W = 1e-3
MAX_J_PER_BIT = 1e-3  # radio energies per bit (real radios: 1e-9 .. 1e-6 J/bit)
MAX_J_PER_BIT_M2 = 1e-6  # amplifier energy per bit per m^2 (first-order model: 1e-10)
MAX_J_PER_M = 1e6  # ground robot traction
MAX_ROTOR_AREA_M2 = 1_000.0
MAX_UAV_RATIO = 10.0  # dimensionless drag ratio
MAX_AIR_DENSITY = 100.0
MAX_ROTOR_SPEED_MPS = 1_000.0
MAX_THRESHOLD = 1e15  # reward data/energy thresholds
MAX_REWARD = 1e6  # |r_*| per slot; totals stay exact in float64 over the slot budget
