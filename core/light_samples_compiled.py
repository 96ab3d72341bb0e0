"""A camera sample's light-sample arithmetic as compiled loops (core/jit.py): the MIS
combination of a technique's samples (core/strategies.py's estimate), and the shadow rays
of the lit ones and their sum into the pixel (core/camera_samples.py). Each replaces a
dozen NumPy passes over (points, light samples, 3) arrays, which at 16 light samples
took a quarter of a render. The NumPy code they replace is their reference;
tests/test_compiled.py holds the two together.
"""
from __future__ import annotations

import numpy as np

from . import jit


@jit.kernel
def contribution_kernel(f, radiance, pdfs, own, power, out):
    """f * radiance * w / p of technique `own`'s samples into out (N, 3): f (N, 3)
    float64, radiance (N, 3) float32, pdfs (T, N) every technique's density at them; w
    the balance (or power) heuristic, 1 for a single technique. Zero where the sample has
    no density or its value is not finite (a zero weight never meets an infinite
    radiance)."""
    T = pdfs.shape[0]
    for n in range(f.shape[0]):
        p = pdfs[own, n]
        scale = 0.0
        if p > 0.0:
            if T == 1:
                scale = 1.0 / p
            else:
                den = 0.0
                for t in range(T):
                    den += pdfs[t, n] * pdfs[t, n] if power else pdfs[t, n]
                if den > 0.0:
                    w = (p * p if power else p) / den
                    scale = w / p
        for c in range(3):
            x = 0.0
            if scale > 0.0:
                x = f[n, c] * np.float64(radiance[n, c]) * scale
                if not np.isfinite(x):
                    x = 0.0
            out[n, c] = x


@jit.kernel
def shadow_rays_kernel(position, ng, offsets, wi, contrib, origins, dirs, index):
    """The shadow rays of the lit samples (contrib (n, K, 3) not all zero) from points
    (n, 3) with geometric normals ng (n, 3) along wi (n, K, 3): origins and dirs (n * K, 3)
    float32, each origin moved off its point by offsets (n,) (Tracer.offset_at) on wi's
    side of the surface, as Tracer.spawn_origins does; index (n * K,) the flat sample of
    each; returns how many."""
    K = wi.shape[1]
    m = 0
    for i in range(wi.shape[0]):
        px, py, pz = position[i, 0], position[i, 1], position[i, 2]
        offset = offsets[i]
        for j in range(K):
            if contrib[i, j, 0] == 0.0 and contrib[i, j, 1] == 0.0 and contrib[i, j, 2] == 0.0:
                continue
            dx, dy, dz = wi[i, j, 0], wi[i, j, 1], wi[i, j, 2]
            side = 1.0 if ng[i, 0] * dx + ng[i, 1] * dy + ng[i, 2] * dz >= 0.0 else -1.0
            origins[m, 0] = np.float32(px + ng[i, 0] * side * offset)
            origins[m, 1] = np.float32(py + ng[i, 1] * side * offset)
            origins[m, 2] = np.float32(pz + ng[i, 2] * side * offset)
            dirs[m, 0], dirs[m, 1], dirs[m, 2] = np.float32(dx), np.float32(dy), np.float32(dz)
            index[m] = i * K + j
            m += 1
    return m


@jit.kernel
def add_light_kernel(total, contrib, index, blocked, control, lost):
    """total (n, 3) += the mean over its K light samples of contrib (n, K, 3), the samples
    index[r] (flat) counted where their ray r is not blocked; on the points where
    control (n,) is set, minus those whose ray is blocked instead (the irradiance control
    variate adds their unshadowed light apart). lost (n, 3) += the mean of the blocked
    ones, on every point."""
    K = contrib.shape[1]
    n = total.shape[0]
    acc = np.zeros((n, 3))
    gone = np.zeros((n, 3))
    for r in range(index.shape[0]):
        i, j = index[r] // K, index[r] % K
        if blocked[r]:
            for c in range(3):
                gone[i, c] += contrib[i, j, c]
            if control[i]:
                for c in range(3):
                    acc[i, c] -= contrib[i, j, c]
        elif not control[i]:
            for c in range(3):
                acc[i, c] += contrib[i, j, c]
    for i in range(n):
        for c in range(3):
            total[i, c] += acc[i, c] / K
            lost[i, c] += gone[i, c] / K
