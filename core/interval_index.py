"""Which interval of a sorted table holds each value: the answer of
`clip(searchsorted(edges, x, side="right") - 1, 0, n - 1)`, found faster.

NumPy's binary search costs about 80 ns a value even on a table that sits in the cache (a
mispredicted branch per level), more than the arithmetic around it in the environment
sampler. `IntervalIndex` first looks the value's bin up in a uniform guide (a cut-point
table), then settles it with three comparisons; values in the few bins that hold several
edges take the binary search.
"""
from __future__ import annotations

import numpy as np


class IntervalIndex:
    """Interval lookup in a fixed increasing table `edges` (n + 1 values, n intervals)."""

    def __init__(self, edges: np.ndarray, bins_per_interval: int = 8):
        e = np.asarray(edges, np.float64)
        self.edges = e
        self.n = e.size - 1
        self._lo, hi = float(e[0]), float(e[-1])
        bins = max(1, bins_per_interval * self.n)
        self._scale = bins / (hi - self._lo) if hi > self._lo else 0.0
        self._bins = bins
        left = self._lo + np.arange(bins + 1) / self._scale if self._scale else np.full(bins + 1, self._lo)
        above = np.searchsorted(e, left, side="right")
        # per bin edge, the first edge above it: a search for a value in bin b lies in
        # first_above[b:b + 2] (the compiled environment sampler starts its row search here)
        self.first_above = above.astype(np.int32)
        cell = above - 1
        # the guide holds the interval just before the one at the bin's left end: rounding
        # of (x - lo) * scale may put x one bin off, which the three comparisons absorb
        self._start = np.maximum(cell[:-1] - 1, 0).astype(np.int64)
        self._simple = (cell[1:] - cell[:-1]) <= 1
        # edges padded so that start + 3 is always a valid index (+inf compares false)
        self._padded = np.concatenate([e, np.full(3, np.inf)])

    def locate(self, x: np.ndarray) -> np.ndarray:
        """Interval of each value (shape of x); NaN gets some interval in range."""
        x = np.asarray(x, np.float64)
        # fmax/fmin send NaN to bin 0 (np.clip would keep it, and NaN has no integer)
        k = np.fmin(np.fmax((x - self._lo) * self._scale, 0), self._bins - 1).astype(np.int64)
        j = self._start.take(k)
        p = self._padded
        j = j + (p.take(j + 1) <= x) + (p.take(j + 2) <= x) + (p.take(j + 3) <= x)
        hard = ~self._simple.take(k)
        if hard.any():
            j[hard] = np.searchsorted(self.edges, x[hard], side="right") - 1
        return np.clip(j, 0, self.n - 1)

