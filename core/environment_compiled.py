"""core/environment.py's radiance lookup and core/environment_sampler.py's importance
sampler as compiled loops (core/jit.py), one direction at a time. The formulas are those
modules' NumPy ones (their docstrings give Cycles' conventions and the density);
tests/test_compiled.py holds the two together.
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


@jit.kernel(inline=True)
def _mapped(dirs, k, matrix, location, identity):
    """Direction k of dirs through the Mapping node, unit (0 for a zero vector)."""
    x, y, z = _unit(dirs[k, 0], dirs[k, 1], dirs[k, 2])
    if not identity:
        x, y, z = _unit(matrix[0, 0] * x + matrix[0, 1] * y + matrix[0, 2] * z + location[0],
                        matrix[1, 0] * x + matrix[1, 1] * y + matrix[1, 2] * z + location[1],
                        matrix[2, 0] * x + matrix[2, 1] * y + matrix[2, 2] * z + location[2])
    return x, y, z


@jit.kernel(inline=True)
def _lookup(image, u, v, strength, out, k):
    """out[k] = the bilinear REPEAT lookup of image (H, W, 3) float32 at Cycles' (u, v)
    in [0, 1] (v = 0 at the bottom), times strength."""
    H, W = image.shape[0], image.shape[1]
    fx, fy = u * W - 0.5, v * H - 0.5
    x0, y0 = np.floor(fx), np.floor(fy)
    tx, ty = np.float32(fx - x0), np.float32(fy - y0)
    # u, v in [0, 1]: x0 in [-1, W - 1], y0 in [-1, H - 1]; wrapped without a modulo
    # (the four integer divisions took about a tenth of the lookup)
    ix, iy = int(x0), int(y0)
    if ix < 0:
        ix += W
    if iy < 0:
        iy += H
    nix = ix + 1 if ix + 1 < W else 0
    niy = iy + 1 if iy + 1 < H else 0
    r0, r1 = H - 1 - iy, H - 1 - niy        # Cycles counts rows from the bottom
    for c in range(3):
        bottom = (_F1 - tx) * image[r0, ix, c] + tx * image[r0, nix, c]
        top = (_F1 - tx) * image[r1, ix, c] + tx * image[r1, nix, c]
        out[k, c] = ((_F1 - ty) * bottom + ty * top) * strength


@jit.kernel
def radiance_kernel(dirs, matrix, location, identity, image, strength, out):
    """Environment.radiance of world directions (N, 3) into out (N, 3) float32: the
    Mapping node, direction_to_equirect, then the bilinear REPEAT lookup of `image`
    (H, W, 3) float32, rows from the top; times `strength` (float32)."""
    for k in range(dirs.shape[0]):
        x, y, z = _mapped(dirs, k, matrix, location, identity)
        u = v = 0.0
        if x != 0.0 or y != 0.0 or z != 0.0:
            u = 0.5 - np.arctan2(y, x) / (2.0 * np.pi)
            v = 1.0 - np.arccos(min(max(z, -1.0), 1.0)) / np.pi
        _lookup(image, u, v, strength, out, k)


@jit.kernel
def radiance_pdf_kernel(dirs, matrix, identity, image, strength, nodes, z_edges, norm, out,
                        pdf):
    """radiance_kernel and pdf_kernel at once, for a map whose mapping is a rotation
    (with no location) and a sampler in its map space: one mapping and one atan2 and
    arccos serve both (the pair took about 40 ns, 40-60 % of either lookup)."""
    zero = np.zeros(3)
    for k in range(dirs.shape[0]):
        x, y, z = _mapped(dirs, k, matrix, zero, identity)
        if x == 0.0 and y == 0.0 and z == 0.0:
            _lookup(image, 0.0, 0.0, strength, out, k)
            pdf[k] = 0.0
            continue
        z = min(max(z, -1.0), 1.0)
        theta = np.arccos(z)
        u = 0.5 - np.arctan2(y, x) / (2.0 * np.pi)
        _lookup(image, u, 1.0 - theta / np.pi, strength, out, k)
        pdf[k] = _density(nodes, z_edges, z, theta, u) / norm


@jit.kernel(inline=True)
def _linear_inverse(xi, a, b):
    """environment_sampler._linear_inverse for one number."""
    den = a + np.sqrt((1.0 - xi) * a * a + xi * b * b)
    s = xi * (a + b) / den if den > 0.0 else xi
    return min(max(s, 0.0), 1.0)


@jit.kernel(inline=True)
def _to_world(x, y, z, q, rotated):
    if not rotated:
        return x, y, z
    x, y, z = _unit(x, y, z)
    return (x * q[0, 0] + y * q[1, 0] + z * q[2, 0],
            x * q[0, 1] + y * q[1, 1] + z * q[2, 1],
            x * q[0, 2] + y * q[1, 2] + z * q[2, 2])


@jit.kernel(inline=True)
def _upper_bound_guided(edges, guide, bins, x):
    """searchsorted(edges, x, side="right"), the search bounded by the cut-point table
    guide (bins + 1,) of edges over [0, edges[-1]] (IntervalIndex.first_above); the whole
    table is searched where rounding put x outside its bin's bounds."""
    n = edges.shape[0]
    g = min(max(int(x * (bins / edges[n - 1])), 0), bins - 1) if edges[n - 1] > 0.0 else 0
    lo, hi = guide[g], guide[g + 1]
    if (lo > 0 and edges[lo - 1] > x) or (hi < n and edges[hi] <= x):
        lo, hi = 0, n
    return _upper_bound(edges, lo, hi, x)


@jit.kernel
def sample_kernel(u, nodes, prefix, row_cdf, row_guide, column_guide, z_edges, norm, q,
                  rotated, wi, pdf, image, strength, radiance):
    """EnvironmentSampler.sample of u (N, 2) into wi (N, 3) and pdf (N,): nodes (H + 2, W)
    float32, prefix (H + 2, W + 1) and row_cdf (H + 2,) float64, with their cut-point
    tables row_guide (B + 1,) (IntervalIndex.first_above) and column_guide (H + 2, G + 1)
    (environment_sampler._first_above); q: the map's rotation to world (rotated) or
    unused. Unless radiance is empty, also the bilinear lookup of image (the map, in the
    sampler's space) times strength at each draw into radiance (N, 3) float32: the draw's
    (u, theta) are the lookup's, without mapping the direction back."""
    look = radiance.shape[0] > 0
    H1, W = row_cdf.shape[0] - 1, nodes.shape[1]
    G = column_guide.shape[1] - 1
    total = row_cdf[H1]
    below_total = np.nextafter(total, 0.0)
    for k in range(u.shape[0]):
        u0, u1 = u[k, 0], u[k, 1]
        u0 = min(max(u0, 0.0), 1.0) if np.isfinite(u0) else 0.0
        u1 = min(max(u1, 0.0), 1.0) if np.isfinite(u1) else 0.0
        t1 = min(u1 * total, below_total)
        r = _upper_bound_guided(row_cdf, row_guide, row_guide.shape[0] - 1, t1)
        r = min(max(r - 1, 0), H1 - 1)
        lo, hi = row_cdf[r], row_cdf[r + 1]
        fy = min(max((t1 - lo) / (hi - lo), 0.0), 1.0) if hi > lo else 0.0
        t = _linear_inverse(fy, prefix[r, W], prefix[r + 1, W])
        s = 1.0 - t
        end = s * prefix[r, W] + t * prefix[r + 1, W]
        target = min(u0 * end, np.nextafter(end, 0.0))
        # blend(c) <= target < blend(top). The blend's normalised sums are a mixture of
        # its two rows', so the column lies between where each row alone would put u0:
        # the rows' cut points bound it, if rounding agrees (else the whole row)
        g = min(int(u0 * G), G - 1)
        c = max(min(column_guide[r, g], column_guide[r + 1, g]) - 1, 0)
        top = min(max(column_guide[r, g + 1], column_guide[r + 1, g + 1]), W)
        if (s * prefix[r, c] + t * prefix[r + 1, c] > target
                or s * prefix[r, top] + t * prefix[r + 1, top] <= target):
            c, top = 0, W
        while c + 1 < top:
            mid = (c + top) >> 1
            if s * prefix[r, mid] + t * prefix[r + 1, mid] <= target:
                c = mid
            else:
                top = mid
        b0 = s * prefix[r, c] + t * prefix[r + 1, c]
        b1 = s * prefix[r, c + 1] + t * prefix[r + 1, c + 1]
        fx = min(max((target - b0) / (b1 - b0), 0.0), 1.0) if b1 > b0 else 0.0
        c1 = c + 1 if c + 1 < W else 0
        left = s * nodes[r, c] + t * nodes[r + 1, c]
        right = s * nodes[r, c1] + t * nodes[r + 1, c1]
        x = _linear_inverse(fx, left, right)
        z = min(max(z_edges[r] + t * (z_edges[r + 1] - z_edges[r]), -1.0), 1.0)
        uu = (c + x + 0.5) / W
        if uu >= 1.0:
            uu -= 1.0
        phi = np.pi - 2.0 * np.pi * uu
        sn = np.sqrt(max(0.0, (1.0 - z) * (1.0 + z)))
        wi[k, 0], wi[k, 1], wi[k, 2] = _to_world(sn * np.cos(phi), sn * np.sin(phi), z, q,
                                                 rotated)
        pdf[k] = ((1.0 - x) * left + x * right) / norm
        if look:
            _lookup(image, uu, 1.0 - np.arccos(z) / np.pi, strength, radiance, k)


@jit.kernel(inline=True)
def _density(nodes, z_edges, z, theta, u):
    """The unnormalised bilinear density at map-space cos theta z, theta and u."""
    H1, W = nodes.shape[0] - 1, nodes.shape[1]
    # node rows are even in angle: the cell row from theta, the blend from z
    r = min(max(int(np.floor(theta * ((H1 - 1) / np.pi) + 0.5)), 0), H1 - 1)
    z0, z1 = z_edges[r], z_edges[r + 1]
    t = min(max((z0 - z) / (z0 - z1), 0.0), 1.0)
    sc = u * W - 0.5            # in [-0.5, W - 0.5]: wrapped without a modulo
    if sc < 0.0:
        sc += W
    c = min(int(np.floor(sc)), W - 1)
    fx = min(max(sc - c, 0.0), 1.0)
    c1 = c + 1 if c + 1 < W else 0
    left = (1.0 - t) * nodes[r, c] + t * nodes[r + 1, c]
    right = (1.0 - t) * nodes[r, c1] + t * nodes[r + 1, c1]
    return (1.0 - fx) * left + fx * right


@jit.kernel
def pdf_kernel(wi, nodes, z_edges, norm, q, rotated, pdf):
    """EnvironmentSampler.pdf of world directions wi (N, 3) into pdf (N,)."""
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
        pdf[k] = _density(nodes, z_edges, z, np.arccos(z),
                          0.5 - np.arctan2(y, x) / (2.0 * np.pi)) / norm
