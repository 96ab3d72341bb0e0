"""Importance sampling of an environment in proportion to its bilinear radiance.

The density is a bilinear function of (cos theta, u) over a grid of nodes: node row k
sits at theta_k = pi (k + 0.5) / H and node column j at u = (j + 0.5) / W, the texel
centres of an H x W map, plus one node row at each pole. A cell of the density is the
patch between four neighbouring nodes (columns wrap at the seam), the same patches the
texture lookup blends between. For a map whose mapping is a rotation the nodes hold the
texels' luminance, so the density follows the radiance the renderer reads *inside* each
texel too: a piecewise-constant table gives a texel one density while the bilinear
radiance across it runs from its own value to its neighbours', which on a small sun
multiplied a diffuse surface's variance by three or four (benchmarks/README.md).

Cycles' REPEAT extension blends the top texel row with the bottom one within half a
texel of either pole, so both pole rows hold the mean of the two. The density is linear
in cos theta across a cell row where the radiance is linear in theta: within a few
percent of each other away from the poles, up to a factor of 2 in the two rows next to
a pole (a variance cost over a tiny solid angle, never a bias). A floor of `floor`
times the mean is added to every node, so the density is positive everywhere; with no
floor it is still positive wherever the radiance is, because both blend the same
non-negative texels with positive weights.

Sampling inverts the density exactly: a cell row from the marginal (u[1]), then cos theta
inside it from the row's linear profile, then the column from the conditional at that
height (a blend of the two node rows' cumulative sums), then u inside the cell from the
linear profile across it. Both steps are monotone in their number, so stratified numbers
stay stratified. pdf(d) is one bilinear lookup: pdf = q(d) / integral(q).

Maps over `max_cells` texels use block means as nodes; other mappings (location,
non-uniform scale) a world-space grid of up to `world_grid` rows whose nodes are the
radiance's luminance averaged over 4 x 4 points around each; there the floor (at least
1e-2) is what keeps pdf > 0 wherever radiance > 0. Constant or black worlds sample the
sphere uniformly.
"""
from __future__ import annotations

import numpy as np

from . import environment_compiled, frames, jit
from .color import luminance
from .equirect import FOUR_PI, equirect_to_direction, safe_normalize, uniform_sphere
from .interval_index import IntervalIndex


# the compiled sampler's image argument when no lookup is asked for
_NO_IMAGE = np.zeros((1, 1, 3), np.float32)


class EnvironmentSampler:
    """Sample directions of an Environment (core/environment.py) and give their density."""

    def __init__(self, env, max_cells: int = 4096 * 2048, floor: float = 1e-3,
                 world_grid: int = 256):
        # no reference to env is kept (env holds its sampler: a cycle would keep both
        # images alive until the cyclic collector ran), only the rotation to world
        self.uniform = True
        self.in_map_space = False
        self._q = None              # map -> world: d @ q, for a rotated map sampled in map space
        if env.image is None or env.strength <= 0 or not env.image.any():
            return
        if env.is_rotation_only:
            self.in_map_space = True
            self._q = None if env._identity else env._q.copy()
            grid = _map_nodes(env.image, max_cells)
            floor_frac, repeat = floor, True
        else:
            grid = _world_nodes(env, world_grid)
            floor_frac, repeat = max(floor, 1e-2), False
        if not self._build(grid, floor_frac, repeat):
            return                  # nothing to follow: uniform
        # the map -> world rotation as the kernels take it (identity when there is none)
        self._rotation = np.eye(3) if self._q is None else np.ascontiguousarray(self._q)

    def _build(self, grid: np.ndarray, floor_frac: float, repeat: bool) -> bool:
        """Tables of the density over node grid `grid` (H, W); `repeat`: the pole rows
        blend the first and last rows, as the map's REPEAT lookup does (a world-space
        grid's poles are its own first and last rows)."""
        H, W = grid.shape
        # float32 nodes (texels are float32), float64 sums: half the memory of a float64
        # grid, and sampling and pdf read the same values
        nodes = np.empty((H + 2, W), np.float32)
        nodes[1:-1] = grid
        del grid
        nodes[0], nodes[-1] = ((0.5 * (nodes[1] + nodes[-2]),) * 2 if repeat
                               else (nodes[1], nodes[-2]))
        theta = np.pi * (np.arange(H) + 0.5) / H
        z = np.concatenate([[1.0], np.cos(theta), [-1.0]])              # decreasing
        dz = z[:-1] - z[1:]                                             # (H + 1,) cell rows

        def row_masses(node_sums):
            # a cell row is linear in z between its node rows; a node row's sum is its
            # cells' mean times W
            return dz * 0.5 * (node_sums[:-1] + node_sums[1:])
        total = float(row_masses(nodes.sum(axis=1, dtype=np.float64)).sum()) * 2 * np.pi / W
        if not np.isfinite(total) or total <= 0:
            return False
        nodes += np.float32(floor_frac * total / FOUR_PI)
        self.uniform = False
        self.shape = (H, W)                         # node grid (cells: H + 1 rows)
        self.nodes = nodes
        self.z_edges = z                            # node rows' cos theta, the cells' edges
        # cells' u edges: node columns at (j + 0.5) / W; column W - 1 wraps over the seam
        self.u_edges = np.concatenate([[0.0], (np.arange(W) + 0.5) / W, [1.0]])
        # per node row: cumulative cell masses (trapezoids) along u, (H + 2, W + 1)
        self.prefix = np.zeros((H + 2, W + 1))
        ring = np.roll(nodes, -1, axis=1).astype(np.float64)
        ring += nodes
        ring *= 0.5
        np.cumsum(ring, axis=1, out=self.prefix[:, 1:])
        del ring
        self.row_cdf = np.concatenate([[0.0], np.cumsum(row_masses(self.prefix[:, -1]))])
        self.total = float(self.row_cdf[-1])
        # pdf(d) = q(d) / norm: the row masses times the du -> dphi factor
        self.norm = self.total * 2 * np.pi / W
        self._row_of_cdf = IntervalIndex(self.row_cdf)
        # the compiled sampler's cut-point tables, where each search starts and ends: the
        # rows' are the interval index's own
        self.row_guide = self._row_of_cdf.first_above
        self.column_guide = _first_above(self.prefix, max(1, W // 2))
        return True

    # -- sampling ----------------------------------------------------------------------
    def sample(self, u) -> tuple[np.ndarray, np.ndarray]:
        """u (..., 2) in [0, 1) -> (wi (..., 3) float64 unit world directions, pdf (...))."""
        u = np.asarray(u, np.float64)
        shape = u.shape[:-1]
        u = u.reshape(-1, 2)
        u = np.clip(np.where(np.isfinite(u), u, 0.0), 0.0, 1.0)    # as the kernel does
        if self.uniform:
            return uniform_sphere(u).reshape(shape + (3,)), np.full(shape, 1.0 / FOUR_PI)
        if jit.enabled:
            wi, pdf, _ = self._sample_compiled(u, _NO_IMAGE, 1.0, lookup=False)
            return wi.reshape(shape + (3,)), pdf.reshape(shape)
        W = self.shape[1]
        P, N = self.prefix, self.nodes
        # the cell row from the marginal, then the height inside it from the row's profile
        t1 = np.minimum(u[:, 1] * self.total, np.nextafter(self.total, 0))
        r = self._row_of_cdf.locate(t1)
        lo, hi = self.row_cdf[r], self.row_cdf[r + 1]
        fy = np.clip((t1 - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0, 1.0)
        t = _linear_inverse(fy, P[r, W], P[r + 1, W])

        def blend(c):           # the conditional's cumulative mass of the cells before c
            return (1 - t) * P[r, c] + t * P[r + 1, c]

        # the column from the conditional at that height, by a binary search of the blend
        end = blend(W)
        target = np.minimum(u[:, 0] * end, np.nextafter(end, 0))
        c, top = np.zeros(r.size, np.int64), np.full(r.size, W, np.int64)
        while np.any(c + 1 < top):
            mid = (c + top) >> 1
            right_of = blend(mid) <= target
            c, top = np.where(right_of, mid, c), np.where(right_of, top, mid)
        b0, b1 = blend(c), blend(c + 1)
        fx = np.clip((target - b0) / np.where(b1 > b0, b1 - b0, 1.0), 0.0, 1.0)
        c1 = (c + 1) % W
        left = (1 - t) * N[r, c] + t * N[r + 1, c]
        right = (1 - t) * N[r, c1] + t * N[r + 1, c1]
        x = _linear_inverse(fx, left, right)
        q = (1 - x) * left + x * right
        z = self.z_edges[r] + t * (self.z_edges[r + 1] - self.z_edges[r])
        uu = np.mod((c + x + 0.5) / W, 1.0)
        d = self.to_world(equirect_to_direction(np.pi - 2 * np.pi * uu, z))
        return d.reshape(shape + (3,)), (q / self.norm).reshape(shape)

    def sample_with_lookup(self, u, image: np.ndarray, strength: float):
        """sample(u), and the bilinear lookup of `image` (H, W, 3) float32 times strength
        along each draw, (..., 3) float32, from the draw's own map coordinates. Only for
        a compiled sampler in map space, `image` being that map."""
        if not (jit.enabled and self.in_map_space and not self.uniform):
            raise ValueError("a lookup with the draws needs a compiled sampler in map space")
        u = np.asarray(u, np.float64)
        shape = u.shape[:-1]
        wi, pdf, radiance = self._sample_compiled(u.reshape(-1, 2), image, strength, lookup=True)
        return wi.reshape(shape + (3,)), pdf.reshape(shape), radiance.reshape(shape + (3,))

    def _sample_compiled(self, u: np.ndarray, image: np.ndarray, strength: float,
                         lookup: bool):
        """The compiled draws of u (n, 2), with the lookup of image if `lookup`."""
        n = u.shape[0]
        wi, pdf = np.empty((n, 3)), np.empty(n)
        radiance = np.empty((n if lookup else 0, 3), np.float32)
        environment_compiled.sample_kernel(
            np.ascontiguousarray(u), self.nodes, self.prefix, self.row_cdf,
            self.row_guide, self.column_guide, self.z_edges, self.norm, self._rotation,
            self._q is not None, wi, pdf, image, np.float32(strength), radiance)
        return wi, pdf, radiance

    def to_world(self, own: np.ndarray) -> np.ndarray:
        """Directions in the sampler's own space (map space, or world) -> world."""
        if not self.in_map_space:
            return own
        m = safe_normalize(own)
        return m if self._q is None else m @ self._q

    def to_own(self, world: np.ndarray) -> np.ndarray:
        """World directions -> unit directions in the sampler's own space."""
        d = safe_normalize(world)
        return d if self._q is None else d @ self._q.T

    def pdf(self, wi) -> np.ndarray:
        """Solid-angle density (float64) of world directions wi (..., 3); any length,
        zero vectors give 0."""
        wi = np.asarray(wi, np.float64)
        shape = wi.shape[:-1]
        if jit.enabled and not self.uniform:
            pdf = np.empty(int(np.prod(shape)))
            environment_compiled.pdf_kernel(
                np.ascontiguousarray(wi.reshape(-1, 3)), self.nodes, self.z_edges, self.norm,
                self._rotation, self._q is not None, pdf)
            return pdf.reshape(shape)
        d = self.to_own(wi.reshape(-1, 3))
        valid = frames.any3(np.abs(d) > 0)
        if self.uniform:
            return np.where(valid, 1.0 / FOUR_PI, 0.0).reshape(shape)
        return np.where(valid, self._density(d) / self.norm, 0.0).reshape(shape)

    def _density(self, d: np.ndarray) -> np.ndarray:
        """The unnormalised bilinear density at unit own-space directions d (n, 3)."""
        H, W = self.shape
        z = np.clip(d[:, 2], -1.0, 1.0)
        # node rows are even in angle: the cell row from theta, the blend from z
        r = np.clip(np.floor(np.arccos(z) * (H / np.pi) + 0.5).astype(np.int64), 0, H)
        z0, z1 = self.z_edges[r], self.z_edges[r + 1]
        t = np.clip((z0 - z) / (z0 - z1), 0.0, 1.0)
        uu = np.mod(0.5 - np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi), 1.0)
        s = np.mod(uu * W - 0.5, W)
        c = np.minimum(np.floor(s).astype(np.int64), W - 1)
        x = np.clip(s - c, 0.0, 1.0)
        c1 = (c + 1) % W
        N = self.nodes
        left = (1 - t) * N[r, c] + t * N[r + 1, c]
        right = (1 - t) * N[r, c1] + t * N[r + 1, c1]
        return (1 - x) * left + x * right


def _first_above(cumulative: np.ndarray, bins: int, block: int = 128) -> np.ndarray:
    """(rows, bins + 1) int32: per row of non-decreasing cumulative sums (rows, n), the
    first index whose sum is above the fraction b / bins of the row's last, for each b
    (n if none). A search for any value in bin b then lies between the entries b and b + 1
    (environment_compiled checks that before it trusts them)."""
    rows, n = cumulative.shape
    out = np.empty((rows, bins + 1), np.int32)
    # a sum is at or below b / bins from b = ceil(share * bins) on: count them per bin and
    # row, `block` rows at a time (small temporaries: a 4K map's whole-table ones cost
    # more in fresh pages than in arithmetic)
    for start in range(0, rows, block):
        part = cumulative[start:start + block]
        last = part[:, -1:]
        share = np.divide(part, last, out=np.zeros_like(part), where=last > 0)
        first_bin = np.minimum(np.ceil(share * bins), bins + 1).astype(np.int64)
        first_bin += (bins + 2) * np.arange(part.shape[0])[:, None]
        counts = np.bincount(first_bin.ravel(), minlength=part.shape[0] * (bins + 2))
        np.cumsum(counts.reshape(-1, bins + 2)[:, :bins + 1], axis=1, out=out[start:start + block])
    return out


def _linear_inverse(xi, a, b):
    """The s in [0, 1] where the density a (1 - s) + b s (a, b >= 0) has cumulative share
    xi: the root of a quadratic, in the form that stays accurate when a ~ b."""
    root = np.sqrt((1 - xi) * a * a + xi * b * b)
    den = a + root
    return np.clip(np.where(den > 0, xi * (a + b) / np.where(den > 0, den, 1.0), xi), 0.0, 1.0)


def _map_nodes(image: np.ndarray, max_cells: int) -> np.ndarray:
    """(H, W) luminance of an (H, W, 3) map's texels (float32), or the solid-angle-weighted
    means of 2^k x 2^k blocks of them (float64) when the map has more than max_cells."""
    lum = np.maximum(luminance(image).astype(np.float32), 0)
    H, W = lum.shape
    f = 1
    while (H // f) * (W // f) > max_cells and f < min(H, W):
        f *= 2
    if f == 1:
        return lum
    rows = np.unique(np.round(np.linspace(0, H, max(1, H // f) + 1)).astype(np.int64))
    cols = np.unique(np.round(np.linspace(0, W, max(1, W // f) + 1)).astype(np.int64))
    z = np.cos(np.pi * np.arange(H + 1) / H)
    row_area = (z[:-1] - z[1:])[:, None]
    m = np.add.reduceat(np.add.reduceat(lum * row_area.astype(np.float32), rows[:-1], axis=0,
                                        dtype=np.float64), cols[:-1], axis=1)
    zb = np.cos(np.pi * rows / H)
    return m / np.outer(zb[:-1] - zb[1:], np.diff(cols))


def _world_nodes(env, n_rows: int) -> np.ndarray:
    """(Hs, 2 Hs) luminance of a world-space grid's cells, 4 x 4 points each."""
    Hs = max(2, min(n_rows, env.height))
    Ws = 2 * Hs
    s = (np.arange(4) + 0.5) / 4
    zc = np.cos(np.pi * np.arange(Hs + 1) / Hs)
    z = zc[:-1, None] + (zc[1:] - zc[:-1])[:, None] * s[None, :]        # (Hs, 4)
    uu = (np.arange(Ws) / Ws)[:, None] + (1.0 / Ws) * s[None, :]        # (Ws, 4)
    phi = np.pi - 2 * np.pi * uu
    d = equirect_to_direction(phi[None, None, :, :], z[:, :, None, None])
    lum = luminance(env.radiance(d.reshape(-1, 3)).astype(np.float64))
    return np.maximum(lum.reshape(Hs, 4, Ws, 4).mean(axis=(1, 3)), 0.0)
