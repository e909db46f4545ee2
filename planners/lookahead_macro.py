"""``lookahead-macro``: lookahead's pick, flown as ``dqn-target`` flies its own.

It is a ``planners.dqn.macro_planner.MacroPlanner``, as ``dqn-target`` is, without the network:
the observation is encoded with ``plans-v2`` (which carries lookahead's pick,
``planners.dqn.encoding_plans.lookahead_actions``), the pick becomes a ``planners.dqn.macro.Macro``
(a committed trip to the relay, collecting and dwelling there, or parking on a safe spot), and the
macro is flown by the same path follower with the same safety checks and, by default, the shipped
model's macro switch. Where lookahead itself re-plans
every slot, this planner decides again only when its macro ends.

It is the learned planner's expert without the learning: on the 48 validation worlds it plays the
shipped ``dqn-target``'s episodes on 95 of 96 pairs (docs/dqn.md, "Model selection"), so comparing
the two measures what the network adds. No model, no randomness; the macro is kept between calls
(``reset`` clears it) and a batch is answered as by a fresh planner, as ``dqn-target`` is served.
"""

from __future__ import annotations

import numpy as np

from planners.dqn.config import check_macro_switch
from planners.dqn.encoding_plans import PLANS_V2, lookahead_actions
from planners.dqn.encodings import target_encoding
from planners.dqn.macro_planner import MacroPlanner

SHIPPED_SWITCH = 0.6  # equal to the shipped dqn-target model's run.macro_switch (tested)


class LookaheadMacroPlanner(MacroPlanner):
    name = "lookahead-macro"
    description = ("lookahead's pick flown as dqn-target's macros (a committed trip, dwell, parking, the macro "
                   "switch): the learned planner's expert without the network")

    def __init__(self, macro_switch: float | None = SHIPPED_SWITCH):
        """``macro_switch``: end a relay macro on its way once lookahead values its relay below
        (1 - this) of its best plan, and a park macro once it so values waiting
        (``planners.dqn.macro``); None keeps every macro to its end."""
        try:
            self.macro_switch = check_macro_switch(macro_switch)
        except ValueError as e:
            raise ValueError(f"lookahead-macro: {e}") from None
        self.encoding = target_encoding(PLANS_V2)

    def _best(self, features: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Lookahead's pick per row, read back from the features (open by the plans-v2 mask)."""
        return lookahead_actions(features)
