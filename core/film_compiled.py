"""core/film.py's accumulation of a batch of camera samples as one compiled loop
(core/jit.py): the NumPy update gathers and scatters the pixels' five running means a
dozen times, about a twentieth of a `mis` render at 4 light samples. The NumPy code is
the reference; tests/test_compiled.py holds the two together.
"""
from __future__ import annotations

from . import jit


@jit.kernel
def add_kernel(rows, cols, values, albedo, normal, coverage, count, mean, m2, albedo_mean,
               normal_mean, coverage_mean):
    """Film.add of pixels (rows[i], cols[i]), each once, taking m samples: values,
    albedo, normal (n, m, 3) float64 and coverage (n, m) into the film's count (H, W)
    int64, mean, m2, albedo_mean, normal_mean (H, W, 3) and coverage_mean (H, W)."""
    m = values.shape[1]
    for i in range(rows.shape[0]):
        r, c = rows[i], cols[i]
        n_a = float(count[r, c])
        n = n_a + m
        for ch in range(3):
            s = 0.0
            for j in range(m):
                s += values[i, j, ch]
            b_mean = s / m
            b_m2 = 0.0
            for j in range(m):
                d = values[i, j, ch] - b_mean
                b_m2 += d * d
            delta = b_mean - mean[r, c, ch]
            mean[r, c, ch] += delta * (m / n)
            m2[r, c, ch] += b_m2 + delta * delta * (n_a * m / n)
            a = 0.0
            g = 0.0
            for j in range(m):
                a += albedo[i, j, ch]
                g += normal[i, j, ch]
            albedo_mean[r, c, ch] += (a - m * albedo_mean[r, c, ch]) / n
            normal_mean[r, c, ch] += (g - m * normal_mean[r, c, ch]) / n
        k = 0.0
        for j in range(m):
            k += coverage[i, j]
        coverage_mean[r, c] += (k - m * coverage_mean[r, c]) / n
        count[r, c] += m
