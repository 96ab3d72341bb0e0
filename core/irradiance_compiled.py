"""core/irradiance.py's lookup as a compiled loop (core/jit.py), one normal at a time:
the normal turned into map space, the grid read bilinearly in θ and φ, and the bright
cells' max(0, n·v) added. tests/test_irradiance.py holds it to the NumPy lookup."""
from __future__ import annotations

import math

import numpy as np

from . import jit
from .frames_compiled import unit


@jit.kernel
def lookup_kernel(normals, matrix, identity, grid, bright, out):
    """E of world unit normals (n, 3) into out (n, 3): map space by `matrix` (a scaled
    rotation, or `identity`), the (R, C, 3) grid over θ in [0, π] (rows, poles
    included) and φ in [0, 2π) (columns, wrapping), and the (3, 3B) bright vectors."""
    R, C = grid.shape[0], grid.shape[1]
    B = bright.shape[1] // 3
    for i in range(normals.shape[0]):
        x, y, z = normals[i, 0], normals[i, 1], normals[i, 2]
        if not identity:
            x, y, z = (matrix[0, 0] * x + matrix[0, 1] * y + matrix[0, 2] * z,
                       matrix[1, 0] * x + matrix[1, 1] * y + matrix[1, 2] * z,
                       matrix[2, 0] * x + matrix[2, 1] * y + matrix[2, 2] * z)
        x, y, z = unit(x, y, z, 0.0, 0.0, 0.0)
        theta = math.acos(min(1.0, max(-1.0, z)))
        phi = math.atan2(y, x)
        if phi < 0.0:
            phi += 2.0 * math.pi
        fy = theta / math.pi * (R - 1)
        fx = phi / (2.0 * math.pi) * C
        y0 = min(int(fy), R - 2)
        x0 = int(fx)
        wy, wx = fy - y0, fx - x0
        x0 = x0 % C
        x1 = (x0 + 1) % C
        for c in range(3):
            out[i, c] = ((1.0 - wy) * ((1.0 - wx) * grid[y0, x0, c] + wx * grid[y0, x1, c])
                         + wy * ((1.0 - wx) * grid[y0 + 1, x0, c] + wx * grid[y0 + 1, x1, c]))
        for b in range(B):
            for c in range(3):
                col = 3 * b + c
                d = x * bright[0, col] + y * bright[1, col] + z * bright[2, col]
                if d > 0.0:
                    out[i, c] += d
