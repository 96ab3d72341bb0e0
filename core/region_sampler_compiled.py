"""core/region_sampler.py's per-point region table as one compiled loop (core/jit.py):
the vertex heights above each point's horizon, each triangle's visible fraction, the
weights from the maps and the visibility cache, the floor, and the cumulative sum, in
one pass over the triangles instead of a dozen (n, T) arrays. The formulas are
RegionTechnique._table's (tests/test_compiled.py holds the two together); only the
order of the float64 sums differs, and a density is exact for whichever table it is
read from.
"""
from __future__ import annotations

import numpy as np

from . import jit
from .tessellation_compiled import locate_one

_F0 = np.float32(0.0)
_F1 = np.float32(1.0)
_TINY = np.float32(1e-30)      # a visible triangle's fraction never rounds to 0
_CAP = np.float32(1e30)        # absurd HDRI values must not overflow a row's sum


@jit.kernel
def table_kernel(vertices, c0, c1, c2, normals, omega, w_diffuse, has_diffuse, w_glossy,
                 has_glossy, visibility, has_visibility, horizon_split, floor_share, cdf):
    """Cumulative, normalised triangle weights of each point into cdf (n, T) float64.

    vertices (V, 3) float64, c0/c1/c2 (T,) the triangles' corner vertices, normals (n, 3),
    omega (T,) float32 solid angles; w_diffuse, w_glossy, visibility (n, T) float32,
    each read only when its has_ flag is set."""
    n, T, V = normals.shape[0], omega.shape[0], vertices.shape[0]
    heights = np.empty(V)
    area = np.empty(T, np.float32)
    for i in range(n):
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        for v in range(V):
            heights[v] = vertices[v, 0] * nx + vertices[v, 1] * ny + vertices[v, 2] * nz
        total = 0.0
        area_total = 0.0
        for t in range(T):
            h0, h1, h2 = heights[c0[t]], heights[c1[t]], heights[c2[t]]
            visible = h0 > 0.0 or h1 > 0.0 or h2 > 0.0
            above = (np.float32(max(h0, 0.0)) + np.float32(max(h1, 0.0))) + np.float32(max(h2, 0.0))
            size = (np.float32(abs(h0)) + np.float32(abs(h1))) + np.float32(abs(h2))
            fraction = above / size if visible and size > _F0 else _F0
            if visible and fraction <= _F0:
                fraction = _TINY
            seen = fraction > _F0
            if horizon_split:
                area[t] = fraction * omega[t]
            else:
                area[t] = omega[t] if seen else _F0
            w = w_diffuse[i, t] if has_diffuse else _F0
            if has_glossy:
                w += w_glossy[i, t] * (fraction if horizon_split else (_F1 if seen else _F0))
            if has_diffuse and not seen:
                w = _F0
            if has_visibility:
                w *= visibility[i, t]
            if w > _CAP:
                w = _CAP
            cdf[i, t] = w
            total += w
            area_total += area[t]
        floor = (floor_share * total if total > 0.0 else 1.0) / (area_total if area_total > 0.0 else 1.0)
        floor32 = np.float32(floor) if np.isfinite(floor) else _F0
        running = 0.0
        for t in range(T):
            running += np.float32(np.float32(cdf[i, t]) + area[t] * floor32)
            cdf[i, t] = running
        if running > 0.0 and np.isfinite(running):
            for t in range(T):
                cdf[i, t] /= running
        cdf[i, T - 1] = 1.0


@jit.kernel(inline=True)
def _heights3(vertices, c0, c1, c2, tri, nx, ny, nz):
    """n . v of the triangle's three vertices, in region_sampler._heights's order."""
    a, b, c = c0[tri], c1[tri], c2[tri]
    return (nx * vertices[a, 0] + ny * vertices[a, 1] + nz * vertices[a, 2],
            nx * vertices[b, 0] + ny * vertices[b, 1] + nz * vertices[b, 2],
            nx * vertices[c, 0] + ny * vertices[c, 1] + nz * vertices[c, 2])


@jit.kernel(inline=True)
def _probability(cdf, row, tri):
    """RegionTechnique.probability of one triangle."""
    return cdf[row, tri] - (cdf[row, tri - 1] if tri > 0 else 0.0)


@jit.kernel(inline=True)
def _unit_or_zero(x, y, z):
    """spherical_triangle._unit: a zero vector stays zero."""
    length = np.sqrt(x * x + y * y + z * z)
    if length > 0.0:
        return x / length, y / length, z / length
    return x, y, z


@jit.kernel(inline=True)
def _orthogonal_part(vx, vy, vz, ax, ay, az):
    dx, dy, dz = vx - ax, vy - ay, vz - az
    s = dx * ax + dy * ay + dz * az
    return _unit_or_zero(dx - s * ax, dy - s * ay, dz - s * az)


@jit.kernel(inline=True)
def _triangle_point(tri, u0, u1, a, b, c, alpha, area, tan_half_ab, tan_half_ac, orth_ca, flat):
    """spherical_triangle.TriangleSampler.sample of one triangle: Arvo's map, or the flat
    map for tiny triangles."""
    if flat[tri]:
        r = np.sqrt(u0)
        wa, wb, wc = 1.0 - r, r * (1.0 - u1), r * u1
        return _unit_or_zero(wa * a[tri, 0] + wb * b[tri, 0] + wc * c[tri, 0],
                             wa * a[tri, 1] + wb * b[tri, 1] + wc * c[tri, 1],
                             wa * a[tri, 2] + wb * b[tri, 2] + wc * c[tri, 2])
    half = 0.5 * u0 * area[tri]
    x = np.sin(half) / (tan_half_ab[tri] * np.sin(alpha[tri] - half))
    if not np.isfinite(x):
        x = 0.0
    x = min(max(x, 0.0), tan_half_ac[tri])
    cos_b, sin_b = (1.0 - x * x) / (1.0 + x * x), 2.0 * x / (1.0 + x * x)
    px = cos_b * a[tri, 0] + sin_b * orth_ca[tri, 0]
    py = cos_b * a[tri, 1] + sin_b * orth_ca[tri, 1]
    pz = cos_b * a[tri, 2] + sin_b * orth_ca[tri, 2]
    bx, by, bz = b[tri, 0], b[tri, 1], b[tri, 2]
    one_minus_cos = u1 * 0.5 * ((px - bx) ** 2 + (py - by) ** 2 + (pz - bz) ** 2)
    sin_t = np.sqrt(min(max(one_minus_cos * (2.0 - one_minus_cos), 0.0), 1.0))
    ox, oy, oz = _orthogonal_part(px, py, pz, bx, by, bz)
    return _unit_or_zero((1.0 - one_minus_cos) * bx + sin_t * ox,
                         (1.0 - one_minus_cos) * by + sin_t * oy,
                         (1.0 - one_minus_cos) * bz + sin_t * oz)


@jit.kernel
def sample_kernel(u, rows, cdf, active, normals, vertices, c0, c1, c2, solid_angles,
                  horizon_split, a, b, c, alpha, area, tan_half_ab, tan_half_ac, orth_ca,
                  flat, wi, pdf, tri_out, u0_out, prob_out, cut):
    """RegionTechnique.sample for u (n, k, >= 2) into wi (n, k, 3) and pdf (n, k). A
    sample whose triangle the horizon cuts is left to the caller, with cut[i, j] set and
    its triangle, renormalised u0 and probability given."""
    n, k, T = u.shape[0], u.shape[1], cdf.shape[1]
    below_one = np.nextafter(1.0, 0.0)
    for i in range(n):
        row = rows[i]
        for j in range(k):
            x0 = u[i, j, 0]
            lo, hi = 0, T         # claim 8: count the cumulative values at or below u0
            while lo < hi:
                mid = (lo + hi) >> 1
                if cdf[row, mid] <= x0:
                    lo = mid + 1
                else:
                    hi = mid
            tri = min(lo, T - 1)
            prob = _probability(cdf, row, tri)
            start = cdf[row, tri] - prob
            u0 = min(max((x0 - start) / (prob if prob > 0.0 else 1.0), 0.0), below_one)
            tri_area = solid_angles[tri]
            is_cut = False
            if horizon_split:
                h0, h1, h2 = _heights3(vertices, c0, c1, c2, tri, normals[i, 0], normals[i, 1],
                                       normals[i, 2])
                top = max(h0, h1, h2)
                if not top > 0.0:
                    tri_area = 0.0
                is_cut = min(h0, h1, h2) < 0.0 and top > 0.0
            cut[i, j] = is_cut
            tri_out[i, j], u0_out[i, j], prob_out[i, j] = tri, u0, prob
            if is_cut:
                wi[i, j, 0] = wi[i, j, 1] = wi[i, j, 2] = 0.0
                pdf[i, j] = 0.0
                continue
            x, y, z = _triangle_point(tri, u0, u[i, j, 1], a, b, c, alpha, area, tan_half_ab,
                                      tan_half_ac, orth_ca, flat)
            p = prob / tri_area if tri_area > 0.0 else 0.0
            if not active[row]:
                p = 0.0
            if p > 0.0 and np.isfinite(x) and np.isfinite(y) and np.isfinite(z):
                wi[i, j, 0], wi[i, j, 1], wi[i, j, 2] = x, y, z
                pdf[i, j] = p
            else:
                wi[i, j, 0] = wi[i, j, 1] = wi[i, j, 2] = 0.0
                pdf[i, j] = 0.0


@jit.kernel
def pdf_kernel(wi, rows, cdf, active, normals, vertices, c0, c1, c2, solid_angles,
               horizon_split, first, second, nx, ny, nz, node_triangle, pdf, cut):
    """RegionTechnique.pdf of directions wi (n, k, 3) into pdf (n, k); a direction in a
    triangle the horizon cuts is left to the caller (cut[i, j] set, pdf 0)."""
    n, k = wi.shape[0], wi.shape[1]
    for i in range(n):
        row = rows[i]
        mx, my, mz = normals[i, 0], normals[i, 1], normals[i, 2]
        for j in range(k):
            x, y, z = wi[i, j, 0], wi[i, j, 1], wi[i, j, 2]
            pdf[i, j] = 0.0
            cut[i, j] = False
            if not (active[row] and np.isfinite(x) and np.isfinite(y) and np.isfinite(z)
                    and (x != 0.0 or y != 0.0 or z != 0.0)):
                continue
            if horizon_split and not (x * mx + y * my + z * mz >= 0.0):
                continue
            tri = locate_one(x, y, z, first, second, nx, ny, nz, node_triangle)
            prob = _probability(cdf, row, tri)
            tri_area = solid_angles[tri]
            if horizon_split:
                h0, h1, h2 = _heights3(vertices, c0, c1, c2, tri, mx, my, mz)
                top = max(h0, h1, h2)
                if not top > 0.0:
                    continue
                if min(h0, h1, h2) < 0.0:
                    cut[i, j] = True
                    continue
            if tri_area > 0.0:
                pdf[i, j] = prob / tri_area
