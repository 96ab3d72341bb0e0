"""The film: per-pixel running means and variances of the camera samples, and the passes.

Means and M2 are kept with Chan et al.'s parallel update, so the image, its noise estimate
and the sample counts come out together. `window` is the part of the frame being rendered
(Blender's Render Region); the rest keeps 0 samples.
"""
from __future__ import annotations

import numpy as np

from . import film_compiled, jit
from .color import luminance
from .render_passes import PassFilm


def relmse_estimate(mean: np.ndarray, variance_of_mean: np.ndarray) -> float:
    """Expected relMSE of the image from its own variance (the metric benchmarks report)."""
    return float(np.mean(variance_of_mean / (mean ** 2 + 1e-2)))


class Film:
    def __init__(self, height: int, width: int, window: tuple[slice, slice],
                 transparent_background: bool = False, passes=()):
        h, w = height, width
        self.window = window
        self.transparent_background = transparent_background
        self.count = np.zeros((h, w), np.int64)
        self.mean = np.zeros((h, w, 3))
        self.m2 = np.zeros((h, w, 3))
        self.albedo = np.zeros((h, w, 3))
        self.normal = np.zeros((h, w, 3))
        self.coverage = np.zeros((h, w))     # share of camera samples that hit a surface
        # the render passes asked for (core/render_passes.py), or None
        self.passes = PassFilm(h, w, passes) if passes else None

    def add(self, rows: np.ndarray, cols: np.ndarray, values: np.ndarray, albedo: np.ndarray,
            normal: np.ndarray, coverage: np.ndarray, extra=None, first: bool = False):
        """Pixels (rows[i], cols[i]), each once, take m new samples: values, albedo,
        normal (n, m, 3), coverage (n, m); `extra` {pass: (n, m, width)} the render
        passes', `first` whether these are the pixels' first samples."""
        m = values.shape[1]
        at = (rows, cols)
        if self.passes is not None:
            self.passes.add(rows, cols, extra, self.count[at][:, None].astype(np.float64),
                            first)
        if jit.enabled:
            film_compiled.add_kernel(
                np.ascontiguousarray(rows, np.int64), np.ascontiguousarray(cols, np.int64),
                *(np.ascontiguousarray(a, np.float64) for a in (values, albedo, normal,
                                                                  coverage)),
                self.count, self.mean, self.m2, self.albedo, self.normal, self.coverage)
            return
        b_mean = values.mean(axis=1)
        b_m2 = ((values - b_mean[:, None, :]) ** 2).sum(axis=1)
        n_a = self.count[at][:, None].astype(np.float64)
        n = n_a + m
        delta = b_mean - self.mean[at]
        self.mean[at] += delta * (m / n)
        self.m2[at] += b_m2 + delta ** 2 * (n_a * m / n)
        self.albedo[at] += (albedo.sum(axis=1) - m * self.albedo[at]) / n
        self.normal[at] += (normal.sum(axis=1) - m * self.normal[at]) / n
        self.coverage[at] += (coverage.sum(axis=1) - m * self.coverage[at]) / n[:, 0]
        self.count[at] += m

    def variance_of_mean(self) -> np.ndarray:
        c = self.count[..., None].astype(np.float64)
        return np.where(c > 1, self.m2 / np.maximum(c - 1, 1) / np.maximum(c, 1), 0.0)

    def rgba(self) -> np.ndarray:
        """The image so far, (H, W, 4) float32; alpha is the mean of the samples' (0 where
        the world shows through a transparent film, or a holdout). Never below 0: a
        sample of the irradiance control variate can be (core/camera_samples.py), and a
        pixel of few of them with it, as no pixel of Cycles' is; the mean itself is kept
        as it is, unbiased, for the samples still to come."""
        rgba = np.empty(self.mean.shape[:2] + (4,), np.float32)
        rgba[..., :3] = np.maximum(self.mean, 0.0)
        rgba[..., 3] = self.coverage     # each sample's alpha (core/camera_samples.py)
        return rgba

    def relmse(self) -> float:
        """The estimated relMSE of the rendered window."""
        return relmse_estimate(self.mean[self.window], self.variance_of_mean()[self.window])

    def window_counts(self) -> np.ndarray:
        return self.count[self.window]

    def mean_luminance(self) -> float:
        return float(luminance(self.mean[self.window]).mean())
