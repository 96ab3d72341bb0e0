"""core/irradiance.py's lookup as a compiled loop (core/jit.py), one normal at a time:
the normal turned into map space, the padded grid read by a Catmull-Rom bicubic in θ
and φ, and the bright cells' max(0, n·v) added. tests/test_irradiance.py holds it to the
NumPy lookup."""
from __future__ import annotations

import math

from . import jit
from .frames_compiled import unit


@jit.kernel(inline=True)
def _weight(t, a):
    """Catmull-Rom weight of node a (0-3) for a point t in [0, 1) after node 1."""
    t2, t3 = t * t, t * t * t
    if a == 0:
        return -0.5 * t3 + t2 - 0.5 * t
    if a == 1:
        return 1.5 * t3 - 2.5 * t2 + 1.0
    if a == 2:
        return -1.5 * t3 + 2.0 * t2 + 0.5 * t
    return 0.5 * t3 - 0.5 * t2


@jit.kernel
def lookup_kernel(normals, matrix, identity, padded, bright, out):
    """E of world unit normals (n, 3) into out (n, 3): map space by `matrix` (a scaled
    rotation, or `identity`), the grid over θ in [0, π] (rows, poles included) and φ in
    [0, 2π) (columns) as irradiance._padded pads it ((R + 2, C + 3, 3)), and the
    (3, 3B) bright vectors."""
    R, C = padded.shape[0] - 2, padded.shape[1] - 3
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
        ty, tx = fy - y0, fx - x0
        x0 = x0 % C
        e0 = e1 = e2 = 0.0
        for a in range(4):
            wa = _weight(ty, a)
            for b in range(4):
                w = wa * _weight(tx, b)
                e0 += w * padded[y0 + a, x0 + b, 0]
                e1 += w * padded[y0 + a, x0 + b, 1]
                e2 += w * padded[y0 + a, x0 + b, 2]
        out[i, 0], out[i, 1], out[i, 2] = e0, e1, e2
        for b in range(B):
            for c in range(3):
                col = 3 * b + c
                d = x * bright[0, col] + y * bright[1, col] + z * bright[2, col]
                if d > 0.0:
                    out[i, c] += d
