"""The target planners' relay macro dwells while its relay holds data: hovering where the scenario
allows it, otherwise moving within range (off and back with range 0), never leaving after one
slot in range, and every dwell move is open (safe)."""

from __future__ import annotations

import pytest

from planners.dqn.encoding import move_mask
from planners.dqn.macro import MAX_DWELL, Macro
from planners.navigation import steps_into_range
from simulator.moves import MOVE_ORDER, Move
from tests.test_lookahead import observation

FOUR = ["north", "east", "south", "west"]


def _dwell_moves(range_cells: float, moves) -> list[Move]:
    """The moves a relay macro started in range of a full relay answers, the relay's data
    unchanged (the buffer is larger than a few slots' worth), until it ends."""
    obs = observation([(6, 6, 2.0e7, 2.0e7, 0.0)], position=(6, 6), range_cells=range_cells, moves=moves)
    macro = Macro("relay", relay_id=0)
    out = []
    x, y = obs.position
    for _ in range(4 * MAX_DWELL):
        mv = macro.next_move(obs)
        if mv is None:
            break
        assert move_mask(obs)[MOVE_ORDER.index(mv)]
        out.append(mv)
        dx, dy = mv.delta
        x, y = x + dx, y + dy
        obs = obs.model_copy(update={"position": [x, y]})
    return out


def test_with_hover_it_hovers_up_to_max_dwell():
    assert _dwell_moves(1.0, FOUR + ["hover"]) == [Move.hover] * MAX_DWELL


@pytest.mark.parametrize("range_cells", [1.0, 2.0])
def test_without_hover_it_keeps_moving_within_range(range_cells):
    moves = _dwell_moves(range_cells, FOUR)
    assert len(moves) == MAX_DWELL and Move.hover not in moves
    x, y = 6, 6
    for mv in moves:
        x, y = x + mv.delta[0], y + mv.delta[1]
        assert steps_into_range(x, y, 6, 6, range_cells) == 0


def test_without_hover_and_range_zero_it_steps_off_and_back():
    moves = _dwell_moves(0.0, FOUR)
    assert len(moves) == 2 * MAX_DWELL  # each dwell slot steps off the relay's cell, the next one back
    assert all(moves[i].delta == tuple(-d for d in moves[i + 1].delta) for i in range(0, len(moves), 2))
