"""core/spherical_triangle.py: solid angle, inside test, uniform sampling (chi-square and
exact image areas), hemisphere clipping, degenerate input.

References computed here are independent of the module: determinants are formed from vertex
differences (a . ((b - a) x (w - a)) keeps its relative precision for tiny triangles), and
chi-square cells come from recursive midpoint subdivision, whose great-circle edges split
the triangle exactly.
"""
import itertools
import math

import numpy as np
import pytest

from support.chi2 import ChiSquareTest, DiscreteBins
from tessera.core import spherical_triangle as st

N_CHI2 = 200_000
P_MIN = 1e-3
DEPTH = 3   # 4**3 = 64 chi-square cells


# ----------------------------------------------------------------------------- helpers

def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sph(theta, phi):
    return np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                     math.cos(theta)])


def vdot(p, q):
    return np.einsum("...i,...i->...", *np.broadcast_arrays(p, q))


def det_ref(p, q, w):
    """det(p, q, w) from differences: no cancellation when the points are close."""
    return vdot(p, np.cross(q - p, w - p))


def solid_angle_ref(a, b, c):
    """Signed Van Oosterom-Strackee area with the difference-form determinant."""
    return 2.0 * np.arctan2(det_ref(a, b, c), 1.0 + vdot(a, b) + vdot(b, c) + vdot(c, a))


def ccw(a, b, c):
    return (a, b, c) if det_ref(a, b, c) > 0 else (a, c, b)


def ccw_arrays(a, b, c):
    flip = (det_ref(a, b, c) < 0)[..., None]
    return a, np.where(flip, c, b), np.where(flip, b, c)


def tangent_frame(p, seed):
    r = np.random.default_rng(seed).normal(size=3)
    t1 = unit(np.cross(p, r))
    return t1, np.cross(p, t1)


def small_triangle(side, centre=(0.3, -0.5, 0.8), seed=0):
    """Near-equilateral triangle of the given side (radians) around `centre`."""
    p = unit(centre)
    t1, t2 = tangent_frame(p, seed)
    pts = p + side * np.array([[-0.5, -0.2887], [0.5, -0.2887], [0.0, 0.5774]]) @ np.stack([t1, t2])
    return ccw(*unit(pts))


def random_triangles(rng, count, spread):
    """CCW triangles with vertices within ~spread radians of a random centre."""
    centre = unit(rng.normal(size=(count, 1, 3)))
    verts = unit(centre + spread * rng.normal(size=(count, 3, 3)))
    return ccw_arrays(verts[:, 0], verts[:, 1], verts[:, 2])


def subdivide(a, b, c, depth):
    """(4**depth, 3, 3) CCW cells from recursive 4-way midpoint subdivision."""
    tris = np.stack([a, b, c])[None]
    for _ in range(depth):
        p, q, r = tris[:, 0], tris[:, 1], tris[:, 2]
        pq, qr, rp = unit(p + q), unit(q + r), unit(r + p)
        tris = np.stack([np.stack(t, 1) for t in
                         ((p, pq, rp), (pq, q, qr), (rp, qr, r), (pq, qr, rp))], 1).reshape(-1, 3, 3)
    return tris


def cell_index(a, b, c, w, depth):
    """Index (same order as `subdivide`) of the cell holding each w, by descending the tree:
    a point of the parent lies in a corner child iff it is on that corner's side of the
    arc joining the two adjacent edge midpoints."""
    n = len(w)
    tri = np.broadcast_to(np.stack([a, b, c]), (n, 3, 3))
    index = np.zeros(n, np.int64)
    for _ in range(depth):
        p, q, r = tri[:, 0], tri[:, 1], tri[:, 2]
        pq, qr, rp = unit(p + q), unit(q + r), unit(r + p)
        child = np.where(det_ref(pq, rp, w) >= 0, 0,
                         np.where(det_ref(qr, pq, w) >= 0, 1,
                                  np.where(det_ref(rp, qr, w) >= 0, 2, 3)))
        kids = np.stack([np.stack(t, 1) for t in
                         ((p, pq, rp), (pq, q, qr), (rp, qr, r), (pq, qr, rp))], 1)
        tri = kids[np.arange(n), child]
        index = index * 4 + child
    return index


def chi2_uniform(a, b, c, sample, seed, n_samples=N_CHI2, name=None):
    """ChiSquareTest of sample(u) against the uniform density on the CCW triangle (a, b, c):
    the bins are the subdivision's cells, of exact probability (area / total area)."""
    cells = subdivide(a, b, c, DEPTH)
    areas = solid_angle_ref(cells[:, 0], cells[:, 1], cells[:, 2])
    assert (areas > 0).all()
    bins = DiscreteBins(areas / areas.sum(), locate=lambda w: cell_index(a, b, c, w, DEPTH))
    return ChiSquareTest(bins, sample, n_samples=n_samples, seed=seed, name=name)


def outside_det(a, b, c, w):
    """Most negative edge determinant of w against the CCW triangle (0 or more: inside)."""
    return min(det_ref(a, b, w).min(), det_ref(b, c, w).min(), det_ref(c, a, w).min())


# ----------------------------------------------------------------------------- 1. solid angle

E = np.eye(3)


def test_octant_is_half_pi():
    assert st.solid_angle(E[0], E[1], E[2]) == pytest.approx(math.pi / 2, rel=1e-14)
    assert st.solid_angle(E[0], E[2], E[1]) == pytest.approx(math.pi / 2, rel=1e-14)


def test_octahedron_faces_cover_the_sphere():
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=3)))      # (8, 3)
    a, b, c = signs[:, 0, None] * E[0], signs[:, 1, None] * E[1], signs[:, 2, None] * E[2]
    areas = st.solid_angle(a, b, c)
    assert areas.shape == (8,)
    np.testing.assert_allclose(areas, math.pi / 2, rtol=1e-14)
    assert areas.sum() == pytest.approx(4 * math.pi, rel=1e-14)


@pytest.mark.parametrize("side", [
    1e-4,
    1e-5,
    1e-6,
])
def test_tiny_triangle_matches_planar_area(side):
    """The spherical excess of a triangle of side s is its chord-triangle area times
    1 + O(s^2) (2e-9 at s = 1e-4), so the two must agree within 1e-8."""
    rng = np.random.default_rng(7)
    worst = 0.0
    for seed in range(30):
        a, b, c = small_triangle(side, centre=rng.normal(size=3), seed=seed)
        planar = 0.5 * np.linalg.norm(np.cross(b - a, c - a))
        worst = max(worst, abs(st.solid_angle(a, b, c) / planar - 1.0))
    assert worst < 1e-8, worst


def _corner_angle(p, q, r):
    """Interior angle at p of the triangle (p, q, r), from the tangents of the two arcs."""
    tq = unit(q - vdot(p, q)[..., None] * p)
    tr = unit(r - vdot(p, r)[..., None] * p)
    return np.arctan2(np.linalg.norm(np.cross(tq, tr), axis=-1), vdot(tq, tr))


def test_matches_girard_angle_excess():
    rng = np.random.default_rng(11)
    a, b, c = random_triangles(rng, 400, spread=0.6)
    big = [(sph(1.45, 0), sph(1.45, 2.1), sph(1.45, 4.2)),          # ~5 sr
           (sph(1.5, 0), sph(1.5, 2.7), sph(0.35, 1.0))]             # obtuse, ~1.5 sr
    a = np.concatenate([a, [t[0] for t in big]])
    b = np.concatenate([b, [t[1] for t in big]])
    c = np.concatenate([c, [t[2] for t in big]])
    girard = _corner_angle(a, b, c) + _corner_angle(b, c, a) + _corner_angle(c, a, b) - math.pi
    area = st.solid_angle(a, b, c)
    assert area.shape == (402,)
    assert area[-2] > 4.5
    np.testing.assert_allclose(area, girard, rtol=1e-10, atol=1e-13)


def test_solid_angle_ignores_vertex_order_and_orientation():
    rng = np.random.default_rng(12)
    a, b, c = random_triangles(rng, 200, spread=0.5)
    ref = st.solid_angle(a, b, c)
    assert (ref > 0).all()
    for p, q, r in itertools.permutations((a, b, c)):
        np.testing.assert_allclose(st.solid_angle(p, q, r), ref, rtol=1e-12)
    # the antipodal (mirror) triangle is congruent
    np.testing.assert_allclose(st.solid_angle(-a, -b, -c), ref, rtol=1e-12)


# ----------------------------------------------------------------------------- 2. orient, contains

def test_orient_makes_det_nonnegative_and_keeps_the_vertex_set():
    rng = np.random.default_rng(21)
    verts = unit(rng.normal(size=(500, 3, 3)))
    a, b, c = verts[:, 0], verts[:, 1], verts[:, 2]
    oa, ob, oc = st.orient(a, b, c)
    assert (st.det3(oa, ob, oc) >= 0).all()
    assert (det_ref(oa, ob, oc) >= 0).all()
    np.testing.assert_array_equal(oa, a)
    swapped = det_ref(a, b, c) < 0
    assert 100 < swapped.sum() < 400
    np.testing.assert_array_equal(ob, np.where(swapped[:, None], c, b))
    np.testing.assert_array_equal(oc, np.where(swapped[:, None], b, c))


@pytest.mark.parametrize("spread", [1.0, 0.3, 0.01])
def test_contains_barycentre_not_antipode(spread):
    rng = np.random.default_rng(22)
    a, b, c = random_triangles(rng, 300, spread)
    centre = unit(a + b + c)
    assert st.contains(a, b, c, centre).all()
    assert not st.contains(a, b, c, -centre).any()


def _edge_probe_failures(a, b, c, rel_step):
    """Count probes wrongly classified just inside/outside each edge midpoint; the step is
    rel_step times the edge length, along the edge's great-circle normal."""
    bad = 0
    for p, q, r in ((a, b, c), (b, c, a), (c, a, b)):
        mid = unit(p + q)
        inward = unit(np.cross(p, q))       # CCW: the opposite vertex has det(p, q, r) > 0
        assert (vdot(inward, r) > 0).all()
        step = rel_step * np.linalg.norm(q - p, axis=-1)[:, None]
        inside, outside = unit(mid + step * inward), unit(mid - step * inward)
        bad += int((~st.contains(a, b, c, inside)).sum() + st.contains(a, b, c, outside).sum())
    return bad


@pytest.mark.parametrize("spread", [1.0, 0.3, 0.01])
def test_points_just_across_each_edge(spread):
    rng = np.random.default_rng(23)
    a, b, c = random_triangles(rng, 300, spread)
    assert _edge_probe_failures(a, b, c, rel_step=1e-6) == 0


def test_points_just_across_the_edges_of_a_tiny_triangle():
    rng = np.random.default_rng(24)
    a, b, c = random_triangles(rng, 300, spread=1e-6)
    assert _edge_probe_failures(a, b, c, rel_step=1e-4) == 0


# ----------------------------------------------------------------------------- 3. chi-square

_H = 2e-4   # sliver height over a 1 rad base: area ~ 1e-4 of its extent squared
CHI2_CASES = {
    "octant": (E[0], E[1], E[2]),
    "large_obtuse_1.5sr": (sph(1.5, 0), sph(1.5, 2.7), sph(0.35, 1.0)),
    "near_hemisphere_5sr": (sph(1.45, 0), sph(1.45, 2.1), sph(1.45, 4.2)),
    "tiny_flat_1e-9sr": small_triangle(5e-5),            # chord < 1e-4: flat map
    "tiny_arvo_1e-8sr": small_triangle(1.52e-4),         # just above the flat threshold
    "small_1e-7sr": small_triangle(4.8e-4),
    "small_side_1e-2": small_triangle(1e-2),             # a flat map here distorts ~1e-5
    "sliver": (sph(math.pi / 2, -0.5), sph(math.pi / 2 - _H, 0.4), sph(math.pi / 2, 0.5)),
    "sliver_symmetric": (sph(math.pi / 2, -0.5), sph(math.pi / 2 - _H, 0.0), sph(math.pi / 2, 0.5)),
    "needle_1e-3": (sph(0.5, 0), sph(0.5, 1e-3), sph(1.5, 0.0)),
    "needle_1e-6": (sph(0.5, 0), sph(0.5, 1e-6), sph(1.5, 0.0)),
    "pole_vertex": (E[2], sph(0.7, 0), sph(0.7, 1.2)),
    "around_pole": (sph(0.3, 0), sph(0.3, 2.1), sph(0.3, 4.2)),
    "near_pole_tiny": (sph(1e-9, 0), sph(3e-4, 0.3), sph(3e-4, 1.9)),
    "south_pole_vertex": (-E[2], sph(2.5, 0), sph(2.5, 1.2)),
    # area 5e-8 over a 1 rad base (ratio 5e-8); a longdouble run of the same code passes
    "extreme_sliver": (sph(math.pi / 2, -0.5), sph(math.pi / 2 - 1e-7, 0.4),
                       sph(math.pi / 2, 0.5)),
    # base 1e-9 rad, C' error 1.5e-8 rad: samples land ten widths outside
    "needle_1e-9": (sph(0.5, 0), sph(0.5, 1e-9), sph(1.5, 0.0)),
}


def _check_samples(a, b, c, w):
    assert w.ndim == 2 and w.shape[1] == 3
    assert np.isfinite(w).all()
    np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, atol=1e-14)
    assert outside_det(a, b, c, w) >= -1e-15


@pytest.mark.parametrize("name", list(CHI2_CASES))
def test_sample_uniform_chi2(name, tmp_path):
    a, b, c = ccw(*(unit(v) for v in CHI2_CASES[name]))

    def sample(u):
        w = st.sample_uniform(a, b, c, u)
        _check_samples(a, b, c, w)
        assert st.contains(a, b, c, w).mean() > 0.999
        return w
    chi2_uniform(a, b, c, sample, seed=31).check(P_MIN, out_dir=tmp_path)


@pytest.mark.parametrize("name", ["large_obtuse_1.5sr", "sliver", "needle_1e-3", "tiny_arvo_1e-8sr"])
def test_sample_uniform_any_vertex_order(name, tmp_path):
    """Every permutation (both orientations) samples the same triangle uniformly."""
    a, b, c = ccw(*(unit(v) for v in CHI2_CASES[name]))
    for k, (p, q, r) in enumerate(itertools.permutations((a, b, c))):
        def sample(u, p=p, q=q, r=r):
            w = st.sample_uniform(p, q, r, u)
            _check_samples(a, b, c, w)
            return w
        chi2_uniform(a, b, c, sample, seed=32 + k, n_samples=N_CHI2 // 2,
                     name=f"{name}-order-{k}").check(P_MIN, out_dir=tmp_path)


def test_sample_uniform_broadcasts():
    rng = np.random.default_rng(33)
    a, b, c = random_triangles(rng, 4, spread=0.4)
    u = rng.random((5, 4, 2))
    w = st.sample_uniform(a, b, c, u)
    assert w.shape == (5, 4, 3)
    for i in range(5):
        for j in range(4):
            np.testing.assert_allclose(w[i, j], st.sample_uniform(a[j], b[j], c[j], u[i, j]),
                                       atol=1e-15)
    assert st.contains(a, b, c, w).all()


def test_triangle_sampler_is_sample_uniform_bit_for_bit():
    """The precomputed tables give exactly sample_uniform's directions: random triangles of
    every size (flat-map ones included), any vertex order, the named hard cases and the
    degenerate ones, batches shaped (n, k)."""
    rng = np.random.default_rng(34)
    tris = [np.stack(random_triangles(rng, 200, spread), axis=1)
            for spread in (1.0, 0.3, 1e-2, 1e-4, 3e-5, 1e-7)]
    named = [np.stack([unit(v) for v in CHI2_CASES[k]]) for k in CHI2_CASES]
    p, q = unit([1.0, 2.0, 3.0]), unit([3.0, 1.0, 1.0])
    degenerate = [np.stack(t) for t in ((p, p, p), (p, p, q), (p, unit(p + q), q))]
    tris = np.concatenate(tris + [np.stack(named), np.stack(degenerate)])
    tris = np.concatenate([tris, tris[:, ::-1], tris[:, [1, 2, 0]]])   # both orientations
    with np.errstate(all="ignore"):
        sampler = st.TriangleSampler(tris)
        assert sampler.flat.any() and not sampler.flat.all()
        index = rng.integers(0, len(tris), size=(3000, 2))
        index[:len(tris) // 2] = np.arange(len(tris)).reshape(-1, 2)     # every triangle
        u = rng.random((3000, 2, 2))
        u[:4, 0] = [[0, 0], [0, 1 - 1e-16], [1 - 1e-16, 0], [1 - 1e-16, 1 - 1e-16]]
        got = sampler.sample(index, u[..., 0], u[..., 1])
        v = tris[index]
        want = st.sample_uniform(v[..., 0, :], v[..., 1, :], v[..., 2, :], u)
    assert got.shape == (3000, 2, 3)
    np.testing.assert_array_equal(got, want)


# ----------------------------------------------------------------------------- 4. area preservation

def image_area(mapping, u0_lo, u0_hi, u1_lo, u1_hi, per_side=2000):
    """Area of the image of a u-rectangle under `mapping`: trace the image of its boundary
    and sum the signed fan triangles from the image of the rectangle's centre."""
    t = np.linspace(0.0, 1.0, per_side, endpoint=False)
    s0, s1 = u0_lo + (u0_hi - u0_lo) * t, u1_lo + (u1_hi - u1_lo) * t
    loop = np.concatenate([
        np.stack([s0, np.full_like(t, u1_lo)], -1),
        np.stack([np.full_like(t, u0_hi), s1], -1),
        np.stack([s0[::-1] + (u0_hi - u0_lo) / per_side, np.full_like(t, u1_hi)], -1),
        np.stack([np.full_like(t, u0_lo), s1[::-1] + (u1_hi - u1_lo) / per_side], -1)])
    pts = mapping(loop)
    centre = mapping(np.array([(u0_lo + u0_hi) / 2, (u1_lo + u1_hi) / 2]))
    return abs(solid_angle_ref(centre, pts, np.roll(pts, -1, axis=0)).sum())


RECTANGLES = [(0, 1, 0, 1), (0, .5, 0, .5), (.5, 1, 0, .5), (0, .5, .5, 1), (.5, 1, .5, 1),
              (.1, .35, .6, .95), (.7, .98, .02, .3), (0, 1, .3, .4), (.45, .55, 0, 1)]


@pytest.mark.parametrize("name", ["octant", "large_obtuse_1.5sr", "near_hemisphere_5sr",
                                  "tiny_flat_1e-9sr", "tiny_arvo_1e-8sr", "small_1e-7sr",
                                  "small_side_1e-2", "sliver", "pole_vertex", "needle_1e-3",
                                  "needle_1e-6", "extreme_sliver"])
def test_image_of_a_u_rectangle_has_proportional_area(name):
    """Area preservation means the image of any rectangle of the unit square covers
    (its area) x (the triangle's area); checked on quarters and odd rectangles."""
    a, b, c = ccw(*(unit(v) for v in CHI2_CASES[name]))
    total = solid_angle_ref(a, b, c)
    for lo0, hi0, lo1, hi1 in RECTANGLES:
        expected = (hi0 - lo0) * (hi1 - lo1) * total
        got = image_area(lambda u: st.sample_uniform(a, b, c, u), lo0, hi0, lo1, hi1)
        assert got == pytest.approx(expected, rel=1e-6), (lo0, hi0, lo1, hi1)


def test_image_area_detects_a_non_uniform_map():
    """The rectangle check has teeth: the same map with u1 squared (still onto the
    triangle, no longer uniform) misses the expected quarter areas by far."""
    a, b, c = ccw(*(unit(v) for v in CHI2_CASES["large_obtuse_1.5sr"]))
    total = solid_angle_ref(a, b, c)

    def warped(u):
        return st.sample_uniform(a, b, c, np.stack([u[..., 0], u[..., 1] ** 2], -1))
    assert image_area(warped, 0, 1, 0, 1) == pytest.approx(total, rel=2e-5)
    assert abs(image_area(warped, 0, .5, 0, .5) / (0.25 * total) - 1) > 0.4


# ----------------------------------------------------------------------------- 5. clipping

def _check_upper_area_mc(a, b, c, n, upper, count, seed):
    """upper_area against the fraction of uniform samples with n.w >= 0, within 4 binomial
    sigmas of the fraction upper_area claims. Returns the samples (count, ..., 3)."""
    u = np.random.default_rng(seed).random((count,) + (1,) * (np.ndim(upper)) + (2,))
    w = st.sample_uniform(a, b, c, u)
    observed = (vdot(w, n) >= 0).mean(axis=0)
    total = solid_angle_ref(*ccw_arrays(a, b, c))
    claimed = np.clip(upper / total, 0.0, 1.0)
    sigma = np.sqrt(claimed * (1 - claimed) / count)
    assert (np.abs(observed - upper / total) <= 4 * sigma + 1e-12).all(), (observed, upper / total)
    return w


def _check_pieces(a, b, c, n, pieces, areas, upper):
    assert np.isfinite(pieces).all() and np.isfinite(areas).all()
    np.testing.assert_allclose(areas.sum(-1), upper, rtol=1e-12, atol=1e-15)
    assert (areas >= 0).all()
    used = areas > 0
    p0, p1, p2 = pieces[..., 0, :], pieces[..., 1, :], pieces[..., 2, :]
    assert (det_ref(p0, p1, p2)[used] >= -1e-15).all()
    np.testing.assert_allclose(solid_angle_ref(p0, p1, p2)[used], areas[used], rtol=1e-9,
                               atol=1e-15)
    heights = vdot(pieces, n[..., None, None, :])
    assert (heights[used] >= -1e-12).all()
    for edge in ((a, b), (b, c), (c, a)):
        d = det_ref(edge[0][..., None, None, :], edge[1][..., None, None, :], pieces)
        assert (d[used] >= -1e-12).all()


def test_clip_random_triangles_against_monte_carlo():
    rng = np.random.default_rng(51)
    m = 160
    a, b, c = random_triangles(rng, m, spread=0.7)
    n = unit(rng.normal(size=(m, 3)))
    pieces, areas, upper = st.clip_to_hemisphere(a, b, c, n)
    assert pieces.shape == (m, 2, 3, 3) and areas.shape == (m, 2) and upper.shape == (m,)
    _check_pieces(a, b, c, n, pieces, areas, upper)

    w = _check_upper_area_mc(a, b, c, n, upper, 5_000, seed=52)
    h = vdot(np.stack([a, b, c], 1), n[:, None])
    above = (h >= 0).sum(1)
    assert all((above == k).sum() >= 10 for k in (0, 1, 2, 3))

    # the two pieces tile the upper part: each sample is in exactly one piece iff n.w > 0
    in_piece = [st.contains(pieces[:, k, 0], pieces[:, k, 1], pieces[:, k, 2], w) & (areas[:, k] > 0)
                for k in (0, 1)]
    hits = in_piece[0].astype(int) + in_piece[1]
    hw = vdot(w, n)
    clear = np.abs(hw) > 1e-9
    assert (hits[clear & (hw > 0)] == 1).all()
    assert (hits[clear & (hw < 0)] == 0).all()


def test_clip_counts_of_vertices_above():
    a, b, c = ccw(*(unit(v) for v in CHI2_CASES["large_obtuse_1.5sr"]))
    total = st.solid_angle(a, b, c)
    centre = unit(a + b + c)
    cases = {3: centre, 0: -centre,
             1: unit(a - 0.3 * centre),      # only a above
             2: unit(-a + 0.3 * centre)}     # b and c above
    for k, n in cases.items():
        assert (vdot(np.stack([a, b, c]), n) >= 0).sum() == k
        pieces, areas, upper = st.clip_to_hemisphere(a, b, c, n)
        _check_pieces(a, b, c, n, pieces, areas, upper)
        if k == 0:
            assert upper == 0
        elif k == 3:
            assert upper == pytest.approx(total, rel=1e-14)
        else:
            assert 0.01 * total < upper < 0.99 * total
            assert (areas > 0).sum() == (1 if k == 1 else 2)
            _check_upper_area_mc(a, b, c, n, upper, 100_000, seed=53)


def test_clip_vertex_on_the_horizon():
    s = 1 / math.sqrt(2)
    cases = [((0, 0, 1), math.pi / 2),      # e0, e1 on the horizon, e2 above: all of it
             ((0, 0, -1), 0.0),             # only the edge e0-e1 touches the upper side
             ((s, s, 0), math.pi / 2),      # e2 on the horizon, e0, e1 above
             ((-s, s, 0), math.pi / 4),     # e2 on the horizon, e1 above, e0 below: half
             ((1, 0, 0), math.pi / 2),      # e1, e2 on the horizon
             ((-1, 0, 0), 0.0)]
    for n, expected in cases:
        n = np.array(n, np.float64)
        pieces, areas, upper = st.clip_to_hemisphere(E[0], E[1], E[2], n)
        _check_pieces(E[0], E[1], E[2], n, pieces, areas, upper)
        assert upper == pytest.approx(expected, rel=1e-13, abs=1e-15), n


def test_clip_normal_equal_to_a_vertex():
    rng = np.random.default_rng(54)
    a, b, c = random_triangles(rng, 40, spread=1.0)
    for n in (a, b, c):
        pieces, areas, upper = st.clip_to_hemisphere(a, b, c, n)
        _check_pieces(a, b, c, n, pieces, areas, upper)
        _check_upper_area_mc(a, b, c, n, upper, 5_000, seed=55)
        assert (upper > 0).all()


def test_clip_broadcasts_over_triangles_and_normals():
    rng = np.random.default_rng(56)
    a, b, c = random_triangles(rng, 6, spread=0.8)
    normals = unit(rng.normal(size=(5, 3)))
    pieces, areas, upper = st.clip_to_hemisphere(a[:, None], b[:, None], c[:, None],
                                                 normals[None])
    assert pieces.shape == (6, 5, 2, 3, 3) and areas.shape == (6, 5, 2) and upper.shape == (6, 5)
    for i in range(6):
        for j in range(5):
            p, ar, up = st.clip_to_hemisphere(a[i], b[i], c[i], normals[j])
            np.testing.assert_allclose(pieces[i, j], p, rtol=1e-13, atol=1e-15)
            np.testing.assert_allclose(areas[i, j], ar, rtol=1e-13, atol=1e-15)
            assert upper[i, j] == pytest.approx(up, rel=1e-13, abs=1e-15)
    # one normal against all triangles
    _, _, up_one = st.clip_to_hemisphere(a, b, c, normals[0])
    np.testing.assert_allclose(up_one, upper[:, 0], rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------------- 6. degenerate input

def test_degenerate_triangles_give_finite_unit_samples():
    p, q = unit([1.0, 2.0, 3.0]), unit([3.0, 1.0, 1.0])
    cases = {"point": (p, p, p), "a=b": (p, p, q), "b=c": (q, p, p), "a=c": (p, q, p),
             "midpoint on the arc": (p, unit(p + q), q),
             "beyond on the arc": (p, q, unit(2 * q - p)),
             "tiny collinear": (p, unit(p + 1e-6 * q), unit(p + 2e-6 * q))}
    u = np.random.default_rng(61).random((1000, 2))
    u[:4] = [[0, 0], [0, 1 - 1e-16], [1 - 1e-16, 0], [1 - 1e-16, 1 - 1e-16]]
    for name, (a, b, c) in cases.items():
        with np.errstate(all="ignore"):
            w = st.sample_uniform(a, b, c, u)
            area = st.solid_angle(a, b, c)
            _, piece_areas, upper = st.clip_to_hemisphere(a, b, c, unit([0.2, -1.0, 0.5]))
        assert np.isfinite(w).all(), name
        np.testing.assert_allclose(np.linalg.norm(w, axis=-1), 1.0, atol=1e-12, err_msg=name)
        assert np.isfinite(area) and area < 1e-9, name
        assert np.isfinite(piece_areas).all() and np.isfinite(upper), name
        # the samples stay on the great circle of the vertices
        far = max((a, b, c), key=lambda v: np.linalg.norm(v - a))
        if np.linalg.norm(far - a) > 0:
            assert np.abs(det_ref(a, far, w)).max() < 1e-9, name


def test_collinear_triangle_samples_stay_on_its_arc():
    p, q = unit([1.0, 2.0, 3.0]), unit([3.0, 1.0, 1.0])
    u = np.random.default_rng(62).random((1000, 2))
    for a, b, c in itertools.permutations((p, unit(p + q), q)):
        w = st.sample_uniform(a, b, c, u)
        # on the arc p-q: w . (p + q) / |p + q| >= cos(half the arc)
        assert (vdot(w, unit(p + q)) >= vdot(p, unit(p + q)) - 1e-12).all()
