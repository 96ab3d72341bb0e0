"""The `auto` strategy: whichever of `regions` and `mis` should give the cleaner image in
the same time, decided per scene before the render.

Efficiency at equal time is 1 / (variance per sample x cost per sample). The variance
is measured: a short pilot renders a sparse grid of pixels with each candidate, at the
render's own seed, and takes each pixel's relative variance across its samples. The cost
is a model, not a stopwatch, and the pilot has its own seed, so a scene and its settings
always make the same choice whatever the render's seed (an animated seed must not make a
farm's frames flicker between strategies): CPU time per camera sample relative to `mis`,
measured on the sample scenes (benchmarks/README.md, "Cost per camera sample"). The region
sampler's part grows with its M triangles. A tie
goes to the cheaper strategy.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

PILOT_PIXELS = 1024          # pixels on the pilot's grid, spread over the frame
PILOT_SAMPLES = 8            # camera samples per pilot pixel
PILOT_SEED = 0x5EED          # the pilot's own: the choice must not follow the render's seed
# CPU per camera sample relative to mis, measured 2026-12-18 by benchmarks/shading_cost.py
# on five sample scenes at 640x480 (2.7-3.2x at M = 256, the occlusion scene's visibility
# cache included: its queries did not show): regions = a fixed part + the O(M)
# per-point weight work (about 23 ns per triangle and point)
REGIONS_FIXED_COST = 2.3
REGIONS_COST_PER_256_TRIANGLES = 0.7


def relative_cost(name: str, triangles: int = 256) -> float:
    """Modelled CPU time per camera sample of a strategy, in units of mis's."""
    if name != "regions":
        return 1.0
    return REGIONS_FIXED_COST + REGIONS_COST_PER_256_TRIANGLES * triangles / 256


def pilot_pixels(width: int, height: int, count: int = PILOT_PIXELS) -> np.ndarray:
    """Pixel ids of a regular grid of about `count` pixels over the frame."""
    step = max(1.0, np.sqrt(width * height / max(count, 1)))
    xs = np.unique(np.minimum((np.arange(0, width, step) + step / 2).astype(np.int64), width - 1))
    ys = np.unique(np.minimum((np.arange(0, height, step) + step / 2).astype(np.int64), height - 1))
    return (ys[:, None] * width + xs[None, :]).reshape(-1)


def relative_variance(values: np.ndarray) -> float:
    """Mean over pixels of the variance of one sample, relative to the pixel's mean
    (values: (pixels, samples, 3)), with the same 0.01 floor as relMSE."""
    mean = values.mean(axis=1)
    var = values.var(axis=1, ddof=1)
    return float(np.mean(var / (mean ** 2 + 1e-2)))


@dataclasses.dataclass
class Candidate:
    strategy: object          # core.strategies.Strategy
    cost: float               # relative_cost
    variance: float = 0.0     # relative_variance of the pilot

    @property
    def error_at_equal_time(self) -> float:
        return self.cost * self.variance


def choose(candidates: list[Candidate], shade: Callable, width: int, height: int,
           samples: int = PILOT_SAMPLES):
    """(the chosen Candidate, a line saying why). shade(strategy, pixel_ids, sample_idx)
    gives the (n, 3) radiance of one camera sample per entry."""
    pixels = pilot_pixels(width, height)
    pids = np.repeat(pixels, samples)
    sidx = np.tile(np.arange(samples), pixels.size)
    for c in candidates:
        values = shade(c.strategy, pids, sidx)
        c.variance = relative_variance(values.reshape(pixels.size, samples, 3))
    best = min(candidates, key=lambda c: (c.error_at_equal_time, c.cost))
    why = "; ".join(f"{c.strategy.name}: relative variance {c.variance:.3g} x cost "
                    f"{c.cost:.2f}" for c in candidates)
    return best, (f"auto: {best.strategy.name} expected cleanest at equal time ({why}; "
                  f"pilot of {pixels.size} pixels x {samples} samples)")
