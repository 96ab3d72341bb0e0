"""The random numbers of a batch of camera samples, keyed by (seed, pixel, sample index).

Nothing is carried from one batch to the next, so the image is the same for any tile size
or thread count. `sobol` spreads a pixel's samples as Owen-scrambled Sobol' points
(core/sobol.py); `random` draws independent numbers (core/rng.py), for comparisons.
"""
from __future__ import annotations

import numpy as np

from . import rng, sobol

PATTERNS = ("sobol", "random")


class SampleNumbers:
    """The numbers of one batch of camera samples (pixel_ids[i], sample_idx[i])."""

    def __init__(self, pattern: str, seed: int, pixel_ids: np.ndarray, sample_idx: np.ndarray):
        if pattern not in PATTERNS:
            raise ValueError(f"unknown sample pattern {pattern!r}; choose one of "
                             f"{', '.join(PATTERNS)}")
        self.sobol = pattern == "sobol"
        self.sample_idx = sample_idx
        self.keys = (sobol.pixel_keys(seed, pixel_ids) if self.sobol
                     else rng.stream_keys(seed, pixel_ids, sample_idx))

    def draw(self, entries, first_dim: int, count: int, per_sample: int = 1) -> np.ndarray:
        """The numbers of those entries (None: all) in dimensions first_dim.., (n, count),
        or (n, per_sample, count) for a camera sample's per_sample light samples."""
        keys = self.keys if entries is None else self.keys[entries]
        if not self.sobol:
            u = rng.uniforms(keys, first_dim, count * per_sample)
            return u if per_sample == 1 else u.reshape(-1, per_sample, count)
        s = self.sample_idx if entries is None else self.sample_idx[entries]
        if per_sample == 1:
            return sobol.pattern(keys, s, first_dim, count)
        # light sample j of camera sample s is point s * K + j of the pixel's sequence:
        # all K x N directions of a pixel are one stratified set
        points = (np.asarray(s, np.uint64)[:, None] * np.uint64(per_sample)
                  + np.arange(per_sample, dtype=np.uint64))
        return sobol.pattern(keys, points, first_dim, count)

    def draw_blocks(self, entries, first_dim: int, stride: int, used: list,
                    per_sample) -> list:
        """One (n, per_sample[i], used[i]) array per block of `stride` dimensions from
        first_dim: the first used[i] numbers of block i, the same numbers whichever of
        the others are drawn. `per_sample`: the light samples of every block (an int) or
        of each. Sobol' draws only those (a dimension's points do not depend on the
        others'); the random pattern's streams interleave a sample's dimensions, so it
        draws every block whole, at the most light samples, and slices them."""
        counts = ([int(per_sample)] * len(used) if np.ndim(per_sample) == 0
                  else [int(k) for k in per_sample])
        if self.sobol:
            return [self.draw(entries, first_dim + i * stride, d, k).reshape(-1, k, d)
                    for i, (d, k) in enumerate(zip(used, counts))]
        most = max(counts)
        u = self.draw(entries, first_dim, stride * len(used), most).reshape(
            -1, most, stride * len(used))
        return [u[:, :k, i * stride:i * stride + d] for i, (d, k) in enumerate(zip(used, counts))]
