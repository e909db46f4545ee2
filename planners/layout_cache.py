"""A cache of per-layout tables bounded in bytes, least recently used dropped first.

The static planners' geometry (``planners.navigation``) and the learned planners' encoder tables
(``planners.dqn.encoding_geometry``) each keep one: a client of the service that sends a new
layout every request cannot grow a worker past the budget (the service sets it from its
``layout_cache_bytes``). A value says what it holds in ``nbytes`` and may grow while cached
(``grew``, which keeps its ``nbytes`` too). The value in use is never dropped, even when it
alone is over the budget.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Callable, Hashable


class LayoutCache:
    def __init__(self, budget_bytes: int, on_drop: Callable[[Any], None] | None = None):
        self.budget_bytes = int(budget_bytes)
        self.on_drop = on_drop  # called with each value dropped
        self.items: OrderedDict[Hashable, Any] = OrderedDict()  # least recently used first
        self.nbytes = 0  # estimated bytes of every value held
        self.built = 0  # values added so far (cache misses)

    def get(self, key: Hashable) -> Any | None:
        found = self.items.get(key)
        if found is not None:
            self.items.move_to_end(key)
        return found

    def add(self, key: Hashable, value: Any) -> Any:
        self.items[key] = value
        self.built += 1
        self.nbytes += value.nbytes
        self._evict(value)
        return value

    def grew(self, value: Any, nbytes: int) -> None:
        """``value`` (cached, in use) now holds ``nbytes`` more (fewer if negative): counted in its
        ``nbytes`` and the total; other values are dropped while over the budget."""
        value.nbytes += nbytes
        self.nbytes += nbytes
        self._evict(value)

    def set_budget(self, nbytes: int) -> None:
        self.budget_bytes = int(nbytes)
        self._evict(None)

    def _evict(self, keep: Any | None) -> None:
        while self.nbytes > self.budget_bytes and len(self.items) > (keep is not None):
            key, oldest = next(iter(self.items.items()))
            if oldest is keep:
                self.items.move_to_end(key)
                continue
            del self.items[key]
            self.nbytes -= oldest.nbytes
            if self.on_drop is not None:
                self.on_drop(oldest)
