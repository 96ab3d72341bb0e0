"""core/noise.py's Perlin noise and fractals as one compiled pass per point (core/jit.py):
the NumPy twin builds 2^d corner arrays per octave, about 1.5 µs a point for a 3D noise of
three octaves; here the corners stay in registers.

The hashes work on 32-bit values held in int64 and masked after each step (numba widens
small integers), which gives lookup3's numbers exactly.
"""
from __future__ import annotations

import numpy as np

from . import jit

MASK = 0xFFFFFFFF
FBM, MULTIFRACTAL, HYBRID_MULTIFRACTAL, RIDGED_MULTIFRACTAL, HETERO_TERRAIN = range(5)
_SCALE = (0.0, 0.25, 0.6616, 0.9820, 0.8344)


@jit.kernel(inline=True)
def _rot(x, k):
    return ((x << k) | (x >> (32 - k))) & MASK


@jit.kernel
def _final(a, b, c):
    c = ((c ^ b) - _rot(b, 14)) & MASK
    a = ((a ^ c) - _rot(c, 11)) & MASK
    b = ((b ^ a) - _rot(a, 25)) & MASK
    c = ((c ^ b) - _rot(b, 16)) & MASK
    a = ((a ^ c) - _rot(c, 4)) & MASK
    b = ((b ^ a) - _rot(a, 14)) & MASK
    c = ((c ^ b) - _rot(b, 24)) & MASK
    return c


@jit.kernel
def _hash1(kx):
    a = (0xDEADBEEF + (1 << 2) + 13 + kx) & MASK
    b = (0xDEADBEEF + (1 << 2) + 13) & MASK
    return _final(a, b, b)


@jit.kernel
def _hash2(kx, ky):
    start = (0xDEADBEEF + (2 << 2) + 13) & MASK
    return _final((start + kx) & MASK, (start + ky) & MASK, start)


@jit.kernel
def _hash3(kx, ky, kz):
    start = (0xDEADBEEF + (3 << 2) + 13) & MASK
    return _final((start + kx) & MASK, (start + ky) & MASK, (start + kz) & MASK)


@jit.kernel
def _hash4(kx, ky, kz, kw):
    start = (0xDEADBEEF + (4 << 2) + 13) & MASK
    a, b, c = (start + kx) & MASK, (start + ky) & MASK, (start + kz) & MASK
    # lookup3's mix
    a = ((a - c) & MASK) ^ _rot(c, 4)
    c = (c + b) & MASK
    b = ((b - a) & MASK) ^ _rot(a, 6)
    a = (a + c) & MASK
    c = ((c - b) & MASK) ^ _rot(b, 8)
    b = (b + a) & MASK
    a = ((a - c) & MASK) ^ _rot(c, 16)
    c = (c + b) & MASK
    b = ((b - a) & MASK) ^ _rot(a, 19)
    a = (a + c) & MASK
    c = ((c - b) & MASK) ^ _rot(b, 4)
    b = (b + a) & MASK
    return _final((a + kw) & MASK, b, c)


@jit.kernel(inline=True)
def _neg(v, bit):
    return -v if bit != 0 else v


@jit.kernel(inline=True)
def _fade(t):
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


@jit.kernel(inline=True)
def _lerp(a, b, t):
    return (1.0 - t) * a + t * b


@jit.kernel(inline=True)
def _grad1(h, x):
    h = h & 15
    return _neg(1.0 + (h & 7), h & 8) * x


@jit.kernel(inline=True)
def _grad2(h, x, y):
    h = h & 7
    u = x if h < 4 else y
    v = 2.0 * (y if h < 4 else x)
    return _neg(u, h & 1) + _neg(v, h & 2)


@jit.kernel(inline=True)
def _grad3(h, x, y, z):
    h = h & 15
    u = x if h < 8 else y
    v = y if h < 4 else (x if (h == 12 or h == 14) else z)
    return _neg(u, h & 1) + _neg(v, h & 2)


@jit.kernel(inline=True)
def _grad4(h, x, y, z, w):
    h = h & 31
    u = x if h < 24 else y
    v = y if h < 16 else z
    s = z if h < 8 else w
    return _neg(u, h & 1) + _neg(v, h & 2) + _neg(s, h & 4)


@jit.kernel(inline=True)
def _cell(x):
    """(the lattice corner's key, the fraction) of one coordinate."""
    f = np.floor(x)
    return np.int64(f) & MASK, x - f


@jit.kernel
def _perlin1(x):
    X, fx = _cell(x)
    return _lerp(_grad1(_hash1(X), fx), _grad1(_hash1((X + 1) & MASK), fx - 1.0), _fade(fx))


@jit.kernel
def _perlin2(x, y):
    X, fx = _cell(x)
    Y, fy = _cell(y)
    X1, Y1 = (X + 1) & MASK, (Y + 1) & MASK
    u, v = _fade(fx), _fade(fy)
    a = _lerp(_grad2(_hash2(X, Y), fx, fy), _grad2(_hash2(X1, Y), fx - 1.0, fy), u)
    b = _lerp(_grad2(_hash2(X, Y1), fx, fy - 1.0), _grad2(_hash2(X1, Y1), fx - 1.0, fy - 1.0), u)
    return _lerp(a, b, v)


@jit.kernel
def _perlin3_plane(X, X1, Y, Y1, Z, fx, fy, fz, u, v):
    a = _lerp(_grad3(_hash3(X, Y, Z), fx, fy, fz), _grad3(_hash3(X1, Y, Z), fx - 1.0, fy, fz), u)
    b = _lerp(_grad3(_hash3(X, Y1, Z), fx, fy - 1.0, fz),
              _grad3(_hash3(X1, Y1, Z), fx - 1.0, fy - 1.0, fz), u)
    return _lerp(a, b, v)


@jit.kernel
def _perlin3(x, y, z):
    X, fx = _cell(x)
    Y, fy = _cell(y)
    Z, fz = _cell(z)
    X1, Y1, Z1 = (X + 1) & MASK, (Y + 1) & MASK, (Z + 1) & MASK
    u, v = _fade(fx), _fade(fy)
    near = _perlin3_plane(X, X1, Y, Y1, Z, fx, fy, fz, u, v)
    far = _perlin3_plane(X, X1, Y, Y1, Z1, fx, fy, fz - 1.0, u, v)
    return _lerp(near, far, _fade(fz))


@jit.kernel      # a call: four of them pasted into _perlin4 took 30 s to compile
def _perlin4_plane(X, X1, Y, Y1, Z, W, fx, fy, fz, fw, u, v):
    a = _lerp(_grad4(_hash4(X, Y, Z, W), fx, fy, fz, fw),
              _grad4(_hash4(X1, Y, Z, W), fx - 1.0, fy, fz, fw), u)
    b = _lerp(_grad4(_hash4(X, Y1, Z, W), fx, fy - 1.0, fz, fw),
              _grad4(_hash4(X1, Y1, Z, W), fx - 1.0, fy - 1.0, fz, fw), u)
    return _lerp(a, b, v)


@jit.kernel
def _perlin4(x, y, z, w):
    X, fx = _cell(x)
    Y, fy = _cell(y)
    Z, fz = _cell(z)
    W, fw = _cell(w)
    X1, Y1, Z1, W1 = (X + 1) & MASK, (Y + 1) & MASK, (Z + 1) & MASK, (W + 1) & MASK
    u, v, t = _fade(fx), _fade(fy), _fade(fz)
    c0 = _lerp(_perlin4_plane(X, X1, Y, Y1, Z, W, fx, fy, fz, fw, u, v),
               _perlin4_plane(X, X1, Y, Y1, Z1, W, fx, fy, fz - 1.0, fw, u, v), t)
    c1 = _lerp(_perlin4_plane(X, X1, Y, Y1, Z, W1, fx, fy, fz, fw - 1.0, u, v),
               _perlin4_plane(X, X1, Y, Y1, Z1, W1, fx, fy, fz - 1.0, fw - 1.0, u, v), t)
    return _lerp(c0, c1, _fade(fw))


@jit.kernel(inline=True)
def _wrap(x):
    """fmod(x, 100000), without its cost where it changes nothing."""
    return x if abs(x) < 100000.0 else np.fmod(x, 100000.0)


@jit.kernel      # a call, not pasted in: the fractals reach it from a dozen places
def _snoise(d, x, y, z, w):
    x, y, z, w = _wrap(x), _wrap(y), _wrap(z), _wrap(w)
    if d == 1:
        return _SCALE[1] * _perlin1(x)
    if d == 2:
        return _SCALE[2] * _perlin2(x, y)
    if d == 3:
        return _SCALE[3] * _perlin3(x, y, z)
    return _SCALE[4] * _perlin4(x, y, z, w)


@jit.kernel
def _fractal(d, kind, x, y, z, w, detail, rough, lac, offset, gain, normalize):
    octaves = int(detail)
    rmd = detail - np.floor(detail)
    if kind == FBM:
        fscale, amp, maxamp, total = 1.0, 1.0, 0.0, 0.0
        for _ in range(octaves + 1):
            total += _snoise(d, fscale * x, fscale * y, fscale * z, fscale * w) * amp
            maxamp += amp
            amp *= rough
            fscale *= lac
        if rmd == 0.0:
            return 0.5 * total / maxamp + 0.5 if normalize else total
        total2 = total + _snoise(d, fscale * x, fscale * y, fscale * z, fscale * w) * amp
        if normalize:
            return _lerp(0.5 * total / maxamp + 0.5, 0.5 * total2 / (maxamp + amp) + 0.5, rmd)
        return _lerp(total, total2, rmd)
    if kind == MULTIFRACTAL:
        value, pwr = 1.0, 1.0
        for _ in range(octaves + 1):
            value *= pwr * _snoise(d, x, y, z, w) + 1.0
            pwr *= rough
            x, y, z, w = x * lac, y * lac, z * lac, w * lac
        if rmd != 0.0:
            value *= rmd * pwr * _snoise(d, x, y, z, w) + 1.0
        return value
    if kind == HETERO_TERRAIN:
        pwr = rough
        value = offset + _snoise(d, x, y, z, w)
        x, y, z, w = x * lac, y * lac, z * lac, w * lac
        for _ in range(1, octaves + 1):
            value += (_snoise(d, x, y, z, w) + offset) * pwr * value
            pwr *= rough
            x, y, z, w = x * lac, y * lac, z * lac, w * lac
        if rmd != 0.0:
            value += rmd * (_snoise(d, x, y, z, w) + offset) * pwr * value
        return value
    if kind == HYBRID_MULTIFRACTAL:
        pwr, value, weight = 1.0, 0.0, 1.0
        i = 0
        while weight > 0.001 and i <= octaves:
            weight = min(weight, 1.0)
            signal = (_snoise(d, x, y, z, w) + offset) * pwr
            pwr *= rough
            value += weight * signal
            weight *= gain * signal
            x, y, z, w = x * lac, y * lac, z * lac, w * lac
            i += 1
        if rmd != 0.0 and weight > 0.001:
            value += rmd * min(weight, 1.0) * (_snoise(d, x, y, z, w) + offset) * pwr
        return value
    pwr = rough                         # ridged multifractal
    signal = offset - abs(_snoise(d, x, y, z, w))
    signal *= signal
    value = signal
    for _ in range(1, octaves + 1):
        x, y, z, w = x * lac, y * lac, z * lac, w * lac
        weight = min(max(signal * gain, 0.0), 1.0)
        signal = offset - abs(_snoise(d, x, y, z, w))
        signal = signal * signal * weight
        value += signal * pwr
        pwr *= rough
    return value


@jit.kernel
def noise_kernel(points, d, kind, detail, rough, lac, offset, gain, normalize, distortion,
                 seeds, color, out):
    """Per point of `points` (n, 4; the domain's d axes, zeros after): the distortion
    (the shifts of seeds[0..d-1]), then out[:, 0] the fractal, and with `color`
    out[:, 1:3] the fractal at the shifts seeds[d] and seeds[d + 1]."""
    for i in range(points.shape[0]):
        x, y, z, w = points[i, 0], points[i, 1], points[i, 2], points[i, 3]
        if distortion != 0.0:
            sx = _snoise(d, x + seeds[0, 0], y + seeds[0, 1], z + seeds[0, 2], w + seeds[0, 3])
            sy, sz, sw = 0.0, 0.0, 0.0
            if d > 1:
                sy = _snoise(d, x + seeds[1, 0], y + seeds[1, 1], z + seeds[1, 2], w + seeds[1, 3])
            if d > 2:
                sz = _snoise(d, x + seeds[2, 0], y + seeds[2, 1], z + seeds[2, 2], w + seeds[2, 3])
            if d > 3:
                sw = _snoise(d, x + seeds[3, 0], y + seeds[3, 1], z + seeds[3, 2], w + seeds[3, 3])
            x, y = x + sx * distortion, y + sy * distortion
            z, w = z + sz * distortion, w + sw * distortion
        out[i, 0] = _fractal(d, kind, x, y, z, w, detail, rough, lac, offset, gain, normalize)
        if color:
            for k in range(2):
                s = d + k
                out[i, 1 + k] = _fractal(d, kind, x + seeds[s, 0], y + seeds[s, 1],
                                         z + seeds[s, 2], w + seeds[s, 3], detail, rough, lac,
                                         offset, gain, normalize)
