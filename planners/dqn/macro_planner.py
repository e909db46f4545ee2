"""The target-picking planners' shared half: pick an action of a target encoding, fly it as a Macro.

``MacroPlanner`` keeps the current macro between calls (``reset`` clears it), exactly as the env
plays it, and answers a batch as fresh planners would. Subclasses set ``encoding`` (a target
encoding, ``planners.dqn.encodings``) and ``macro_switch`` (``Macro.switch_below``), and give
``_best(features, mask)``: the chosen action per row (a Q-network's argmax in ``dqn-target``, an
actor's in ``ppo-target``, lookahead's pick in ``lookahead-macro``). ``_best`` is not declared
here: a learned planner's comes from ``planners.dqn.planner._Learned``, which follows this class
in its bases.
"""

from __future__ import annotations

from typing import Sequence

from planners.base import Planner
from planners.dqn.encodings import Encoding
from planners.dqn.macro import Macro, macro_for
from planners.navigation import nearest_safe_steps
from simulator.observation import Decision, Observation


class MacroPlanner(Planner):
    fresh_batches = True
    encoder_tables = True  # a target encoding's per-layout tables (the service bounds them)
    encoding: Encoding
    macro_switch: float | None = None
    macro: Macro | None = None

    @property
    def costly(self) -> bool:
        """An encoding that carries lookahead's choice runs lookahead for every observation, and
        so does a macro switch on every slot of a macro."""
        return self.encoding.expert is not None or self.macro_switch is not None

    def reset(self, seed: int | None = None) -> None:
        self.macro = None

    def _choose(self, obs: Observation) -> Macro:
        features, mask, cand = self.encoding.encode(obs)
        action = int(self._best(features[None], mask[None])[0])
        return macro_for(action, cand, obs, self.macro_switch)

    def decide(self, obs: Observation) -> Decision:
        mv = self.macro.next_move(obs) if self.macro is not None else None
        if mv is None:
            self.macro = self._choose(obs)
            mv = self.macro.next_move(obs)
            if mv is None:
                self.macro = Macro("park")
                mv = self.macro.next_move(obs)
        return self._decision(obs, self.macro, mv)

    def decide_batch(self, observations: Sequence[Observation]) -> list[Decision]:
        """Each observation decided as by a fresh planner (the first decision of an episode: no
        macro carried over, as the service answers a batch), with one vectorised encoding and one
        ``_best``; this planner's own macro is left as it was."""
        if not observations:
            return []
        features, mask, cands = self.encoding.encode_batch(observations)
        actions = self._best(features, mask)
        out = []
        for obs, action, cand in zip(observations, actions, cands):
            macro = macro_for(int(action), cand, obs, self.macro_switch)
            mv = macro.next_move(obs)
            if mv is None:
                macro = Macro("park")
                mv = macro.next_move(obs)
            out.append(self._decision(obs, macro, mv))
        return out

    @staticmethod
    def _decision(obs: Observation, m: Macro, mv) -> Decision:
        if m.kind == "relay" and not m.homing and m.relay_id in obs.relays.id:
            i = obs.relays.id.index(m.relay_id)
            return Decision(move=mv, target=[obs.relays.x[i], obs.relays.y[i]], target_kind="relay")
        _, pad = nearest_safe_steps(obs.position[0], obs.position[1], obs)  # the pad a park or trip home heads for
        return Decision(move=mv, target=list(pad), target_kind="safe_spot")
