"""What the model shows its planner at a decision point: ``Simulation``'s observations.

A mixin of ``Simulation``: it reads the model's state (the relay bank, the node, the relays'
columns) and owns none of it. ``observe`` builds a new Observation; ``_observe_into`` sets one it
built anew in place, for a planner that keeps none (``Planner.keeps_observations``).
"""

from __future__ import annotations

from simulator.observation import Observation, RelayTable, trusted_builder

_relay_table, _observation = trusted_builder(RelayTable), trusted_builder(Observation)


class Observing:
    def _active_values(self, column: list) -> list:
        """A copy of a per-relay list, of the active relays only."""
        return column[:] if not self._some_inactive else [column[i] for i in self._static_columns[0]]

    def observe(self, now: float | None = None) -> Observation:
        """The Observation at ``now`` (the clock's time: the model passes it to save a look-up)."""
        now = self.env.now if now is None else now
        relay_values = self._relay_columns(now).copy()
        buffered = self._buffered  # (every slot: the common case without a call)
        relay_values["buffered_bits"] = buffered[:] if not self._some_inactive else self._active_values(buffered)
        values = self._obs_constants.copy()  # a copy and five stores: ~40% less than {**constants, ...}
        values["time_s"] = float(now)
        values["position"] = list(self.position)
        values["energy_j"] = self.energy_j
        values["energy_used_j"] = self.energy_used_j
        values["relays"] = _relay_table(relay_values)
        return _observation(values)

    def _observe_into(self, obs: Observation | None, now: float) -> Observation:
        """``observe``, for a planner that keeps no observation (``Planner.keeps_observations``):
        the first time (``obs`` None) a new one, then that one with its fields and its relays' set
        anew in place, no model made. The relays' columns are replaced whenever the model's change
        (new lists, as ``observe`` makes them), even when an ``observe`` from elsewhere made those;
        buffered_bits is the bank's own list."""
        if obs is None:
            obs = self.observe(now)
            self._columns_shown = self._relay_values  # the lists in the Observation just made
            return obs
        fields, relays = obs.__dict__, obs.__dict__["relays"].__dict__
        # (a columns dict is replaced, never changed: the one shown is still right while it is the
        # model's, the relays synced and none due to switch on)
        if self._relay_values is not self._columns_shown or now != self.bank.now or now >= self._next_activation:
            columns = self._relay_columns(now)
            if columns is not self._columns_shown:
                relays.update(columns)
                self._columns_shown = columns
        # the bank's own list (no copy: the planner reads it only while deciding, when it holds)
        relays["buffered_bits"] = self._buffered if not self._some_inactive else self._active_values(self._buffered)
        fields["time_s"] = float(now)
        fields["position"] = list(self.position)
        fields["energy_j"] = self.energy_j
        fields["energy_used_j"] = self.energy_used_j
        return obs

    def _relay_columns(self, now: float) -> dict:
        """The relays synced to ``now`` and their columns but buffered_bits (the same lists until
        one of them changes)."""
        if now != self.bank.now:
            self.bank.sync(now)
        if now >= self._next_activation:
            self._refresh_active(now)
        if self._static_columns is None:
            idx = self._active_idx
            self._static_columns = (
                idx.tolist(),
                self.relay_cells[idx, 0].tolist(),
                self.relay_cells[idx, 1].tolist(),
                self.bank.capacity_bits[idx].astype(float).tolist(),
            )
        if self._relay_values is None:  # copy-on-write: observations already handed out keep theirs
            ids, xs, ys, caps = self._static_columns
            self._relay_values = {  # in the fields' order; buffered_bits is filled in each time
                "id": ids,
                "x": xs,
                "y": ys,
                "buffered_bits": None,
                "capacity_bits": caps,
                "collected_bits": self._active_values(self.bank.collected),
                "last_collected_s": self._active_values(self.last_collected),
                "last_visited_s": self._active_values(self.last_visited),
            }
        return self._relay_values
