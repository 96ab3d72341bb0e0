"""core/environment.py's radiance lookup and importance sampler as compiled loops
(core/jit.py), one direction at a time. The formulas are environment.py's NumPy ones (its
docstring gives Cycles' conventions); tests/test_compiled.py holds the two together.
"""
from __future__ import annotations

import numpy as np

from . import jit
from .frames_compiled import unit

_F1 = np.float32(1.0)


@jit.kernel(inline=True)
def _unit(x, y, z):
    return unit(x, y, z, 0.0, 0.0, 0.0)


@jit.kernel(inline=True)
def _upper_bound(edges, lo, hi, x):
    """searchsorted(edges[lo:hi], x, side="right") + lo: the first index in [lo, hi)
    whose edge is above x (hi if none)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        if edges[mid] <= x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@jit.kernel
def radiance_kernel(dirs, matrix, location, identity, image, strength, out):
    """Environment.radiance of world directions (N, 3) into out (N, 3) float32: the
    Mapping node, direction_to_equirect, then the bilinear REPEAT lookup of `image`
    (H, W, 3) float32, rows from the top; times `strength` (float32)."""
    H, W = image.shape[0], image.shape[1]
    for k in range(dirs.shape[0]):
        x, y, z = _unit(dirs[k, 0], dirs[k, 1], dirs[k, 2])
        if not identity:
            x, y, z = _unit(matrix[0, 0] * x + matrix[0, 1] * y + matrix[0, 2] * z + location[0],
                            matrix[1, 0] * x + matrix[1, 1] * y + matrix[1, 2] * z + location[1],
                            matrix[2, 0] * x + matrix[2, 1] * y + matrix[2, 2] * z + location[2])
        u = v = 0.0
        if x != 0.0 or y != 0.0 or z != 0.0:
            u = 0.5 - np.arctan2(y, x) / (2.0 * np.pi)
            v = 1.0 - np.arccos(min(max(z, -1.0), 1.0)) / np.pi
        fx, fy = u * W - 0.5, v * H - 0.5
        x0, y0 = np.floor(fx), np.floor(fy)
        tx, ty = np.float32(fx - x0), np.float32(fy - y0)
        ix, iy = int(x0) % W, int(y0) % H
        nix, niy = (ix + 1) % W, (iy + 1) % H
        r0, r1 = H - 1 - iy, H - 1 - niy        # Cycles counts rows from the bottom
        for c in range(3):
            bottom = (_F1 - tx) * image[r0, ix, c] + tx * image[r0, nix, c]
            top = (_F1 - tx) * image[r1, ix, c] + tx * image[r1, nix, c]
            out[k, c] = ((_F1 - ty) * bottom + ty * top) * strength


@jit.kernel
def sample_kernel(u, cdf, row_cdf, total, z_edges, u_edges, dz, dphi, q, rotated, wi, pdf):
    """EnvironmentSampler.sample of u (N, 2) into wi (N, 3) and pdf (N,); q: the map's
    rotation to world (rotated) or unused."""
    Hs, Ws = row_cdf.shape[0] - 1, u_edges.shape[0] - 1
    below_total = np.nextafter(total, 0.0)
    for k in range(u.shape[0]):
        u0, u1 = u[k, 0], u[k, 1]
        u0 = min(max(u0, 0.0), 1.0) if np.isfinite(u0) else 0.0
        u1 = min(max(u1, 0.0), 1.0) if np.isfinite(u1) else 0.0
        t1 = min(u1 * total, below_total)
        i = min(max(_upper_bound(row_cdf, 0, Hs + 1, t1) - 1, 0), Hs - 1)
        r0, r1 = row_cdf[i], row_cdf[i + 1]
        fy = min(max((t1 - r0) / (r1 - r0), 0.0), 1.0)
        t0 = min(max(r0 + u0 * (r1 - r0), r0), np.nextafter(r1, 0.0))
        c = _upper_bound(cdf, i * Ws, i * Ws + Ws + 1, t0) - 1
        c = min(max(c, i * Ws), i * Ws + Ws - 1)
        fx = min(max((t0 - cdf[c]) / (cdf[c + 1] - cdf[c]), 0.0), 1.0)
        j = c - i * Ws
        z = min(max(z_edges[i] + fy * (z_edges[i + 1] - z_edges[i]), -1.0), 1.0)
        phi = np.pi - 2.0 * np.pi * (u_edges[j] + fx * (u_edges[j + 1] - u_edges[j]))
        s = np.sqrt(max(0.0, (1.0 - z) * (1.0 + z)))
        x, y = s * np.cos(phi), s * np.sin(phi)
        if rotated:
            x, y, z = _unit(x, y, z)
            x, y, z = (x * q[0, 0] + y * q[1, 0] + z * q[2, 0],
                       x * q[0, 1] + y * q[1, 1] + z * q[2, 1],
                       x * q[0, 2] + y * q[1, 2] + z * q[2, 2])
        wi[k, 0], wi[k, 1], wi[k, 2] = x, y, z
        pdf[k] = (cdf[c + 1] - cdf[c]) / (total * (dz[i] * dphi[j]))


@jit.kernel
def pdf_kernel(wi, cdf, total, z_edges, u_edges, dz, dphi, q, rotated, pdf):
    """EnvironmentSampler.pdf of world directions wi (N, 3) into pdf (N,)."""
    Hs, Ws = z_edges.shape[0] - 1, u_edges.shape[0] - 1
    for k in range(wi.shape[0]):
        x, y, z = _unit(wi[k, 0], wi[k, 1], wi[k, 2])
        if x == 0.0 and y == 0.0 and z == 0.0:
            pdf[k] = 0.0
            continue
        if rotated:         # world -> map: d @ q.T
            x, y, z = (q[0, 0] * x + q[0, 1] * y + q[0, 2] * z,
                       q[1, 0] * x + q[1, 1] * y + q[1, 2] * z,
                       q[2, 0] * x + q[2, 1] * y + q[2, 2] * z)
        z = min(max(z, -1.0), 1.0)
        # z_edges decrease: row i holds z_edges[i + 1] <= z <= z_edges[i]; the rows are
        # (about) even in angle, so the row is guessed from it and the guess walked to the
        # exact count of edges >= z (what a binary search gives, in a step or two)
        g = 0 if z != z else min(max(int(np.arccos(z) / np.pi * Hs), 0), Hs)
        while g > 0 and z_edges[g - 1] < z:
            g -= 1
        while g <= Hs and z_edges[g] >= z:
            g += 1
        i = min(max(g - 1, 0), Hs - 1)
        uu = (0.5 - np.arctan2(y, x) / (2.0 * np.pi)) % 1.0
        # the columns likewise: the count of edges <= uu
        g = 0 if uu != uu else min(max(int(uu * Ws), 0), Ws)
        while g > 0 and u_edges[g - 1] > uu:
            g -= 1
        while g <= Ws and u_edges[g] <= uu:
            g += 1
        j = min(max(g - 1, 0), Ws - 1)
        c = i * Ws + j
        pdf[k] = (cdf[c + 1] - cdf[c]) / (total * (dz[i] * dphi[j]))
