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

from .scheduler import pass_samples

PILOT_PIXELS = 1024          # pixels on the pilot's grid, spread over the frame
PILOT_SAMPLES = 8            # camera samples per pilot pixel
PILOT_SEED = 0x5EED          # the pilot's own: the choice must not follow the render's seed
# Time per camera sample relative to mis, at 2 threads, measured 2026-12-21 with the
# compiled kernels by benchmarks/shading_cost.py on the four benchmark scenes at 320x240,
# 16 spp, with and without pixel tables (1.7-2.1x with, 2.2-2.9x without): regions = a
# per-sample part (1.5-1.7, mean 1.6) + the per-table part, the O(M) weights and
# visibility factors (0.6-1.25 at M = 256, mean 0.9) times the tables built per camera
# sample (benchmarks/README.md, "Compiled kernels")
REGIONS_FIXED_COST = 1.6
REGIONS_COST_PER_256_TRIANGLES = 0.9


def relative_cost(name: str, triangles: int = 256, tables_per_sample: float = 1.0) -> float:
    """Modelled CPU time per camera sample of a strategy, in units of mis's; the regions'
    per-point weights are built `tables_per_sample` times per camera sample."""
    if name != "regions":
        return 1.0
    return (REGIONS_FIXED_COST
            + REGIONS_COST_PER_256_TRIANGLES * triangles / 256 * tables_per_sample)


def tables_per_sample(samples: int, max_pass_samples: int, shared: bool) -> float:
    """Region tables built per camera sample of a render of `samples` per pixel (0: until
    a time limit, taken as long): one per pixel and pass when shared, else one per sample.
    The passes are core/scheduler.py's."""
    if not shared:
        return 1.0
    if samples <= 0:
        return 1.0 / max_pass_samples
    done = passes = 0
    while done < samples:
        done += pass_samples(passes, samples - done, max_pass_samples)
        passes += 1
    return passes / samples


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
