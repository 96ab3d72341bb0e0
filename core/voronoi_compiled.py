"""core/voronoi.py's 2D and 3D Voronoi as one compiled pass per point (core/jit.py): the
NumPy twin makes a dozen whole-array passes per neighbour cell, about 4.4 µs a point for
a 3D F1 (19 µs for Smooth F1's 125 cells).

The PCG hashes work on 32-bit signed values held in int64 and wrapped after each step,
which gives Cycles' numbers exactly. A 2D point is (x, y, 0) with one layer of cells.
"""
from __future__ import annotations

import numpy as np

from . import jit

F1, F2, SMOOTH_F1, DISTANCE_TO_EDGE, N_SPHERE_RADIUS = range(5)
EUCLIDEAN, MANHATTAN, CHEBYCHEV, MINKOWSKI = range(4)


@jit.kernel(inline=True)
def _wrap(x):
    """x as a 32-bit signed integer (two's complement wrap)."""
    return ((x + 2147483648) & 0xFFFFFFFF) - 2147483648


@jit.kernel(inline=True)
def _unit(h):
    return np.float64(np.float32(h & 0x7FFFFFFF) * np.float32(1.0 / 2147483648.0))


@jit.kernel
def _pcg2(x, y):
    x = _wrap(x * 1664525 + 1013904223)
    y = _wrap(y * 1664525 + 1013904223)
    x = _wrap(x + y * 1664525)
    y = _wrap(y + x * 1664525)
    x, y = x ^ (x >> 16), y ^ (y >> 16)
    x = _wrap(x + y * 1664525)
    y = _wrap(y + x * 1664525)
    return _unit(x), _unit(y)


@jit.kernel
def _pcg3(x, y, z):
    x = _wrap(x * 1664525 + 1013904223)
    y = _wrap(y * 1664525 + 1013904223)
    z = _wrap(z * 1664525 + 1013904223)
    x = _wrap(x + y * z)
    y = _wrap(y + z * x)
    z = _wrap(z + x * y)
    x, y, z = x ^ (x >> 16), y ^ (y >> 16), z ^ (z >> 16)
    x = _wrap(x + y * z)
    y = _wrap(y + z * x)
    z = _wrap(z + x * y)
    return _unit(x), _unit(y), _unit(z)


@jit.kernel(inline=True)
def _point(d, X, Y, Z):
    """The offset of cell (X, Y, Z)'s point."""
    if d == 2:
        a, b = _pcg2(X, Y)
        return a, b, 0.0
    return _pcg3(X, Y, Z)


@jit.kernel(inline=True)
def _distance(metric, exponent, x, y, z):
    """The length of (x, y, z) under the metric."""
    x, y, z = abs(x), abs(y), abs(z)
    if metric == EUCLIDEAN:
        return np.sqrt(x * x + y * y + z * z)
    if metric == MANHATTAN:
        return x + y + z
    if metric == CHEBYCHEV:
        return max(x, max(y, z))
    total = x ** exponent + y ** exponent
    if z != 0.0:
        total += z ** exponent
    return total ** (1.0 / exponent)


@jit.kernel
def _octave(d, feature, metric, exponent, randomness, smoothness, x, y, z):
    """(distance, colour r, g, b) of one octave of F1, F2 or Smooth F1."""
    cx, cy, cz = np.floor(x), np.floor(y), np.floor(z)
    lx, ly, lz = x - cx, y - cy, z - cz
    X, Y, Z = np.int64(cx), np.int64(cy), np.int64(cz)
    reach = 2 if feature == SMOOTH_F1 else 1
    depth = reach if d == 3 else 0
    if feature == SMOOTH_F1:
        dist, r, g, b = 8.0, 0.0, 0.0, 0.0
        for k in range(-depth, depth + 1):
            for j in range(-reach, reach + 1):
                for i in range(-reach, reach + 1):
                    px, py, pz = _point(d, X + i, Y + j, Z + k)
                    to_point = _distance(metric, exponent, i + px * randomness - lx,
                                         j + py * randomness - ly, k + pz * randomness - lz)
                    t = 0.5 + 0.5 * (dist - to_point) / smoothness
                    if not t > 0.0:         # (NaN too, as the NumPy twin)
                        t = 0.0
                    t = min(t, 1.0)
                    h = t * t * (3.0 - 2.0 * t)
                    correction = smoothness * h * (1.0 - h)
                    dist = (1.0 - h) * dist + h * to_point - correction
                    correction /= 1.0 + 3.0 * smoothness
                    cr, cg, cb = _pcg3(X + i, Y + j, Z + k) if d == 3 else _pcg3(X + i, Y + j, 0)
                    r = (1.0 - h) * r + h * cr - correction
                    g = (1.0 - h) * g + h * cg - correction
                    b = (1.0 - h) * b + h * cb - correction
        return dist, r, g, b
    f1, f2 = 8.0, 8.0
    i1, j1, k1, i2, j2, k2 = 0, 0, 0, 0, 0, 0
    for k in range(-depth, depth + 1):
        for j in range(-1, 2):
            for i in range(-1, 2):
                px, py, pz = _point(d, X + i, Y + j, Z + k)
                to_point = _distance(metric, exponent, i + px * randomness - lx,
                                     j + py * randomness - ly, k + pz * randomness - lz)
                if to_point < f1:
                    f2, i2, j2, k2 = f1, i1, j1, k1
                    f1, i1, j1, k1 = to_point, i, j, k
                elif to_point < f2:
                    f2, i2, j2, k2 = to_point, i, j, k
    if feature == F1:
        dist, i, j, k = f1, i1, j1, k1
    else:
        dist, i, j, k = f2, i2, j2, k2
    r, g, b = _pcg3(X + i, Y + j, Z + k) if d == 3 else _pcg3(X + i, Y + j, 0)
    return dist, r, g, b


@jit.kernel
def _edge(d, randomness, x, y, z):
    """One octave's distance to the nearest cell edge."""
    cx, cy, cz = np.floor(x), np.floor(y), np.floor(z)
    lx, ly, lz = x - cx, y - cy, z - cz
    X, Y, Z = np.int64(cx), np.int64(cy), np.int64(cz)
    depth = 1 if d == 3 else 0
    best, vx, vy, vz = 8.0, 0.0, 0.0, 0.0
    for k in range(-depth, depth + 1):
        for j in range(-1, 2):
            for i in range(-1, 2):
                px, py, pz = _point(d, X + i, Y + j, Z + k)
                ax, ay, az = i + px * randomness - lx, j + py * randomness - ly, k + pz * randomness - lz
                dd = ax * ax + ay * ay + az * az
                if dd < best:
                    best, vx, vy, vz = dd, ax, ay, az
    edge = 8.0
    for k in range(-depth, depth + 1):
        for j in range(-1, 2):
            for i in range(-1, 2):
                px, py, pz = _point(d, X + i, Y + j, Z + k)
                ax, ay, az = i + px * randomness - lx, j + py * randomness - ly, k + pz * randomness - lz
                qx, qy, qz = ax - vx, ay - vy, az - vz
                length2 = qx * qx + qy * qy + qz * qz
                if length2 > 0.0001:
                    along = ((vx + ax) / 2.0 * qx + (vy + ay) / 2.0 * qy
                             + (vz + az) / 2.0 * qz) / np.sqrt(length2)
                    edge = min(edge, along)
    return edge


@jit.kernel
def _sphere_radius(d, randomness, x, y, z):
    cx, cy, cz = np.floor(x), np.floor(y), np.floor(z)
    lx, ly, lz = x - cx, y - cy, z - cz
    X, Y, Z = np.int64(cx), np.int64(cy), np.int64(cz)
    depth = 1 if d == 3 else 0
    best, bx, by, bz, oi, oj, ok = 8.0, 0.0, 0.0, 0.0, 0, 0, 0
    for k in range(-depth, depth + 1):
        for j in range(-1, 2):
            for i in range(-1, 2):
                px, py, pz = _point(d, X + i, Y + j, Z + k)
                ax, ay, az = i + px * randomness, j + py * randomness, k + pz * randomness
                dist = np.sqrt((ax - lx) ** 2 + (ay - ly) ** 2 + (az - lz) ** 2)
                if dist < best:
                    best, bx, by, bz, oi, oj, ok = dist, ax, ay, az, i, j, k
    best, ox, oy, oz = 8.0, 0.0, 0.0, 0.0
    for k in range(-depth, depth + 1):
        for j in range(-1, 2):
            for i in range(-1, 2):
                if i == 0 and j == 0 and k == 0:
                    continue
                ci, cj, ck = i + oi, j + oj, k + ok
                px, py, pz = _point(d, X + ci, Y + cj, Z + ck)
                ax, ay, az = ci + px * randomness, cj + py * randomness, ck + pz * randomness
                dist = np.sqrt((bx - ax) ** 2 + (by - ay) ** 2 + (bz - az) ** 2)
                if dist < best:
                    best, ox, oy, oz = dist, ax, ay, az
    return np.sqrt((ox - bx) ** 2 + (oy - by) ** 2 + (oz - bz) ** 2) / 2.0


@jit.kernel(inline=True)
def _bounded(x):
    """As core/voronoi.py's _bounded: non-finite at 0, the rest within ±1e15."""
    if not np.isfinite(x):
        return 0.0
    return min(max(x, -1e15), 1e15)


@jit.kernel
def voronoi_kernel(points, d, feature, metric, exponent, randomness, smoothness, detail,
                   roughness, lacunarity, normalize, max_distance, out):
    """Per point of `points` (n, 3; a 2D point's z is 0): out[:, 0] the distance (the
    radius for N_SPHERE_RADIUS), out[:, 1:4] the colour; the octaves as voronoi()'s."""
    zero_input = detail == 0.0 or roughness == 0.0 or lacunarity == 0.0
    octaves = int(np.ceil(detail)) + 1
    rmd = detail - np.floor(detail)
    top = 0.5 + 0.5 * randomness
    for n in range(points.shape[0]):
        x, y, z = _bounded(points[n, 0]), _bounded(points[n, 1]), _bounded(points[n, 2])
        out[n, 1], out[n, 2], out[n, 3] = 0.0, 0.0, 0.0
        if feature == N_SPHERE_RADIUS:
            out[n, 0] = _sphere_radius(d, randomness, x, y, z)
            continue
        amplitude, scale = 1.0, 1.0
        if feature == DISTANCE_TO_EDGE:
            max_amplitude, dist = top, 8.0
            for i in range(octaves):
                octave = _edge(d, randomness, _bounded(x * scale), _bounded(y * scale),
                               _bounded(z * scale))
                if zero_input:
                    dist = octave
                    break
                if i <= detail:
                    max_amplitude = (1 - amplitude) * max_amplitude + amplitude * top / scale
                    dist = (1 - amplitude) * dist + amplitude * min(dist, octave / scale)
                    scale *= lacunarity
                    amplitude *= roughness
                elif rmd != 0.0:
                    lerp_amplitude = (1 - amplitude) * max_amplitude + amplitude * top / scale
                    max_amplitude = (1 - rmd) * max_amplitude + rmd * lerp_amplitude
                    lerp = (1 - amplitude) * dist + amplitude * min(dist, octave / scale)
                    dist = (1 - rmd) * dist + rmd * min(dist, lerp)
            out[n, 0] = dist / max_amplitude if normalize else dist
            continue
        max_amplitude, dist, r, g, b = 0.0, 0.0, 0.0, 0.0, 0.0
        for i in range(octaves):
            od, orr, og, ob = _octave(d, feature, metric, exponent, randomness, smoothness,
                                      _bounded(x * scale), _bounded(y * scale),
                                      _bounded(z * scale))
            if zero_input:
                max_amplitude, dist, r, g, b = 1.0, od, orr, og, ob
                break
            if i <= detail:
                max_amplitude += amplitude
                dist += od * amplitude
                r, g, b = r + orr * amplitude, g + og * amplitude, b + ob * amplitude
                scale *= lacunarity
                amplitude *= roughness
            elif rmd != 0.0:
                max_amplitude = (1 - rmd) * max_amplitude + rmd * (max_amplitude + amplitude)
                dist = (1 - rmd) * dist + rmd * (dist + od * amplitude)
                r = (1 - rmd) * r + rmd * (r + orr * amplitude)
                g = (1 - rmd) * g + rmd * (g + og * amplitude)
                b = (1 - rmd) * b + rmd * (b + ob * amplitude)
        if normalize:
            dist /= max_amplitude * max_distance
            r, g, b = r / max_amplitude, g / max_amplitude, b / max_amplitude
        out[n, 0], out[n, 1], out[n, 2], out[n, 3] = dist, r, g, b
