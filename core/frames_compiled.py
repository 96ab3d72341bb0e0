"""core/frames.py's safe_normalize for one vector, for the compiled loops (core/jit.py)."""
from __future__ import annotations

import numpy as np

from . import jit


@jit.kernel(inline=True)
def unit(x, y, z, fx, fy, fz):
    """(x, y, z) / |(x, y, z)|, as frames.safe_normalize: a vector whose squared length
    overflows or underflows is first divided by its largest component; a zero or
    non-finite one gives the fallback (fx, fy, fz)."""
    length = np.sqrt(x * x + y * y + z * z)
    if length >= 1e-150 and length < np.inf:
        return x / length, y / length, z / length
    if np.isfinite(x) and np.isfinite(y) and np.isfinite(z) and (x != 0.0 or y != 0.0 or z != 0.0):
        m = max(abs(x), abs(y), abs(z))
        x, y, z = x / m, y / m, z / m
        length = np.sqrt(x * x + y * y + z * z)
    if length > 0.0 and length < np.inf:
        return x / length, y / length, z / length
    return fx, fy, fz
