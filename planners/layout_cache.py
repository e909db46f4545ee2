"""A cache of per-layout tables bounded in bytes, least recently used dropped first.

The static planners' geometry (``planners.navigation``) and the learned planners' encoder tables
(``planners.dqn.encoding_geometry``) each keep one: a client of the service that sends a new
layout every request cannot grow a worker past the budget (the service sets it from its
``layout_cache_bytes``). A value says what it holds in ``nbytes`` and may grow while cached
(``grew``, which keeps its ``nbytes`` too; ``remember`` for its memo tables). The cache sets each
value's ``cached`` (True from ``add`` until dropped). The value in use is never dropped, even
when it alone is over the budget.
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
        value.cached = True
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

    def remember(self, value: Any, table: dict, key: Hashable, entry: Any, entry_bytes: int) -> None:
        """Keep ``entry`` in ``table``, one of ``value``'s memo tables, charged ``entry_bytes``. Nothing
        is kept for a value no longer cached; the table is emptied when its value alone is over the
        budget (the entry is still the caller's to use)."""
        if not value.cached:
            return
        table[key] = entry
        self.grew(value, entry_bytes)
        if self.nbytes > self.budget_bytes:  # the others are dropped: this value alone is over it
            self.grew(value, -entry_bytes * len(table))
            table.clear()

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
            oldest.cached = False
            self.nbytes -= oldest.nbytes
            if self.on_drop is not None:
                self.on_drop(oldest)
