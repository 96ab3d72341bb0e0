"""core/visibility_prepass.py's hemisphere rays as one compiled loop (core/jit.py): each
cache point's stratified directions (_directions) and the equal-area texel each falls in
(visibility_cache.texel_index), written as the float32 rays Embree takes. The NumPy code
built (points, rays, 3) float64 temporaries for these, and spent twice Embree's own time
on them. tests/test_compiled.py holds the two together.
"""
from __future__ import annotations

import numpy as np

from . import jit


@jit.kernel
def hemisphere_rays_kernel(normal, tangent, bitangent, shift, rays, res, golden, dirs, texel):
    """For point i and ray k (row i * rays + k of dirs (n * rays, 3) float32 and texel
    (n * rays,) int64): z = cos(theta) uniform with a per-point shift, phi on a golden-ratio
    lattice, in the frame (tangent, bitangent, normal)."""
    for i in range(normal.shape[0]):
        for k in range(rays):
            u1 = ((k + shift[i, 0]) / rays) % 1.0
            u2 = (k * golden + shift[i, 1]) % 1.0
            z = max(u1, 1e-4)
            s = np.sqrt(max(0.0, 1.0 - z * z))
            phi = 2.0 * np.pi * u2
            sc, ss = s * np.cos(phi), s * np.sin(phi)
            x = sc * tangent[i, 0] + ss * bitangent[i, 0] + z * normal[i, 0]
            y = sc * tangent[i, 1] + ss * bitangent[i, 1] + z * normal[i, 1]
            w = sc * tangent[i, 2] + ss * bitangent[i, 2] + z * normal[i, 2]
            row = i * rays + k
            dirs[row, 0], dirs[row, 1], dirs[row, 2] = x, y, w
            r = min(int((1.0 - min(max(w, -1.0), 1.0)) * 0.5 * res), res - 1)
            c = min(int((np.arctan2(y, x) / (2.0 * np.pi)) % 1.0 * res), res - 1)
            texel[row] = r * res + c
