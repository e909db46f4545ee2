"""Per-slot energy of the mobile node and radio energy by the first-order radio model."""

from __future__ import annotations

from simulator.scenario import UAV, Radio, Scenario


def move_energy_j(s: Scenario) -> float:
    """Energy of one north/east/south/west slot (crossing one cell)."""
    return s.mobile.platform.move_energy_j(s.grid.cell_m, s.slot_s)


def hover_energy_j(s: Scenario) -> float:
    """Energy of one hover slot (a refused off-grid move costs the move's energy: docs/model.md)."""
    p = s.mobile.platform
    if isinstance(p, UAV):
        return p.power_w(0.0) * s.slot_s
    return p.idle_w * s.slot_s


def park_energy_j(s: Scenario) -> float:
    """Energy of a hover slot spent parked on a safe spot (drawn from the charger, not the battery)."""
    p = s.mobile.platform
    return (p.park_w if isinstance(p, UAV) else p.idle_w) * s.slot_s


def tx_energy_j(radio: Radio, bits, distance2_m2):
    """First-order radio model: E_tx(k, d) = E_elec k + eps_amp k d^2 (takes d^2; works on arrays)."""
    return bits * (radio.e_elec_j_per_bit + radio.eps_amp_j_per_bit_m2 * distance2_m2)


def rx_energy_j(radio: Radio, bits: float) -> float:
    return bits * radio.e_elec_j_per_bit
