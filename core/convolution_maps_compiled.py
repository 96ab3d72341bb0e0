"""core/convolution_maps.py's cell moments as one compiled loop (core/jit.py): for each
cell of each triangle, its supersample directions (the arc fill-in of _grid_points), their
luminance (the pyramid's bilinear lookup) and the luminance-weighted moments, without the
(n, K, S, K, S, 3) temporaries of the NumPy code, which made the moments most of a map's
build and kept two build threads from running side by side. Same formulas as
_grid_points, _LuminancePyramid and _cell_moments; tests/test_compiled.py holds the two
together.
"""
from __future__ import annotations

import numpy as np

from . import jit
from .frames_compiled import unit


@jit.kernel(inline=True)
def _to_map(x, y, z, matrix, location, identity):
    """Environment.to_map of one direction."""
    x, y, z = unit(x, y, z, 0.0, 0.0, 1.0)
    if identity:
        return x, y, z
    return unit(matrix[0, 0] * x + matrix[0, 1] * y + matrix[0, 2] * z + location[0],
                matrix[1, 0] * x + matrix[1, 1] * y + matrix[1, 2] * z + location[1],
                matrix[2, 0] * x + matrix[2, 1] * y + matrix[2, 2] * z + location[2],
                0.0, 0.0, 1.0)


@jit.kernel
def cell_moments_kernel(start, end, flat, g1, share, omega, K, S, matrix, location, identity,
                        level, peaks, use_lum, peak_ratio, peak_floor, check_peaks,
                        mean, cov, energy, peaky):
    """Triangles n = start.shape[0]: start, end (n, K*S, 3) the u1 = 0 and u1 = 1 ends of
    each u0 line (sample_uniform's), flat (n,) whether to fill in along the chord, g1 (K*S,)
    the u1 coordinates, share (K, K) the cells' area shares, omega (n,) solid angles.
    level (H + 1, W + 1) float32 a padded pyramid level, peaks (H, W) its dilated maximum;
    use_lum False: luminance 1 everywhere. Writes mean (n, K*K, 3), cov (n, K*K, 6),
    energy (n, K*K) and, with check_peaks, peaky (n,)."""
    H, W = level.shape[0] - 1, level.shape[1] - 1
    SS = S * S
    p = np.empty((SS, 3))
    lum = np.empty(SS)
    plain = np.empty(6)          # the cell's plain and luminance-weighted second moments
    weighted = np.empty(6)
    for t in range(start.shape[0]):
        peaky[t] = False
        for ci in range(K):
            for cj in range(K):
                # the cell's supersamples, and the largest pixel their lookups touch
                peak = 0.0
                k = 0
                for a in range(S):
                    g = ci * S + a
                    sx, sy, sz = start[t, g, 0], start[t, g, 1], start[t, g, 2]
                    ex, ey, ez = end[t, g, 0], end[t, g, 1], end[t, g, 2]
                    dx, dy, dz = ex - sx, ey - sy, ez - sz
                    chord2 = 0.5 * (dx * dx + dy * dy + dz * dz)
                    c = ex * sx + ey * sy + ez * sz
                    side = unit(ex - c * sx, ey - c * sy, ez - c * sz, 0.0, 0.0, 0.0)
                    for b in range(S):
                        u1 = g1[cj * S + b]
                        if flat[t]:
                            x, y, z = unit((1.0 - u1) * sx + u1 * ex, (1.0 - u1) * sy + u1 * ey,
                                           (1.0 - u1) * sz + u1 * ez, 0.0, 0.0, 0.0)
                        else:
                            omc = u1 * chord2
                            sin_angle = np.sqrt(min(max(omc * (2.0 - omc), 0.0), 1.0))
                            x = (1.0 - omc) * sx + sin_angle * side[0]
                            y = (1.0 - omc) * sy + sin_angle * side[1]
                            z = (1.0 - omc) * sz + sin_angle * side[2]
                        p[k, 0], p[k, 1], p[k, 2] = x, y, z
                        value = 1.0
                        if use_lum:
                            mx, my, mz = _to_map(x, y, z, matrix, location, identity)
                            fx = (0.5 - np.arctan2(my, mx) * (1.0 / (2.0 * np.pi))) * W - 0.5
                            fy = (1.0 - np.arccos(min(max(mz, -1.0), 1.0)) * (1.0 / np.pi)) * H - 0.5
                            x0, y0 = np.floor(fx), np.floor(fy)
                            tx, ty = fx - x0, fy - y0
                            ix, iy = int(x0) % W, int(y0) % H
                            v00, v01 = level[iy, ix], level[iy, ix + 1]
                            v10, v11 = level[iy + 1, ix], level[iy + 1, ix + 1]
                            value = ((1.0 - ty) * (v00 + tx * (v01 - v00))
                                     + ty * (v10 + tx * (v11 - v10)))
                            if check_peaks:
                                peak = max(peak, peaks[int(np.rint(fy)) % H, int(np.rint(fx)) % W])
                        lum[k] = value
                        k += 1
                # moments about the plain centre keep their precision for tiny cells
                cx = cy = cz = 0.0
                for k in range(SS):
                    cx += p[k, 0]
                    cy += p[k, 1]
                    cz += p[k, 2]
                cx, cy, cz = cx / SS, cy / SS, cz / SS
                total = 0.0
                lx = ly = lz = 0.0
                plain[:] = 0.0
                weighted[:] = 0.0
                for k in range(SS):
                    vx, vy, vz = p[k, 0] - cx, p[k, 1] - cy, p[k, 2] - cz
                    w = lum[k]
                    q0, q1, q2 = vx * vx, vy * vy, vz * vz
                    q3, q4, q5 = vx * vy, vx * vz, vy * vz
                    plain[0] += q0
                    plain[1] += q1
                    plain[2] += q2
                    plain[3] += q3
                    plain[4] += q4
                    plain[5] += q5
                    total += w
                    lx += w * vx
                    ly += w * vy
                    lz += w * vz
                    weighted[0] += w * q0
                    weighted[1] += w * q1
                    weighted[2] += w * q2
                    weighted[3] += w * q3
                    weighted[4] += w * q4
                    weighted[5] += w * q5
                cell = ci * K + cj
                if check_peaks and peak > peak_ratio * (total / SS) + peak_floor:
                    peaky[t] = True
                energy[t, cell] = total * (omega[t] * share[ci, cj] / SS)
                shift_x = shift_y = shift_z = 0.0
                if total > 0.0:
                    shift_x, shift_y, shift_z = lx / total, ly / total, lz / total
                # a supersample's own sub-cell spread, which the samples cannot see
                sub = 1.0 / (SS - 1)
                for j in range(6):
                    plain[j] /= SS
                    cov[t, cell, j] = (weighted[j] / total if total > 0.0 else plain[j]) \
                        + plain[j] * sub
                cov[t, cell, 0] -= shift_x * shift_x
                cov[t, cell, 1] -= shift_y * shift_y
                cov[t, cell, 2] -= shift_z * shift_z
                cov[t, cell, 3] -= shift_x * shift_y
                cov[t, cell, 4] -= shift_x * shift_z
                cov[t, cell, 5] -= shift_y * shift_z
                shorten = 1.0 - 0.5 * (plain[0] + plain[1] + plain[2]) * sub
                mean[t, cell, 0] = (cx + shift_x) * shorten
                mean[t, cell, 1] = (cy + shift_y) * shorten
                mean[t, cell, 2] = (cz + shift_z) * shorten


@jit.kernel
def lobe_sums_kernel(mean, cov, weight, free, forms, nodes_per_tri, diffuse, a2, columns, out):
    """out[f, columns[t]] = sum over triangle t's nodes of weight x the lobe's mean over the
    node's cell at free direction f (LobeSpec._cell_mean, from the cell's mean direction
    and the spread of f . w), for nodes mean (N, 3), cov (N, 6), weight (N,) (energy x
    the lobe's scale), free directions (3, F) and their quadratic forms (6, F) by
    component (contiguous rows, so that the loop over f runs in SIMD lanes), all float32
    as the NumPy blocks are; diffuse False: glossy with alpha^2 = a2."""
    F = free.shape[1]
    acc = np.empty(F, np.float32)
    zero, three, four = np.float32(0.0), np.float32(3.0), np.float32(4.0)
    tiny, one = np.float32(1e-30), np.float32(1.0)
    A, B = np.float32(1.0 + a2), np.float32(1.0 - a2)
    floor = np.float32(2.0 * a2)
    fx, fy, fz = free[0], free[1], free[2]
    q0, q1, q2, q3, q4, q5 = forms[0], forms[1], forms[2], forms[3], forms[4], forms[5]
    for t in range(columns.shape[0]):
        acc[:] = zero
        for node in range(t * nodes_per_tri, (t + 1) * nodes_per_tri):
            mx, my, mz = mean[node, 0], mean[node, 1], mean[node, 2]
            c0, c1, c2 = cov[node, 0], cov[node, 1], cov[node, 2]
            c3, c4, c5 = cov[node, 3], cov[node, 4], cov[node, 5]
            w = weight[node]
            if diffuse:
                for f in range(F):
                    x = mx * fx[f] + my * fy[f] + mz * fz[f]
                    var = (c0 * q0[f] + c1 * q1[f] + c2 * q2[f]
                           + c3 * q3[f] + c4 * q4[f] + c5 * q5[f])
                    spread = np.sqrt(three * (var if var > zero else zero))
                    h = x + spread
                    h = h if h > zero else zero
                    cut = h * h / (four * (spread if spread > tiny else tiny))
                    # x where the cell lies wholly above the horizon
                    acc[f] += w * (x if x >= spread else cut)
            else:
                for f in range(F):
                    x = mx * fx[f] + my * fy[f] + mz * fz[f]
                    var = (c0 * q0[f] + c1 * q1[f] + c2 * q2[f]
                           + c3 * q3[f] + c4 * q4[f] + c5 * q5[f])
                    spread = np.sqrt(three * (var if var > zero else zero))
                    t0 = A - B * x
                    s = B * spread
                    low = t0 - s
                    acc[f] += w * (one / ((t0 + s) * (low if low > floor else floor)))
        column = columns[t]
        for f in range(F):
            out[f, column] = acc[f]
