"""Cycles' Perlin noise and its fractals, vectorised over points (kernel/svm/noise.h,
fractal_noise.h; util/hash.h).

The gradient noise hashes each lattice corner with Bob Jenkins' lookup3 (its `final`
mix; `mix` too for four keys), picks a gradient from the hash's low bits, blends the
corners with the quintic fade, and scales the result to about [-1, 1] by the factors
the OSL authors measured. Coordinates wrap every 100000 as Cycles' do. The arithmetic
is float64 (Cycles': float32), so values agree to float32 rounding; the hashes of the
lattice corners are exact.

Points are (n, d) arrays for d = 1..4 dimensions.
"""
from __future__ import annotations

import numpy as np

_SCALE = {1: 0.25, 2: 0.6616, 3: 0.9820, 4: 0.8344}


def _rot(x: np.ndarray, k: int) -> np.ndarray:
    return (x << np.uint32(k)) | (x >> np.uint32(32 - k))


def _final(a, b, c):
    c = (c ^ b) - _rot(b, 14)
    a = (a ^ c) - _rot(c, 11)
    b = (b ^ a) - _rot(a, 25)
    c = (c ^ b) - _rot(b, 16)
    a = (a ^ c) - _rot(c, 4)
    b = (b ^ a) - _rot(a, 14)
    c = (c ^ b) - _rot(b, 24)
    return c


def _mix(a, b, c):
    a = (a - c) ^ _rot(c, 4)
    c = c + b
    b = (b - a) ^ _rot(a, 6)
    a = a + c
    c = (c - b) ^ _rot(b, 8)
    b = b + a
    a = (a - c) ^ _rot(c, 16)
    c = c + b
    b = (b - a) ^ _rot(a, 19)
    a = a + c
    c = (c - b) ^ _rot(b, 4)
    b = b + a
    return a, b, c


def hash_uint(*keys: np.ndarray) -> np.ndarray:
    """Cycles' hash_uint / hash_uint2 / 3 / 4 of 1-4 uint32 arrays."""
    n = len(keys)
    keys = [np.asarray(k, np.uint32) for k in keys]
    start = np.uint32(0xDEADBEEF + (n << 2) + 13)
    shape = np.broadcast_shapes(*(k.shape for k in keys))
    a = np.full(shape, start, np.uint32)
    b, c = a.copy(), a.copy()
    with np.errstate(over="ignore"):
        if n == 4:
            a, b, c = _mix(a + keys[0], b + keys[1], c + keys[2])
            return _final(a + keys[3], b, c)
        if n == 3:
            c = c + keys[2]
        if n >= 2:
            b = b + keys[1]
        return _final(a + keys[0], b, c)


def float_bits(x) -> np.ndarray:
    """The bits of float32 values as uint32 (Cycles' __float_as_uint)."""
    return np.asarray(x, np.float32).view(np.uint32)


def hash_floats_to_unit(*values) -> np.ndarray:
    """Cycles' hash_floatN_to_float of float32 numbers or arrays: lookup3 of their bits,
    to [0, 1] in float32 (a 0-d array for numbers)."""
    h = np.asarray(hash_uint(*(float_bits(v) for v in values)))
    return h.astype(np.float32) * np.float32(1.0 / 4294967296.0)


def _grad(h: np.ndarray, f: list) -> np.ndarray:
    """The corner gradients dotted with the offsets f (one (n,) array per axis)."""
    d = len(f)
    if d == 1:
        h = h & 15
        g = 1.0 + (h & 7)
        return np.where(h & 8, -g, g) * f[0]
    if d == 2:
        h = h & 7
        u = np.where(h < 4, f[0], f[1])
        v = 2.0 * np.where(h < 4, f[1], f[0])
        return np.where(h & 1, -u, u) + np.where(h & 2, -v, v)
    if d == 3:
        h = h & 15
        u = np.where(h < 8, f[0], f[1])
        v = np.where(h < 4, f[1], np.where((h == 12) | (h == 14), f[0], f[2]))
        return np.where(h & 1, -u, u) + np.where(h & 2, -v, v)
    h = h & 31
    u = np.where(h < 24, f[0], f[1])
    v = np.where(h < 16, f[1], f[2])
    s = np.where(h < 8, f[2], f[3])
    return np.where(h & 1, -u, u) + np.where(h & 2, -v, v) + np.where(h & 4, -s, s)


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def perlin(p: np.ndarray) -> np.ndarray:
    """Unscaled Perlin noise at points p (n, d)."""
    p = np.asarray(p, np.float64)
    d = p.shape[1]
    cell = np.floor(p)
    frac = p - cell
    corner = cell.astype(np.int64)
    fade = _fade(frac)
    # the 2^d corners' values, then blended axis by axis (x first, as Cycles' tri_mix)
    values = {}
    for bits in range(1 << d):
        offs = [(bits >> k) & 1 for k in range(d)]
        keys = [((corner[:, k] + offs[k]) & 0xFFFFFFFF).astype(np.uint32) for k in range(d)]
        values[bits] = _grad(hash_uint(*keys), [frac[:, k] - offs[k] for k in range(d)])
    for k in range(d):
        t = fade[:, k]
        values = {bits: (1.0 - t) * values[bits] + t * values[bits | (1 << k)]
                  for bits in values if not bits & (1 << k)}
    return values[0]


def snoise(p: np.ndarray) -> np.ndarray:
    """Cycles' signed noise snoise_Nd: about [-1, 1], wrapping every 100000."""
    p = np.fmod(np.asarray(p, np.float64), 100000.0)
    return _SCALE[p.shape[1]] * perlin(p)


def _as_points(x, n: int) -> np.ndarray:
    """A per-point parameter: a number, or an (n,) array, as an (n, 1) column."""
    return np.broadcast_to(np.asarray(x, np.float64).reshape(-1, 1), (n, 1))


def fbm(p, detail: float, roughness, lacunarity, normalize: bool) -> np.ndarray:
    n = p.shape[0]
    rough, lac = _as_points(roughness, n)[:, 0], _as_points(lacunarity, n)
    fscale, amp = np.ones((n, 1)), np.ones(n)
    maxamp, total = np.zeros(n), np.zeros(n)
    for _ in range(int(detail) + 1):
        total = total + snoise(fscale * p) * amp
        maxamp = maxamp + amp
        amp = amp * rough
        fscale = fscale * lac
    rmd = detail - np.floor(detail)
    if rmd == 0.0:
        return 0.5 * total / maxamp + 0.5 if normalize else total
    total2 = total + snoise(fscale * p) * amp
    if normalize:
        total, total2 = 0.5 * total / maxamp + 0.5, 0.5 * total2 / (maxamp + amp) + 0.5
    return (1 - rmd) * total + rmd * total2


def multi_fractal(p, detail: float, roughness, lacunarity) -> np.ndarray:
    n = p.shape[0]
    rough, lac = _as_points(roughness, n)[:, 0], _as_points(lacunarity, n)
    value, pwr = np.ones(n), np.ones(n)
    for _ in range(int(detail) + 1):
        value = value * (pwr * snoise(p) + 1.0)
        pwr = pwr * rough
        p = p * lac
    rmd = detail - np.floor(detail)
    if rmd != 0.0:
        value = value * (rmd * pwr * snoise(p) + 1.0)
    return value


def hetero_terrain(p, detail: float, roughness, lacunarity, offset) -> np.ndarray:
    n = p.shape[0]
    rough, lac = _as_points(roughness, n)[:, 0], _as_points(lacunarity, n)
    off = _as_points(offset, n)[:, 0]
    pwr = rough
    value = off + snoise(p)
    p = p * lac
    for _ in range(1, int(detail) + 1):
        value = value + (snoise(p) + off) * pwr * value
        pwr = pwr * rough
        p = p * lac
    rmd = detail - np.floor(detail)
    if rmd != 0.0:
        value = value + rmd * (snoise(p) + off) * pwr * value
    return value


def hybrid_multi_fractal(p, detail: float, roughness, lacunarity, offset, gain) -> np.ndarray:
    n = p.shape[0]
    rough, lac = _as_points(roughness, n)[:, 0], _as_points(lacunarity, n)
    off, gain = _as_points(offset, n)[:, 0], _as_points(gain, n)[:, 0]
    pwr, value, weight = np.ones(n), np.zeros(n), np.ones(n)
    active = np.ones(n, bool)
    for _ in range(int(detail) + 1):
        # Cycles leaves the loop where the weight falls to 0.001: those points stop here
        active &= weight > 0.001
        if not active.any():
            break
        weight = np.where(active, np.minimum(weight, 1.0), weight)
        signal = (snoise(p) + off) * pwr
        value = np.where(active, value + weight * signal, value)
        weight = np.where(active, weight * gain * signal, weight)
        pwr = np.where(active, pwr * rough, pwr)
        p = np.where(active[:, None], p * lac, p)
    rmd = detail - np.floor(detail)
    if rmd != 0.0:
        last = active & (weight > 0.001)
        signal = (snoise(p) + off) * pwr
        value = np.where(last, value + rmd * np.minimum(weight, 1.0) * signal, value)
    return value


def ridged_multi_fractal(p, detail: float, roughness, lacunarity, offset, gain) -> np.ndarray:
    n = p.shape[0]
    rough, lac = _as_points(roughness, n)[:, 0], _as_points(lacunarity, n)
    off, gain = _as_points(offset, n)[:, 0], _as_points(gain, n)[:, 0]
    pwr = rough
    signal = (off - np.abs(snoise(p))) ** 2
    value = signal
    for _ in range(1, int(detail) + 1):
        p = p * lac
        weight = np.clip(signal * gain, 0.0, 1.0)
        signal = (off - np.abs(snoise(p))) ** 2 * weight
        value = value + signal * pwr
        pwr = pwr * rough
    return value
