"""Spherical triangles: solid angle, inside test, uniform sampling, clipping by a horizon.

Every function is vectorised: vertices are unit float64 vectors with a last axis of 3 and
broadcast against each other. A triangle (a, b, c) is "counter-clockwise" when
det(a, b, c) > 0, i.e. seen from outside the sphere its vertices turn left.

Uniform sampling is Arvo's area-preserving map of the unit square (J. Arvo, "Stratified
sampling of spherical triangles", SIGGRAPH 1995): u0 sweeps the area from the edge AB,
fixing a point C' on the arc AC, and u1 places the sample on the arc from B to C'. C' is
found from the tangent of its half arc rather than Arvo's cosine, which loses half the
digits near A (slivers and needles, as clipping makes them). Two more guards: triangles under about 1e-4 radians across are sampled through the flat
triangle (the projection's distortion there is ~1e-8, less than Arvo's cancellation), and
the vertex with the best-conditioned angle plays A. `TriangleSampler` is the same map for
a fixed set of triangles (a tessellation's), their per-triangle quantities computed once.
"""
from __future__ import annotations

import numpy as np

from .frames import dot

# below this chord length the gnomonic (flat) map is more accurate than Arvo's formulas
_FLAT_CHORD = 1e-4


def det3(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """a . (b x c) over the last axis, as a . ((b - a) x (c - a)): the same number, but the
    differences keep its relative precision when the three points are close."""
    return dot(a, np.cross(b - a, c - a))


def solid_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Area of the spherical triangle (Van Oosterom & Strackee 1983), in [0, 2 pi).

    With det3's differences, the atan2 form keeps full relative precision for tiny
    triangles, where the angle-sum formula (alpha + beta + gamma - pi) cancels."""
    num = np.abs(det3(a, b, c))
    den = 1.0 + dot(a, b) + dot(b, c) + dot(c, a)
    return 2.0 * np.arctan2(num, den)


def orient(a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """The same triangles with b and c swapped where needed so that det(a, b, c) >= 0."""
    flip = (det3(a, b, c) < 0)[..., None]
    return a, np.where(flip, c, b), np.where(flip, b, c)


def contains(a: np.ndarray, b: np.ndarray, c: np.ndarray, w: np.ndarray) -> np.ndarray:
    """w inside the closed counter-clockwise triangle (a, b, c)."""
    return (det3(a, b, w) >= 0) & (det3(b, c, w) >= 0) & (det3(c, a, w) >= 0)


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _orthogonal_part(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The unit direction of v's component orthogonal to the unit vector `axis` (from
    v - axis, which keeps its precision when v is close to axis)."""
    d = v - axis
    return _unit(d - dot(d, axis)[..., None] * axis)


def _corner_angles(a, b, c):
    """Interior angles at a, b, c (atan2 of the edge-plane normals: no acos cancellation)."""
    n_ab, n_bc, n_ca = _unit(np.cross(a, b)), _unit(np.cross(b, c)), _unit(np.cross(c, a))

    def between(p, q):
        return np.arctan2(np.linalg.norm(np.cross(p, q), axis=-1), dot(p, q))
    return between(n_ab, -n_ca), between(n_bc, -n_ab), between(n_ca, -n_bc)


def _arvo_setup(a, b, c):
    """The parts of Arvo's map that depend on the triangle only: tan(|AB|/2), tan(|AC|/2)
    and the unit direction of C orthogonal to A."""
    with np.errstate(divide="ignore", invalid="ignore"):
        tan_half_ab = np.linalg.norm(a - b, axis=-1) / np.linalg.norm(a + b, axis=-1)
        tan_half_ac = np.linalg.norm(a - c, axis=-1) / np.linalg.norm(a + c, axis=-1)
    return tan_half_ab, tan_half_ac, _orthogonal_part(c, a)


def _arvo_map(a, b, alpha, area, tan_half_ab, tan_half_ac, orth_ca, u0, u1):
    """Arvo's map for triangles whose vertex a has the interior angle alpha, given
    _arvo_setup's parts."""
    # C' on the arc AC closes the sub-triangle (A, B, C') of area E = u0 * area. With the
    # included angle alpha: tan(|AC'|/2) = sin(E/2) / (tan(|AB|/2) sin(alpha - E/2)). The
    # tangent of the half arc keeps C' precise near A, where a cosine would not.
    half = 0.5 * u0 * area
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.sin(half) / (tan_half_ab * np.sin(alpha - half))
    x = np.clip(np.where(np.isfinite(x), x, 0.0), 0.0, tan_half_ac)
    cos_b, sin_b = (1.0 - x * x) / (1.0 + x * x), 2.0 * x / (1.0 + x * x)
    c_prime = cos_b[..., None] * a + sin_b[..., None] * orth_ca
    # 1 - cos(theta) from the chord, which keeps its precision for short arcs
    one_minus_cos = u1 * 0.5 * np.sum((c_prime - b) ** 2, axis=-1)
    sin_theta = np.sqrt(np.clip(one_minus_cos * (2.0 - one_minus_cos), 0.0, 1.0))
    p = (1.0 - one_minus_cos)[..., None] * b + sin_theta[..., None] * _orthogonal_part(c_prime, b)
    return _unit(p)


def _flat(a, b, c, u0, u1):
    """Uniform on the flat triangle, projected: exact to O(size^2) for tiny triangles."""
    r = np.sqrt(u0)
    p = (1.0 - r)[..., None] * a + (r * (1.0 - u1))[..., None] * b + (r * u1)[..., None] * c
    return _unit(p)


def _best_corner_first(a, b, c):
    """The triangle's vertices rotated so that the corner whose angle has the largest sine
    (it divides least badly in Arvo's map) comes first, and that angle. Rotating keeps the
    orientation."""
    verts = np.stack([a, b, c], axis=-2)                       # (..., 3 vertices, 3)
    angles = np.stack(_corner_angles(a, b, c), axis=-1)        # (..., 3)
    k = np.argmax(np.sin(angles), axis=-1)
    order = (k[..., None] + np.arange(3)) % 3
    v = np.take_along_axis(verts, order[..., None], axis=-2)
    alpha = np.take_along_axis(angles, k[..., None], axis=-1)[..., 0]
    return v[..., 0, :], v[..., 1, :], v[..., 2, :], alpha


def _longest_chord(a, b, c):
    return np.maximum(np.maximum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(b - c, axis=-1)),
                      np.linalg.norm(c - a, axis=-1))


def sample_uniform(a: np.ndarray, b: np.ndarray, c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Map u in [0,1)^2 (..., 2) onto the triangle, preserving area: density 1/solid_angle."""
    lead = np.broadcast_shapes(a.shape[:-1], b.shape[:-1], c.shape[:-1], u.shape[:-1])
    a, b, c = (np.broadcast_to(x, lead + (3,)) for x in (a, b, c))
    u = np.broadcast_to(u, lead + (2,))
    shape = a.shape
    a2, b2, c2, alpha = _best_corner_first(a, b, c)
    area = solid_angle(a2, b2, c2)
    u0, u1 = u[..., 0], u[..., 1]
    out = np.where((_longest_chord(a2, b2, c2) < _FLAT_CHORD)[..., None], _flat(a2, b2, c2, u0, u1),
                   _arvo_map(a2, b2, alpha, area, *_arvo_setup(a2, b2, c2), u0, u1))
    return out.reshape(shape)


class TriangleSampler:
    """sample_uniform for a fixed set of triangles (T, 3, 3), with everything that depends
    on a triangle alone (its best corner, angle, area, half-arc tangents, ...) computed once.

    sample(index, u0, u1) equals sample_uniform(*triangles[index], u) bit for bit: the same
    operations on the same numbers, only the per-triangle ones are gathered from tables
    instead of recomputed for every sample (they are most of sample_uniform's cost)."""

    def __init__(self, triangles: np.ndarray):
        triangles = np.asarray(triangles, np.float64)
        a2, b2, c2, alpha = _best_corner_first(triangles[:, 0], triangles[:, 1], triangles[:, 2])
        self.a, self.b, self.c = (np.ascontiguousarray(v) for v in (a2, b2, c2))
        self.alpha = alpha
        self.area = solid_angle(self.a, self.b, self.c)
        self.tan_half_ab, self.tan_half_ac, self.orth_ca = _arvo_setup(self.a, self.b, self.c)
        self.flat = _longest_chord(self.a, self.b, self.c) < _FLAT_CHORD

    def sample(self, index: np.ndarray, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        """(..., 3) unit directions: u (u0, u1), each shaped like `index`, mapped onto the
        triangles `index`."""
        a, b = self.a[index], self.b[index]
        out = _arvo_map(a, b, self.alpha[index], self.area[index], self.tan_half_ab[index],
                        self.tan_half_ac[index], self.orth_ca[index], u0, u1)
        flat = self.flat[index]
        if flat.any():      # tiny triangles only: the flat map is rarely needed
            out = np.where(flat[..., None], _flat(a, b, self.c[index], u0, u1), out)
        return out


def _crossing(p: np.ndarray, hp: np.ndarray, q: np.ndarray, hq: np.ndarray) -> np.ndarray:
    """Where the arc from p (height hp >= 0) to q (hq < 0) meets the horizon."""
    return _unit(hp[..., None] * q - hq[..., None] * p)


def clip_to_hemisphere(a: np.ndarray, b: np.ndarray, c: np.ndarray, n: np.ndarray):
    """The part of each counter-clockwise triangle with n . w >= 0.

    Returns (pieces (..., 2, 3, 3), piece_areas (..., 2), upper_area (...)): the part as up
    to two counter-clockwise triangles (an unused piece has area 0 and repeats the first).
    A great circle cuts a triangle into a triangle and a quadrilateral; the quadrilateral
    is split along its shorter diagonal."""
    a, b, c, n = np.broadcast_arrays(a, b, c, n)
    verts = np.stack([a, b, c], axis=-2)                       # (..., 3, 3)
    h = np.einsum("...ij,...j->...i", verts, n)                # (..., 3) heights
    up = h >= 0.0
    count = up.sum(axis=-1)
    # rotate so that the odd vertex is first: the one above (count 1) or below (count 2)
    odd = np.where(count == 1, np.argmax(up, axis=-1), np.argmax(~up, axis=-1))
    order = (odd[..., None] + np.arange(3)) % 3
    v = np.take_along_axis(verts, order[..., None], axis=-2)
    hv = np.take_along_axis(h, order, axis=-1)
    v0, v1, v2 = v[..., 0, :], v[..., 1, :], v[..., 2, :]
    h0, h1, h2 = hv[..., 0], hv[..., 1], hv[..., 2]

    one = count == 1
    two = count == 2
    with np.errstate(invalid="ignore", divide="ignore"):
        # count 1: v0 above, v1 and v2 below -> triangle (v0, x01, x02)
        # count 2: v0 below, v1 and v2 above -> quadrilateral (x01, v1, v2, x02)
        x01 = np.where(one[..., None], _crossing(v0, h0, v1, h1), _crossing(v1, h1, v0, h0))
        x02 = np.where(one[..., None], _crossing(v0, h0, v2, h2), _crossing(v2, h2, v0, h0))
    short_first = np.linalg.norm(x01 - v2, axis=-1) <= np.linalg.norm(v1 - x02, axis=-1)
    sf = short_first[..., None, None]
    quad_p = np.where(sf, np.stack([x01, v1, v2], -2), np.stack([v1, v2, x02], -2))
    quad_q = np.where(sf, np.stack([x01, v2, x02], -2), np.stack([v1, x02, x01], -2))
    tri_one = np.stack([v0, x01, x02], axis=-2)
    whole = np.stack([a, b, c], axis=-2)
    p0 = np.where((count == 3)[..., None, None], whole,
                  np.where(one[..., None, None], tri_one, quad_p))
    p1 = np.where(two[..., None, None], quad_q, p0)
    pieces = np.stack([p0, p1], axis=-3)
    area0 = np.where(count > 0, solid_angle(p0[..., 0, :], p0[..., 1, :], p0[..., 2, :]), 0.0)
    area1 = np.where(two, solid_angle(p1[..., 0, :], p1[..., 1, :], p1[..., 2, :]), 0.0)
    areas = np.stack([area0, area1], axis=-1)
    return pieces, areas, area0 + area1
