"""The standard normal draws of the sensor stage, kept for a while by seed.

Every controller of a sweep's design point draws the same noise (the paired comparison), and every
trial of a search draws the same design's: the draws of a seed are made once and copied after
(a copy costs an eighth of a draw: docs/DECISIONS.md, "Tuning as a command").
"""
from __future__ import annotations

import numpy as np


class _DrawCache:
    """The standard normal draws of recent seeds, up to a byte budget (oldest out first), thread-safe."""

    def __init__(self, budget_bytes: int):
        import threading
        from collections import OrderedDict

        self.budget, self.used, self._lock, self._items = budget_bytes, 0, threading.Lock(), OrderedDict()

    def get(self, key):
        with self._lock:
            hit = self._items.get(key)
            if hit is not None:
                self._items.move_to_end(key)
            return hit

    def put(self, key, value: np.ndarray) -> None:
        if value.nbytes > self.budget // 4:
            return
        copy = value.copy()
        with self._lock:
            if key in self._items:
                return
            self._items[key] = copy
            self.used += copy.nbytes
            while self.used > self.budget:
                _, old = self._items.popitem(last=False)
                self.used -= old.nbytes


# 256 MB: the draws of a sweep's chunk of 64 lab-suite runs of 40 s (64 x 40 000 x 6 doubles, 123 MB)
# while the next controllers run the same points, or of a search's whole design.
DRAWS = _DrawCache(256 << 20)
