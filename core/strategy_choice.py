"""Choices made per scene before the render, by a short pilot: the `auto` strategy
(whichever of `regions` and `mis` should give the cleaner image in the same time) and,
when Light Samples is 0 (automatic), how many light samples each camera sample draws.

Candidates are compared at equal cost, as a render spends its time: a short pilot
renders a sparse grid of pixels with each candidate and light-sample count, with as many
camera samples as a fixed budget of modelled cost buys at that count (PILOT_SAMPLES at 8
light samples with `mis`, 1 at 16, 5 at 2), with two seeds. The relative
variance of each pixel's mean comes from the two means' difference; times its cost it is
the error at equal time. Measured, not modelled per sample: a pixel's samples are one
stratified set of camera rays and light directions (core/sample_pattern.py), so how the
error falls with more of either is not 1 / N, and a model of the variance per sample
(camera part + light part / K, fitted at two counts at the same number of camera
samples) chose 16 light samples on the benchmark scenes where 4 to 8 gave 1.3 to 2.7
times less error at equal time (benchmarks/README.md, "Light samples at equal
time"). The counts are searched from 4 and 8 toward the side that falls, while it
falls; then, with Split Light Samples on, how the count is split between the strategy's
techniques (search_split: one keeps all of it, the others draw half or less). The cost
is a model, not a stopwatch, and the pilot has its own seeds, so a scene and its
settings always make the same choice whatever the render's seed (an animated seed must
not make a farm's frames flicker between strategies): CPU time per camera sample
relative to `mis` at 2 light samples, a per-camera-sample part plus a part per light
sample, measured on the sample scenes. The region sampler's per-point table adds a
part that grows with its M triangles. A tie goes to the cheaper candidate.
"""
from __future__ import annotations

import dataclasses
from typing import Callable, Optional

import numpy as np

from .scheduler import pass_samples
from .strategies import DEFAULT_LIGHT_SAMPLES, split_counts

# Many pixels at few samples: a few pixels (a curved mirror's glints of the sun) hold most
# of the error (on metal_sun the top 1 % of pixels hold 57-85 % of the relMSE), so 384
# pixels at 8 samples chose 16, 8 or 4 there with the pilot's seeds changed, where all
# the pixels' estimate ranked 4 first and 16 last; 1536 at 2, the same cost, chose the
# same count for every seed on three of the four benchmark scenes (benchmarks/README.md,
# "The pilot's pixels")
PILOT_PIXELS = 1536          # pixels on the pilot's grid, spread over the frame
PILOT_SAMPLES = 2            # camera samples per pilot pixel at BUDGET_LIGHT_SAMPLES with mis
BUDGET_LIGHT_SAMPLES = 8     # (the pilots' equal cost: PILOT_SAMPLES of mis at this count)
# the version of what a pilot measures, in its precompute cache key (core/plan.py): bump
# it when the measurement changes, so that no render reads another pilot's numbers
PILOT_FORMAT = 3
# the pilot's own two: the choice must not follow the render's seed
PILOT_SEEDS = (0x5EED, 0x5EED + 1)
LIGHT_SAMPLE_CHOICES = (1, 2, 4, 8, 16)
# once the count is chosen (with Split Light Samples on), the shares of it the techniques
# other than one may draw, tried from the first while the error falls: a technique that
# only guards another's weak spots costs a light sample's ray and arithmetic for little
# of the image. The right split gained 6-19 % at equal time at 8 spp; the pilot's few
# samples favour cheap splits that lose there (benchmarks/README.md, "The light samples
# split between techniques"), hence off by default
SPLIT_SHARES = (0.5, 0.25, 0.125)
# a render of fewer camera samples than this (about 20 pilots' worth: 320x240 at 4 spp)
# is too short for the count's pilot to pay for itself: it gets DEFAULT_LIGHT_SAMPLES
# (and `auto`'s pilot, if any, runs at that count alone). A time-limited render counts as
# long.
MIN_CAMERA_SAMPLES_TO_CHOOSE = 320 * 240 * 4
# Time per camera sample relative to mis at 2 light samples, at 2 threads, measured
# 2026-12-25 (session 21) by benchmarks/light_sample_count.py on the four benchmark
# scenes at 640x480, 8 spp, 1 to 16 light samples, fitted by least squares over all 40
# renders (benchmarks/README.md, "Light samples per camera sample"; within 22 % of every
# one): a part per camera sample (camera ray, surface, lobes; more for the regions'
# per-point setup) plus, per light sample, a part per technique (its sample, radiance and
# shadow ray) and one per pair of techniques (a density at another's direction): mis
# 0.46 + 0.27 K, regions 1.22 + 0.45 K, and for the regions the O(M) per-point weights
# and visibility factors (0.6-1.25 at M = 256, mean 0.9, measured 2026-12-22) times the
# tables built per camera sample. (Before session 20's speed-ups: mis 0.55 + 0.24 K,
# regions 0.75 + 0.45 K; the same choices on the four scenes' pilots.)
CAMERA_SAMPLE_COST = 0.46
REGIONS_CAMERA_SAMPLE_COST = 1.22
LIGHT_SAMPLE_COST_PER_TECHNIQUE = 0.122
DENSITY_COST = 0.014
REGIONS_COST_PER_256_TRIANGLES = 0.9


def relative_cost(name: str, triangles: int = 256, tables_per_sample: float = 1.0,
                  light_samples: int = 2, techniques: int = 2, shares=None) -> float:
    """Modelled CPU time per camera sample of a strategy with `techniques` techniques
    drawing `light_samples` directions each (or their `shares` of them, as
    Strategy.shares), in units of mis's at 2 light samples; the regions' per-point
    weights are built `tables_per_sample` times per camera sample."""
    per_direction = LIGHT_SAMPLE_COST_PER_TECHNIQUE + (techniques - 1) * DENSITY_COST
    light = per_direction * sum(split_counts(light_samples, shares, techniques))
    if name != "regions":
        return CAMERA_SAMPLE_COST + light
    return (REGIONS_CAMERA_SAMPLE_COST + light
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


def pilot_pixels(width: int, height: int, count=None) -> np.ndarray:
    """Pixel ids of a regular grid of about `count` (PILOT_PIXELS) pixels over the frame."""
    count = PILOT_PIXELS if count is None else count
    step = max(1.0, np.sqrt(width * height / max(count, 1)))
    xs = np.unique(np.minimum((np.arange(0, width, step) + step / 2).astype(np.int64), width - 1))
    ys = np.unique(np.minimum((np.arange(0, height, step) + step / 2).astype(np.int64), height - 1))
    return (ys[:, None] * width + xs[None, :]).reshape(-1)


def light_sample_choices(setting: int, camera_samples: int) -> tuple:
    """The counts the pilot may choose from: the setting's own when it gives one (> 0),
    else LIGHT_SAMPLE_CHOICES, or DEFAULT_LIGHT_SAMPLES alone for a short render
    (camera_samples: the render's, 0 for a time-limited one)."""
    if setting > 0:
        return (int(setting),)
    if 0 < camera_samples < MIN_CAMERA_SAMPLES_TO_CHOOSE:
        return (DEFAULT_LIGHT_SAMPLES,)
    return LIGHT_SAMPLE_CHOICES


def relative_variance(first: np.ndarray, second: np.ndarray) -> float:
    """Mean over pixels of the variance of a pixel's mean, relative to the mean, from two
    independent renders' means (first, second: (pixels, samples, 3)), in units of one
    sample's (times the samples), with the same 0.01 floor as relMSE."""
    a, b = first.mean(axis=1), second.mean(axis=1)
    mean = 0.5 * (a + b)
    return float(np.mean(0.5 * (a - b) ** 2 / (mean ** 2 + 1e-2))) * first.shape[1]


@dataclasses.dataclass
class Candidate:
    strategy: object          # core.strategies.Strategy
    cost: Callable            # (light samples, shares) -> relative_cost
    # the pilot's {(light samples, shares): (relative variance, camera samples per pixel)}
    # for what it measured (shares None: the even split), and the count and split chosen
    measured: dict = dataclasses.field(default_factory=dict)
    light_samples: int = 0
    shares: Optional[tuple] = None

    def variance(self, light_samples: int, shares=None) -> float:
        return self.measured[light_samples, shares][0]

    def error_at_equal_time(self, light_samples: int, shares=None) -> float:
        return self.cost(light_samples, shares) * self.variance(light_samples, shares)

    def counts(self, light_samples: int, shares=None) -> list[int]:
        return split_counts(light_samples, shares, len(self.strategy.techniques))

    def label(self, light_samples: int, shares=None, unit: str = "") -> str:
        """'8' + unit, or with a split '8' + unit + ' split 8/2'."""
        return f"{light_samples}{unit}" + ("" if shares is None else " split " + "/".join(
            str(n) for n in self.counts(light_samples, shares)))

    def measured_keys(self) -> list:
        """The (light samples, shares) measured, by count, the even split first."""
        return sorted(self.measured, key=lambda e: (e[0], e[1] or ()))


def pilot_samples(cost: Callable, light_samples: int, shares=None) -> int:
    """Camera samples per pilot pixel at `light_samples` (split by `shares`): what the
    pilots' budget buys."""
    budget = PILOT_SAMPLES * relative_cost("mis", light_samples=BUDGET_LIGHT_SAMPLES)
    return max(1, int(round(budget / cost(light_samples, shares))))


def search(choices, error: Callable) -> int:
    """The count of `choices` (ascending) of least error(k), evaluating few: the middle
    pair first (4 and 8 of the defaults), then onward to the side that was lower while
    the error falls (a tie goes to the fewer light samples)."""
    if len(choices) == 1:
        return choices[0]
    lo = min(len(choices) // 2, len(choices) - 2)
    if error(choices[lo]) <= error(choices[lo + 1]):
        best, step = lo, -1
    else:
        best, step = lo + 1, 1
    j = best + step
    while 0 <= j < len(choices) and error(choices[j]) < error(choices[best]):
        best, j = j, j + step
    return choices[best]


def search_split(techniques: int, light_samples: int, error: Callable) -> Optional[tuple]:
    """The split of `light_samples` between `techniques` of least error(shares) (None:
    the even one): each technique in turn keeps them all while the others draw
    SPLIT_SHARES[0] of them; the best of those, if no worse than the even split, has the
    others' share cut further while the error falls (a tie goes to fewer directions).
    Splits that round to the even split's counts, or to the last one tried, are skipped."""
    def split(keeper: int, share: float) -> tuple:
        return tuple(1.0 if i == keeper else share for i in range(techniques))

    def counts(shares) -> list[int]:
        return split_counts(light_samples, shares, techniques)
    first = [split(j, SPLIT_SHARES[0]) for j in range(techniques)] if techniques > 1 else []
    first = [s for s in first if counts(s) != counts(None)]
    if not first:
        return None
    least = error(None)
    errors = [error(s) for s in first]
    j = int(np.argmin(errors))
    if errors[j] > least:
        return None
    best, least = first[j], errors[j]
    keeper = best.index(1.0)
    for share in SPLIT_SHARES[1:]:
        s = split(keeper, share)
        if counts(s) == counts(best):
            break
        e = error(s)
        if e > least:
            break
        best, least = s, e
    return best


def choose(candidates: list[Candidate], shade: Callable, width: int, height: int,
           light_samples=LIGHT_SAMPLE_CHOICES, known=None, split: bool = False):
    """(the chosen Candidate, with its light_samples and shares set, and a line saying
    why). shade(strategy, light_samples, shares, pixel_ids, sample_idx, seed) gives the
    (n, 3) radiance of one camera sample per entry. `light_samples`: the counts a
    candidate may get (one count: that one, measured once); `split`: then search how the
    count is split between its techniques (search_split). `known`: per candidate,
    {(light samples, shares): (relative variance, camera samples)} an earlier pilot of
    the same scene measured (the precompute cache's), which are not measured again."""
    pixels = pilot_pixels(width, height)
    choices = tuple(sorted(set(int(k) for k in light_samples)))
    for i, c in enumerate(candidates):
        c.measured = dict(known[i]) if known else {}

        def error(k, shares=None, c=c):
            if (k, shares) not in c.measured:
                n = pilot_samples(c.cost, k, shares)
                pids = np.repeat(pixels, n)
                sidx = np.tile(np.arange(n), pixels.size)
                means = [shade(c.strategy, k, shares, pids, sidx, seed).reshape(
                    pixels.size, n, 3) for seed in PILOT_SEEDS]
                c.measured[k, shares] = (relative_variance(*means), n)
            return c.error_at_equal_time(k, shares)
        c.light_samples = search(choices, error)
        error(c.light_samples)          # measured even where there was no choice
        c.shares = (search_split(len(c.strategy.techniques), c.light_samples,
                                 lambda shares, c=c: error(c.light_samples, shares))
                    if split else None)
    best = min(candidates, key=lambda c: (c.error_at_equal_time(c.light_samples, c.shares),
                                          c.cost(c.light_samples, c.shares)))
    why = "; ".join(
        f"{c.strategy.name}: relative variance {c.variance(c.light_samples, c.shares):.3g} "
        f"x cost {c.cost(c.light_samples, c.shares):.2f} at "
        f"{c.label(c.light_samples, c.shares, ' light samples')}" for c in candidates)
    tried = " and ".join(f"{c.strategy.name} at " + ", ".join(
        f"{c.label(*key)} ({c.measured[key][1]} sample{'s' * (c.measured[key][1] != 1)})"
        for key in c.measured_keys()) for c in candidates)
    return best, (f"{best.strategy.name} at "
                  f"{best.label(best.light_samples, best.shares, ' light samples')} expected "
                  f"cleanest at equal time ({why}; pilot of {pixels.size} pixels x "
                  f"{len(PILOT_SEEDS)} seeds, light samples (camera samples) {tried})")
