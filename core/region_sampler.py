"""Region sampling (claims 6-16, 20): a piecewise-constant product importance over spherical triangles.

Per shading point, every triangle t of the tessellation gets a weight from the
convolution maps: the diffuse map read at the shading normal and the glossy maps read at
the mirror direction (interpolated in log alpha between the roughness levels built),
mixed by the BSDF's own lobe-selection shares (claim 16). Triangles below the horizon
drop out; those the horizon cuts are clipped to the part above it (claim 12): the
diffuse maps already integrate the clamped cosine, the glossy parts are scaled by the
fraction of the triangle left. A small floor proportional to solid angle keeps every
visible region reachable. With a visibility cache (claims 17-18), each triangle's weight
is first scaled by its cached, floored visibility (core/visibility_cache.py). Sampling
(claims 7-9): u0 picks the triangle from the cumulative weights and is renormalised
inside its sub-interval; (u0', u1) then map through Arvo's area-preserving map onto the
(clipped) triangle. The density is constant on each triangle: P_t / (solid angle of its
visible part), which `pdf` returns for any direction (claim 20). (For M < 8 a region is
a group of octahedron faces whose weight is shared out by visible area, so the density
is, roughly, constant per region too.)
"""
from __future__ import annotations

import numpy as np

from . import jit, region_sampler_compiled
from . import spherical_triangle as sph
from .convolution_maps import ConvolutionMap
from .frames import any3, dot, finite3, max3, min3, reflect
from .shading import DirectionSamples, ShadingPoints

# a GGX lobe narrower than this share of the triangle its mirror direction falls in is
# left to BSDF and environment sampling. Measured (city HDRI, M = 256): at roughness 0.2
# under a flat sky the regions tripled mis's variance per point without the rule and
# match it with it, while a sun in the lobe keeps its 8x gain; 0.5 cost the glossy scene
# 10 % of its image-wide gain, 0.25 costs 2 %.
LOBE_TO_TRIANGLE = 0.25
# share of every point's weight spread by solid angle over its visible triangles, so that
# no visible region has zero density whatever the maps say
WEIGHT_FLOOR = 1e-3


def _heights(normals: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """n . v for broadcast normals and vertices, elementwise in float64 with one fixed order
    of operations, so every caller (weights, sampling, pdf) agrees on every sign, whatever
    the batch (a BLAS product's rounding can depend on the batch's shape)."""
    return (normals[..., 0] * vertices[..., 0] + normals[..., 1] * vertices[..., 1]
            + normals[..., 2] * vertices[..., 2])


def _count_at_or_below(cdf: np.ndarray, u: np.ndarray, rows: np.ndarray,
                       block: int = 16) -> np.ndarray:
    """(n, k) how many of the non-decreasing values in row rows[i] of cdf (m, T) are
    <= u[i] (n, k): exactly what comparing with every value gives, in O(T / block + block)
    per sample. The blocks whose last value is <= u lie wholly at or below it; after them
    only the next `block` values can be <= u (a window moved back to end at the row's end,
    if it would pass it: the values it then repeats are <= u and counted in place)."""
    T = cdf.shape[1]
    if T < 2 * block or u.shape[0] == 0:
        return (cdf[rows][:, None, :] <= u[..., None]).sum(axis=-1)
    full = (cdf[:, block - 1::block][rows][:, None, :] <= u[..., None]).sum(axis=-1)
    start = np.minimum(full * block, T - block)
    windows = np.lib.stride_tricks.sliding_window_view(cdf.reshape(-1), block)
    inside = windows[start + (rows * T)[:, None]] <= u[..., None]
    return start + inside.sum(axis=-1)


def _level_weights(alphas: np.ndarray, alpha: np.ndarray):
    """Per point: the two bracketing glossy levels and the weight of the upper one
    (linear in log alpha; clamped at both ends)."""
    if alphas.size == 1:
        z = np.zeros(alpha.shape, np.int64)
        return z, z, np.zeros(alpha.shape)
    la = np.log(alphas)
    x = np.log(np.clip(alpha, alphas[0], alphas[-1]))
    hi = np.clip(np.searchsorted(la, x, side="right"), 1, alphas.size - 1)
    lo = hi - 1
    t = np.clip((x - la[lo]) / (la[hi] - la[lo]), 0.0, 1.0)
    return lo, hi, t


def _sample_clipped(v: np.ndarray, normal: np.ndarray, u0: np.ndarray, u1: np.ndarray):
    """(directions, visible areas) of samples in triangles v (n, 3, 3) that the horizons
    `normal` (n, 3) cut: one of the (up to) two clipped pieces by area, u0 reused once more,
    renormalised inside its choice."""
    pieces, areas, total = sph.clip_to_hemisphere(v[:, 0], v[:, 1], v[:, 2], normal)
    first = areas[:, 0] / np.where(total > 0, total, 1.0)
    second = u0 >= first
    x = np.where(second, (u0 - first) / np.where(second, 1.0 - first, 1.0),
                 u0 / np.where(first > 0, first, 1.0))
    x = np.clip(x, 0.0, np.nextafter(1.0, 0.0))
    piece = np.where(second[:, None, None], pieces[:, 1], pieces[:, 0])
    return sph.sample_uniform(piece[:, 0], piece[:, 1], piece[:, 2],
                              np.stack([x, u1], axis=-1)), total


class RegionTechnique:
    """Samples directions from the per-point region weights; exact pdf for any direction."""
    name = "regions"
    dims = 2

    def __init__(self, plan, horizon_split: bool = True,
                 narrow_lobe_ratio: float = LOBE_TO_TRIANGLE, visibility=None):
        """plan: the scene's core.region_plan.RegionPlan. visibility: a
        core.visibility_cache.TriangleVisibility for this plan's
        triangles (claim 17), or None to weight by BRDF x environment only."""
        self.plan = plan
        self.visibility = visibility
        self.narrow_lobe_ratio = float(narrow_lobe_ratio)
        self.horizon_split = bool(horizon_split)
        tess = plan.tessellation
        self.tess = tess
        # vertex heights are computed once per unique vertex, then gathered per corner
        self._corner = [np.ascontiguousarray(tess.tri_vertices[:, i]) for i in range(3)]
        self._omega32 = tess.solid_angles.astype(np.float32)
        self._vertices = np.ascontiguousarray(tess.vertices, np.float64)
        self._solid_angles = np.ascontiguousarray(tess.solid_angles, np.float64)
        # Arvo's map of whole (uncut) triangles from per-triangle tables
        self._triangles = sph.TriangleSampler(tess.triangles)
        # M < 8 groups octahedron faces: weights are shared per region (claim 6)
        self._grouped = tess.regions < tess.triangles.shape[0]
        if self._grouped:
            self._group = [tess.region == r for r in range(tess.regions)]   # masks over T

    # -- per point ----------------------------------------------------------------------

    def lobe_shares(self, points: ShadingPoints):
        """Per point: the diffuse and GGX lobes' shares of the region weights (n,) and the
        mirror direction (n, 3). A GGX lobe gets none when it is a mirror (evaluated
        exactly), sharper than the narrowest map (alpha_min), or much narrower than the
        triangle around its mirror direction (a flat sky's triangles are large; a sun's
        are small, and there the regions help most). Such lobes are left to BSDF and
        environment sampling: a region density coarser than the lobe would take its tails
        from BSDF sampling in MIS and add variance."""
        lo = points.bsdf
        n = len(points)
        mirror = reflect(lo.v.reshape(n, 3), lo.n.reshape(n, 3))
        alpha = np.sqrt(np.broadcast_to(lo.alpha2, (n, 1)).reshape(n))
        sharp = lo.singular.reshape(n) | (alpha < self.plan.alpha_min)
        if self.plan.glossy and self.narrow_lobe_ratio > 0:
            size = np.sqrt(self.tess.solid_angles[self.tess.locate(mirror)])
            sharp = sharp | (2.0 * alpha < self.narrow_lobe_ratio * size)
        p_diffuse = lo.p_diffuse.reshape(n) * (self.plan.diffuse is not None)
        p_spec = np.where(sharp, 0.0, lo.p_spec.reshape(n)) * bool(self.plan.glossy)
        return p_diffuse, p_spec, mirror

    def active(self, points: ShadingPoints) -> np.ndarray:
        """(n,) points that the regions sample: those with a diffuse lobe or a GGX lobe the
        maps represent. The others get density 0 from this technique."""
        p_diffuse, p_spec, _ = self.lobe_shares(points)
        return (p_diffuse > 0) | (p_spec > 0)

    def lobe_weights(self, points: ShadingPoints, p_diffuse, p_spec, mirror) -> tuple:
        """Unnormalised triangle weights from the maps: (n, T) diffuse and (n, T) glossy
        float32, each None when no point of the batch has that lobe."""
        lo = points.bsdf
        n = len(points)
        T = self.tess.triangles.shape[0]
        w_diffuse = w_glossy = None
        if np.any(p_diffuse > 0):
            w_diffuse = self._lookup(self.plan.diffuse, lo.n.reshape(n, 3), p_diffuse, T)
        if np.any(p_spec > 0):
            alpha = np.sqrt(np.broadcast_to(lo.alpha2, (n, 1)).reshape(n))
            a_lo, a_hi, t = _level_weights(self.plan.glossy_alphas, alpha)
            for level, cmap in enumerate(self.plan.glossy):
                f = np.where(a_lo == level, 1.0 - t, 0.0) + np.where(a_hi == level, t, 0.0)
                part = self._lookup(cmap, mirror, p_spec * f, T)
                if part is not None:
                    w_glossy = part if w_glossy is None else w_glossy + part
        return w_diffuse, w_glossy

    @staticmethod
    def normals(points: ShadingPoints) -> np.ndarray:
        """(n, 3) the unit normal the BSDF itself uses (a degenerate shading normal has
        been replaced there), so the horizon here is the BSDF's horizon."""
        return points.bsdf.n.reshape(len(points), 3)

    @staticmethod
    def _lookup(cmap: ConvolutionMap, free: np.ndarray, scale: np.ndarray, T: int):
        """(n, T) float32 scale * map(free), looking up only the points with scale > 0;
        None if there are none."""
        use = np.nonzero(scale > 0)[0]
        if use.size == 0:
            return None
        if use.size == scale.size:
            out = cmap.lookup(free)
            out *= scale[:, None].astype(np.float32)
            return out
        out = np.zeros((scale.size, T), np.float32)
        out[use] = cmap.lookup(free[use]) * scale[use, None].astype(np.float32)
        return out

    def _visible_fraction(self, normals: np.ndarray) -> np.ndarray:
        """(n, T) float32 rough share of each triangle above each point's horizon, from
        its vertex heights: sum of the positive heights over the sum of their magnitudes.
        It is 1 wholly above, 0 wholly below, and > 0 exactly when a vertex is above (by
        the same float64 heights that sample() and pdf() use), i.e. when the triangle has
        a visible part (the lower hemisphere is convex). It only shapes weights;
        densities use exact clipped areas."""
        # vertex-major (V, n) then (T, n): each corner gather copies whole contiguous rows
        # of n values, far cheaper than gathering columns of an (n, V) table; the heights
        # are the same elementwise products, so the values are the same bit for bit
        heights = _heights(self.tess.vertices[:, None, :], normals[None, :, :])   # (V, n)
        # per vertex, before the gather to corners (V < T): the sign in float64, the
        # magnitudes in float32 (they only shape the share)
        up = heights > 0
        pos = np.maximum(heights, 0.0).astype(np.float32)
        mag = np.abs(heights).astype(np.float32)
        c0, c1, c2 = self._corner
        visible = up.take(c0, axis=0)
        visible |= up.take(c1, axis=0)
        visible |= up.take(c2, axis=0)
        above = pos.take(c0, axis=0)
        above += pos.take(c1, axis=0)
        above += pos.take(c2, axis=0)
        size = mag.take(c0, axis=0)
        size += mag.take(c1, axis=0)
        size += mag.take(c2, axis=0)
        out = np.divide(above, size, out=np.zeros_like(above), where=visible & (size > 0))
        # a float32 rounding to 0 must not hide a visible triangle
        out[visible & (out <= 0)] = np.float32(1e-30)
        return np.ascontiguousarray(out.T)                                         # (n, T)

    def visible_area(self, tri: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Exact solid angle of triangles `tri` (...) above the horizons `normals` (..., 3)."""
        tess = self.tess
        area = tess.solid_angles[tri]
        h = _heights(normals[..., None, :], tess.vertices[tess.tri_vertices[tri]])
        cut = np.nonzero((min3(h) < 0) & (max3(h) > 0))
        area = np.where(any3(h > 0), area, 0.0)
        if cut[0].size:
            v = tess.triangles[tri[cut]]
            area[cut] = sph.clip_to_hemisphere(v[:, 0], v[:, 1], v[:, 2], normals[cut])[2]
        return area

    def prepare(self, points: ShadingPoints) -> None:
        """The cumulative triangle weights of each point's table: its own, or, where
        points.table_of says so, another point's (one table serves all the samples of a
        pixel; a density is exact whichever point's weights shaped it, as sample() and
        pdf() use the same row)."""
        if points.table_of is None:
            cdf, active = self._table(points)
            rows = np.arange(len(points))
        else:
            owners, rows = np.unique(points.table_of, return_inverse=True)
            cdf, active = self._table(points.subset(owners))
        points.scratch[self] = {"cdf": cdf, "active": active, "rows": rows}

    def _table(self, points: ShadingPoints):
        """(cdf (n, T) float64, active (n,)) of the points' own weights."""
        if jit.enabled and not self._grouped:
            return self._table_compiled(points)
        omega = self.tess.solid_angles.astype(np.float32)
        fraction = self._visible_fraction(self.normals(points))
        p_diffuse, p_spec, mirror = self.lobe_shares(points)
        w_diffuse, w_glossy = self.lobe_weights(points, p_diffuse, p_spec, mirror)
        # the visible solid angle (roughly) that each triangle's density spreads over
        if self.horizon_split:
            region_area = fraction * omega
        else:
            region_area = np.where(fraction > 0, omega, np.float32(0.0))
        # the diffuse map integrates max(0, cos), so it already knows the horizon; the
        # glossy maps don't: a cut triangle keeps (roughly) the share of it left visible
        w = np.zeros_like(fraction) if w_diffuse is None else w_diffuse
        if w_glossy is not None:
            w += w_glossy * (fraction if self.horizon_split else (fraction > 0))
        if w_diffuse is not None:
            w *= fraction > 0
        if self.visibility is not None:
            # claim 17: each triangle's weight scaled by its (floored) cached visibility
            w *= self.visibility.factors(points.position, points.ng)
        # absurd HDRI values must not overflow a row's sum
        np.minimum(w, np.float32(1e30), out=w)
        if self._grouped:
            # a constant weight per region: its total spread over its triangles by area
            w_region = np.stack([w[:, m].sum(axis=1, dtype=np.float64) for m in self._group], 1)
            a_region = np.stack([region_area[:, m].sum(axis=1, dtype=np.float64)
                                 for m in self._group], 1)
            share = np.where(a_region > 0, w_region / np.where(a_region > 0, a_region, 1.0), 0.0)
            w = (share[:, self.tess.region] * region_area).astype(np.float32)
        # per-row sums (not BLAS products, whose rounding may depend on the batch)
        total = w.sum(axis=1, dtype=np.float64)[:, None]
        area_total = region_area.sum(axis=1, dtype=np.float64)[:, None]
        # floor: a fixed share of the mean density everywhere visible; all-zero weights
        # (black world, black material) fall back to uniform over the visible part
        floor = np.where(total > 0, WEIGHT_FLOOR * total, 1.0) / np.where(area_total > 0, area_total, 1.0)
        floor = np.where(np.isfinite(floor), floor, 0.0)
        # float64 cumulative weights: the floor of a 1e-10 sr triangle stays resolvable;
        # a triangle's probability is the difference of two of these values, the same
        # ones the choice in sample() compares against
        w += region_area * floor.astype(np.float32)
        cdf = np.cumsum(w, axis=1, dtype=np.float64)
        last = cdf[:, -1:]
        cdf /= np.where((last > 0) & np.isfinite(last), last, 1.0)
        cdf[:, -1] = 1.0
        return cdf, (p_diffuse > 0) | (p_spec > 0)

    def _table_compiled(self, points: ShadingPoints):
        """_table by region_sampler_compiled.table_kernel (for ungrouped tessellations)."""
        p_diffuse, p_spec, mirror = self.lobe_shares(points)
        w_diffuse, w_glossy = self.lobe_weights(points, p_diffuse, p_spec, mirror)
        visibility = (None if self.visibility is None
                      else self.visibility.factors(points.position, points.ng))
        n, T = len(points), self.tess.triangles.shape[0]
        unused = np.zeros((1, 1), np.float32)

        def table(x):
            return unused if x is None else np.ascontiguousarray(x, np.float32)
        cdf = np.empty((n, T))
        region_sampler_compiled.table_kernel(
            self._vertices, *self._corner, np.ascontiguousarray(self.normals(points)),
            self._omega32, table(w_diffuse), w_diffuse is not None, table(w_glossy),
            w_glossy is not None, table(visibility), visibility is not None,
            self.horizon_split, WEIGHT_FLOOR, cdf)
        return cdf, (p_diffuse > 0) | (p_spec > 0)

    def triangle_probabilities(self, points: ShadingPoints) -> np.ndarray:
        """(n, T) probability of each triangle for the prepared points."""
        table = points.scratch[self]
        return np.diff(table["cdf"], axis=1, prepend=0.0)[table["rows"]]

    @staticmethod
    def probability(cdf: np.ndarray, rows: np.ndarray, tri: np.ndarray) -> np.ndarray:
        """P_t of triangles `tri` from the cumulative table (exactly what the choice in sample() uses)."""
        upper = cdf[rows, tri]
        lower = np.where(tri > 0, cdf[rows, np.maximum(tri - 1, 0)], 0.0)
        return upper - lower

    @staticmethod
    def _density(prob: np.ndarray, area: np.ndarray) -> np.ndarray:
        return np.where(area > 0, prob / np.where(area > 0, area, 1.0), 0.0)

    # -- sampling -----------------------------------------------------------------------

    def sample(self, points: ShadingPoints, u: np.ndarray) -> DirectionSamples:
        if jit.enabled and u.ndim == 3:
            return self._sample_compiled(points, u)
        table = points.scratch[self]
        tess = self.tess
        n, k = u.shape[0], u.shape[1]
        T = tess.triangles.shape[0]
        rows = table["rows"][:, None]
        # claim 8: u0 falls in the sub-interval of one triangle: count the cumulative
        # values at or below it, per point (exact, and independent of the batch)
        cdf = table["cdf"]
        tri = np.minimum(_count_at_or_below(cdf, u[..., 0], table["rows"]), T - 1)
        prob = self.probability(cdf, rows, tri)
        start = cdf[rows, tri] - prob
        # claim 9: renormalise u0 within its sub-interval and reuse it
        u0 = np.clip((u[..., 0] - start) / np.where(prob > 0, prob, 1.0), 0.0, np.nextafter(1.0, 0.0))
        area = tess.solid_angles[tri]
        u1 = u[..., 1]
        cut = None
        if self.horizon_split:
            normal = np.broadcast_to(self.normals(points)[:, None, :], (n, k, 3))
            h = _heights(normal[..., None, :], tess.vertices[tess.tri_vertices[tri]])
            top = max3(h)
            area = np.where(top > 0, area, 0.0)     # (never chosen: guard)
            is_cut = (min3(h) < 0) & (top > 0)
            if is_cut.any():
                cut = np.nonzero(is_cut)
        if cut is None:
            # whole triangles (the common case) map through their precomputed tables
            wi = self._triangles.sample(tri, u0, u1)
        else:
            wi = np.empty((n, k, 3))
            whole = np.nonzero(~is_cut)
            wi[whole] = self._triangles.sample(tri[whole], u0[whole], u1[whole])
            wi[cut], area[cut] = _sample_clipped(tess.triangles[tri[cut]], normal[cut],
                                                 u0[cut], u1[cut])
        pdf = self._density(prob, area) * table["active"][rows]
        ok = (pdf > 0) & finite3(wi)
        return DirectionSamples(np.where(ok[..., None], wi, 0.0), np.where(ok, pdf, 0.0))

    def _kernel_geometry(self, points: ShadingPoints) -> tuple:
        table = points.scratch[self]
        return (np.ascontiguousarray(table["rows"], np.int64), table["cdf"],
                np.ascontiguousarray(table["active"], np.bool_),
                np.ascontiguousarray(self.normals(points)), self._vertices, *self._corner,
                self._solid_angles, self.horizon_split)

    def _sample_compiled(self, points: ShadingPoints, u: np.ndarray) -> DirectionSamples:
        """sample() by region_sampler_compiled.sample_kernel; the samples in triangles the
        horizon cuts are clipped here, as sample() does."""
        n, k = u.shape[:2]
        wi, pdf, u0, prob = np.empty((n, k, 3)), np.empty((n, k)), np.empty((n, k)), np.empty((n, k))
        tri, cut = np.empty((n, k), np.int64), np.empty((n, k), np.bool_)
        ts = self._triangles
        region_sampler_compiled.sample_kernel(
            np.ascontiguousarray(u, np.float64), *self._kernel_geometry(points), ts.a, ts.b,
            ts.c, ts.alpha, ts.area, ts.tan_half_ab, ts.tan_half_ac, ts.orth_ca, ts.flat,
            wi, pdf, tri, u0, prob, cut)
        if cut.any():
            idx = np.nonzero(cut)
            rows = points.scratch[self]["rows"][idx[0]]
            w, total = _sample_clipped(self.tess.triangles[tri[idx]], self.normals(points)[idx[0]],
                                       u0[idx], u[..., 1][idx])
            p = self._density(prob[idx], total) * points.scratch[self]["active"][rows]
            ok = (p > 0) & finite3(w)
            wi[idx] = np.where(ok[:, None], w, 0.0)
            pdf[idx] = np.where(ok, p, 0.0)
        return DirectionSamples(wi, pdf)

    def _pdf_compiled(self, points: ShadingPoints, wi: np.ndarray) -> np.ndarray:
        """pdf() by region_sampler_compiled.pdf_kernel; directions in triangles the horizon
        cuts get their clipped area here, as pdf() does."""
        wi = np.ascontiguousarray(wi, np.float64)
        n, k = wi.shape[:2]
        pdf, cut = np.empty((n, k)), np.empty((n, k), np.bool_)
        region_sampler_compiled.pdf_kernel(wi, *self._kernel_geometry(points),
                                           *self.tess._tree, pdf, cut)
        if cut.any():
            idx = np.nonzero(cut)
            tri = self.tess.locate(wi[idx])
            rows = points.scratch[self]["rows"][idx[0]]
            prob = self.probability(points.scratch[self]["cdf"], rows, tri)
            v = self.tess.triangles[tri]
            area = sph.clip_to_hemisphere(v[:, 0], v[:, 1], v[:, 2],
                                          self.normals(points)[idx[0]])[2]
            pdf[idx] = self._density(prob, area)
        return pdf

    def pdf(self, points: ShadingPoints, wi: np.ndarray) -> np.ndarray:
        if jit.enabled and wi.ndim == 3:
            return self._pdf_compiled(points, wi)
        table = points.scratch[self]
        n = wi.shape[0]
        rows = table["rows"].reshape((-1,) + (1,) * (wi.ndim - 2))
        tri = self.tess.locate(wi)
        prob = self.probability(table["cdf"], rows, tri)
        if self.horizon_split:
            ns = np.broadcast_to(self.normals(points).reshape((n,) + (1,) * (wi.ndim - 2) + (3,)),
                                 wi.shape)
            p = self._density(prob, self.visible_area(tri, ns))
            p = np.where(dot(wi, ns) >= 0.0, p, 0.0)
        else:
            p = self._density(prob, self.tess.solid_angles[tri])
        active = table["active"][rows]
        # (a finite wi has a non-zero |wi| sum exactly when a component is non-zero)
        return np.where(active & finite3(wi) & any3(wi), p, 0.0)
