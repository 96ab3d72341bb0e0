"""Adaptive sampling: pixels whose noise has fallen below a threshold stop taking samples,
so that the render's time goes where the image is still noisy (Cycles' Noise Threshold).

After every pass from the minimum sample count on, each pixel's error is estimated from
its own samples: the standard error of its mean, summed over RGB, over the square root
of its summed mean (Cycles' measure, which takes the same ratio from the difference of
two half-sample images; for independent samples both estimate σ/√N). A pixel stops when
that error is below the threshold and so are its eight neighbours' (Cycles dilates the
unconverged pixels by one in x and in y the same way), so that a small bright detail
seen by one pixel keeps its neighbours sampling. A stopped pixel never restarts: its
samples stay a contiguous run of indices, and the image does not depend on threads or
tiles.

The minimum sample count guards the estimate: from a few samples a pixel whose rare
bright samples have not come yet looks converged. Cycles' automatic minimum,
ceil(16 / threshold^0.3) (64 at 0.01), counts samples of one light direction each; a
Tessera camera sample carries `light_samples` directions, so its automatic minimum is
that many light directions' worth of camera samples, and never fewer than
MIN_CAMERA_SAMPLES (the camera rays' own spread across the pixel needs its samples too).
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

MIN_CAMERA_SAMPLES = 8
ERROR_EPSILON = 1e-4        # Cycles' floor under the normalisation (a black pixel converges)


def automatic_min_samples(threshold: float, light_samples: int) -> int:
    """Camera samples before the first check, when the setting is 0 (automatic)."""
    cycles = max(4, math.ceil(16.0 / threshold ** 0.3))
    return max(MIN_CAMERA_SAMPLES, math.ceil(cycles / max(int(light_samples), 1)))


class AdaptiveSampling:
    """Which pixels of a window still take samples."""

    def __init__(self, threshold: float, min_samples: int):
        if not (threshold > 0 and math.isfinite(threshold)):
            raise ValueError(f"the noise threshold must be a positive number, got {threshold!r}")
        self.threshold = float(threshold)
        self.min_samples = max(int(min_samples), 1)

    @classmethod
    def for_settings(cls, settings, light_samples: int) -> Optional["AdaptiveSampling"]:
        """The settings' adaptive sampling, or None when it is off."""
        if not settings.use_adaptive_sampling:
            return None
        threshold = float(settings.adaptive_threshold)
        min_samples = int(settings.adaptive_min_samples) or automatic_min_samples(
            threshold, light_samples)
        return cls(threshold, min_samples)

    @staticmethod
    def pixel_error(mean: np.ndarray, variance_of_mean: np.ndarray) -> np.ndarray:
        """(h, w) error of each pixel from its (h, w, 3) mean and its mean's variance."""
        standard_error = np.sqrt(np.maximum(variance_of_mean, 0.0)).sum(axis=-1)
        level = np.sqrt(np.maximum(mean, 0.0).sum(axis=-1))
        return standard_error / (ERROR_EPSILON + level)

    def still_sampling(self, mean: np.ndarray, variance_of_mean: np.ndarray,
                       samples: int) -> np.ndarray:
        """(h, w) bool: the pixels that take the next pass's samples, after `samples` each
        (all of them before the minimum)."""
        if samples < self.min_samples:
            return np.ones(mean.shape[:2], bool)
        noisy = ~(self.pixel_error(mean, variance_of_mean) < self.threshold)   # NaN: noisy
        return _dilate(noisy)


def _dilate(mask: np.ndarray) -> np.ndarray:
    """mask or any of its 8 neighbours (a 3 x 3 box, clipped at the edges)."""
    out = mask.copy()
    out[1:, :] |= mask[:-1, :]
    out[:-1, :] |= mask[1:, :]
    rows = out.copy()
    out[:, 1:] |= rows[:, :-1]
    out[:, :-1] |= rows[:, 1:]
    return out
