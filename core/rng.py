"""Counter-based random numbers: a value is a pure function of (seed, pixel, sample, dimension).

Because nothing is carried from one draw to the next, an image does not depend on how the
frame is cut into tiles, on the order tiles are rendered in, or on the number of threads.
The mixer is SplitMix64's finaliser, applied to a key that folds the counters together.
"""
from __future__ import annotations

import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)
_TO_UNIT = 1.0 / float(1 << 53)


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser on a uint64 array (wrapping arithmetic)."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


def stream_keys(seed: int, pixel_ids: np.ndarray, sample_index) -> np.ndarray:
    """One 64-bit key per (pixel, sample); shape broadcasts pixel_ids against sample_index."""
    with np.errstate(over="ignore"):
        s = mix64(np.asarray([seed & 0xFFFFFFFFFFFFFFFF], np.uint64))
        p = np.asarray(pixel_ids, np.uint64)
        k = mix64(s ^ (p * _GOLDEN))
        return mix64(k + np.asarray(sample_index, np.uint64) * _M2)


def uniforms(keys: np.ndarray, first_dim: int, count: int) -> np.ndarray:
    """Uniform floats in [0, 1), shape keys.shape + (count,), for dimensions first_dim.."""
    with np.errstate(over="ignore"):
        dims = np.arange(first_dim, first_dim + count, dtype=np.uint64) + np.uint64(1)
        x = mix64(keys[..., None] ^ (dims * _GOLDEN))
    return (x >> np.uint64(11)).astype(np.float64) * _TO_UNIT


class Dimensions:
    """Named ranges of random dimensions, so strategies never draw the same numbers twice."""
    PIXEL = 0          # 2: jitter inside the pixel
    # strategies draw from here on (each knows its own width); a multiple of 4, so that
    # each technique's four dimensions are one set of core/sobol.py's pattern
    STRATEGY = 4
