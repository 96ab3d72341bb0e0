"""BRDF x environment convolution maps (claims 13, 14, 16), built once before rendering.

For every spherical triangle t of a tessellation and one BRDF lobe, a small lat-long map
over the lobe's free direction f (the normal for diffuse, the mirror direction for glossy)
holds C_t(f) = integral over t of lobe(f, w) Lum(w) dw, with Lum the luminance of what the
renderer sees (Environment.radiance: bilinear lookup, strength included). At render time
the region sampler reads every triangle's C_t at a shading point's free direction.

Construction (vectorised over groups of triangles that share grid sizes):
1. each triangle is cut into K x K cells: the images of a grid on the unit square under
   the area-preserving map `spherical_triangle.sample_uniform`, so a cell's solid angle
   is exactly its share of the square. K is chosen so that a cell is at most about a
   third as wide as the lobe. The grid is uniform in u0 and quadratic in u1, which keeps the
   cells at the vertex where u1 = 0 as compact as the rest.
2. each cell is supersampled (S x S points, about half an environment pixel apart, so
   that a sun smaller than a cell is neither missed nor aliased; sample_uniform is
   called on the grid's two u1 edges only and the rest filled in, see _grid_points). The samples give the
   cell's energy E (integral of Lum) and the luminance-weighted mean and covariance of
   its directions: a sun acts from where it is, not from the cell centre.
3. C_t(f) = sum over t's cells of E x (mean of the lobe over the cell), the mean taken
   from the mean and variance of f . w over the cell (exact to second order in the cell
   size; see LobeSpec._cell_mean), at every texel direction and at the two poles (stored
   so that lookups are continuous there).
Cheaper where it does not change the map (FORMAT_VERSION 2):
- cells that would need more than COARSE_SUPERSAMPLES_PER_SIDE supersamples per side read
  a box-filtered level of the luminance (_LuminancePyramid) at that many, unless their
  samples touch a pixel PEAK_RATIO x brighter than the cell's mean (a sun, a bright edge
  the box would blur in): those triangles are redone at full resolution;
- glossy maps are computed at the rows their lobe needs (build_resolution) and read out
  bilinearly at the map's texels (same shape, same lookup);
- chunks run on BUILD_THREADS threads, `should_stop` asked before each.
The cost is the full-resolution triangles' lookups and, for narrow lobes, the
(cells x texels) lobe evaluation.
"""
from __future__ import annotations

import collections
import concurrent.futures
import dataclasses
import functools
import os
import threading
import weakref

import numpy as np

from . import convolution_maps_compiled, jit
from . import spherical_triangle as sph
from .cancel import check as check_cancel
from .color import luminance

# Narrowest glossy lobe a map of resolution R represents: alpha_min = ALPHA_TEXELS / R.
# The lobe is ~2 alpha wide in w and a texel ~pi / R: at alpha = 2 / R the lobe spans
# ~1.3 texels, and the bilinear lookup of a point light's map is ~10 % off in L1 and keeps
# >= 2/3 of the peak; at 1 / R it is ~30 % off with the peak down to ~1/4 (measured in
# test_minimum_alpha_resolves_the_lobe).
ALPHA_TEXELS = 2.0
MIN_MAP_RES, MAX_MAP_RES = 2, 256   # rows of a map (the settings' range)
# A map is computed at the resolution its lobe needs and read out bilinearly at the
# texels of the one asked for: rows enough for alpha x rows >= BUILD_TEXELS_PER_ALPHA
# (bilinear reads of such a lobe are ~1 % off in L1, see ALPHA_TEXELS: the error falls
# like (alpha R)^-2). Diffuse maps are computed at full resolution: read out from 32 rows
# their exact zeros (a triangle wholly behind f) blur into up to 17x-off values.
BUILD_TEXELS_PER_ALPHA = 8.0
# bumped whenever the method or the arrays of to_arrays() change (part of cache keys)
FORMAT_VERSION = 2

# Quadrature cells: at most this fraction of the lobe's width in w, K clamped to the range.
CELL_PER_LOBE_WIDTH = 0.35
DIFFUSE_LOBE_WIDTH = 0.25        # radians: what the clamped cosine's kink needs, not its size
MIN_CELLS_PER_SIDE = 2
MAX_CELLS_PER_SIDE = 48
# Energy supersamples: spacing in environment pixels, of the pixel's narrower side. A
# one-pixel sun's energy in a cell, over random positions: 1 px apart, up to 17 % off
# (rms 5 %); 0.5 px apart, up to 4 % (rms 1.4 %). At least 2 per side (for the
# covariance), at most this many.
SUPERSAMPLE_SPACING_PIXELS = 0.5
MAX_SUPERSAMPLES_PER_SIDE = 64
# Beyond this many environment lookups (maps over ~2k x 1k) the spacing grows instead.
MAX_ENVIRONMENT_LOOKUPS = 1 << 22
# Cells wider than COARSE_SUPERSAMPLES_PER_SIDE samples at that spacing read a box-filtered
# level of the luminance (2^l pixels, spacing at most 2^l pixels: the box integrates what
# point samples would alias) with at least this many samples per side, unless a cell's
# samples touch a pixel over PEAK_RATIO x the cell's mean (plus PEAK_FLOOR x the world's
# mean): a sun, or the edge of a bright region the box would blur into the triangle; such
# triangles are sampled at full resolution as before.
COARSE_SUPERSAMPLES_PER_SIDE = 4
PEAK_RATIO = 4.0
PEAK_FLOOR = 1e-3
# Memory bounds: supersamples per chunk (~100 MB of temporaries), and float32 entries per
# (nodes x texels) block (4M entries = 16 MB; three are alive at a time).
_SAMPLES_PER_CHUNK = 1 << 18
_BLOCK_ENTRIES = 1 << 22
_LOOKUP_BLOCK_ENTRIES = 1 << 17
_FLOAT32_MAX = np.finfo(np.float32).max
# chunks built at once (each on its own thread; about 100 MB of temporaries each)
BUILD_THREADS = max(1, min(2, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                           else (os.cpu_count() or 1)))


@dataclasses.dataclass(frozen=True)
class LobeSpec:
    """A BRDF lobe as a normalised density over the sphere of w, a function of c = f . w.

    diffuse: max(0, c) / pi. glossy(alpha): the mirror reflections of GGX normals at
    normal incidence, D(theta_h) / 4 with cos^2 theta_h = (1 + c) / 2 (alpha = roughness^2).
    """
    kind: str
    alpha: float = 0.0

    def __post_init__(self):
        if self.kind not in ("diffuse", "glossy"):
            raise ValueError(f"lobe kind must be 'diffuse' or 'glossy', got {self.kind!r}")
        alpha = float(self.alpha)
        if self.kind == "diffuse":
            alpha = 0.0                    # so that equal lobes compare and hash equal
        elif not (np.isfinite(alpha) and alpha > 0.0):
            raise ValueError(f"glossy lobe needs a finite alpha > 0, got {self.alpha!r}")
        object.__setattr__(self, "alpha", alpha)

    @property
    def width(self) -> float:
        """Angular size in w (radians) the quadrature has to resolve."""
        return DIFFUSE_LOBE_WIDTH if self.kind == "diffuse" else 2.0 * self.alpha

    def density(self, cos_angle: np.ndarray) -> np.ndarray:
        """Density at c = f . w (any shape); float32 in gives float32 out, else float64."""
        c = np.asarray(cos_angle)
        c = np.clip(c, -1.0, 1.0).astype(np.result_type(c.dtype, np.float32))
        one = c.dtype.type(1.0)
        if self.kind == "diffuse":
            return np.maximum(c, 0) * c.dtype.type(1.0 / np.pi)
        a2 = self.alpha * self.alpha
        # D/4 = alpha^2 / (pi t^2) with t = (1 - c) + alpha^2 (1 + c): no cancellation at c = 1
        t = (one - c) + c.dtype.type(a2) * (one + c)
        return c.dtype.type(a2 / np.pi) / (t * t)

    @property
    def mean_scale(self) -> float:
        """The factor _cell_mean leaves out of its block (1/pi, or alpha^2/pi)."""
        return (1.0 if self.kind == "diffuse" else self.alpha * self.alpha) / np.pi

    def _cell_mean(self, x: np.ndarray, spread: np.ndarray) -> tuple[np.ndarray, float]:
        """Mean density over a cell across which c = f . w has mean x and half-range
        `spread`, taking c uniform on [x - spread, x + spread]: exact to second order in
        the cell size (and exact for the kink of the clamped cosine under that model).
        Returns (mean / scale, scale); x and spread are overwritten (big blocks)."""
        if self.kind == "diffuse":
            above = x >= spread                     # the cell lies wholly above the horizon
            out = np.add(x, spread)
            np.maximum(out, 0, out=out)
            out *= out
            np.maximum(spread, np.float32(1e-30), out=spread)
            spread *= 4
            out /= spread                           # (x + s)^2 / 4s where the horizon cuts
            np.copyto(out, x, where=above)
            return out, self.mean_scale
        # glossy: 1/t^2 averaged over t uniform on [t0 - B s, t0 + B s] is exactly
        # 1 / ((t0 - B s)(t0 + B s)); t never falls below its value at c = 1 (2 alpha^2)
        a2 = self.alpha * self.alpha
        A, B = np.float32(1.0 + a2), np.float32(1.0 - a2)
        x *= -B
        x += A                                        # t0
        spread *= B
        low = np.subtract(x, spread)
        np.maximum(low, np.float32(2.0 * a2), out=low)
        x += spread
        x *= low
        np.reciprocal(x, out=x)
        return x, self.mean_scale

    def key(self) -> tuple:
        """Identifies the lobe in cache keys."""
        return (self.kind, float(self.alpha))


def minimum_alpha(map_res: int) -> float:
    """The narrowest glossy lobe (alpha) a map with `map_res` rows represents."""
    return float(ALPHA_TEXELS / max(1, int(map_res)))


def build_resolution(lobe: LobeSpec, map_res: int) -> int:
    """Rows at which `lobe`'s map is computed, for a map of `map_res` rows."""
    R = int(map_res)
    need = R if lobe.kind == "diffuse" else int(np.ceil(BUILD_TEXELS_PER_ALPHA / lobe.alpha))
    return int(min(R, max(MIN_MAP_RES, need)))


def texel_directions(map_res: int) -> np.ndarray:
    """(R, 2R, 3) float64 texel-centre directions, lat-long about world +Z: row i has
    theta = pi (i + 0.5) / R, column j has phi = 2 pi (j + 0.5) / (2R)."""
    R = int(map_res)
    theta = np.pi * (np.arange(R) + 0.5) / R
    phi = np.pi * (np.arange(2 * R) + 0.5) / R
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    return np.stack(np.broadcast_arrays(st * np.cos(phi), st * np.sin(phi), ct), axis=-1)


class ConvolutionMap:
    """C_t over free directions for one lobe: `values` (R, 2R, T) float32 at texel centres
    and `pole_values` (2, T) at +Z and -Z.

    `lookup` is bilinear between texel centres, wrapping in phi. Between the first (last)
    row centre and the pole it blends towards the pole value instead of clamping to the
    row, so that it is continuous everywhere on the sphere (a clamped row varies with phi
    right up to the pole, where phi is meaningless)."""

    def __init__(self, lobe: LobeSpec, map_res: int, values: np.ndarray,
                 pole_values: np.ndarray | None = None):
        R = int(map_res)
        values = np.asarray(values, np.float32)
        if values.ndim != 3 or values.shape[:2] != (R, 2 * R):
            raise ValueError(f"values must have shape ({R}, {2 * R}, T), got {values.shape}")
        T = values.shape[2]
        if pole_values is None:
            # maps from elsewhere without poles: the ring of row centres around each pole
            pole_values = np.stack([values[0].mean(axis=0), values[-1].mean(axis=0)])
        pole_values = np.asarray(pole_values, np.float32).reshape(2, T)
        # one table with a pole row on either side, so a lookup is always 4 row gathers
        table = np.empty((R + 2, 2 * R, T), np.float32)
        table[1:R + 1] = values
        table[0] = pole_values[0]
        table[R + 1] = pole_values[1]
        self.lobe = lobe
        self.map_res = R
        self._table = table
        self._rows = table.reshape(-1, T)

    @property
    def values(self) -> np.ndarray:
        return self._table[1:self.map_res + 1]

    @property
    def pole_values(self) -> np.ndarray:
        return self._table[[0, self.map_res + 1], 0]

    @property
    def triangle_count(self) -> int:
        return self._table.shape[2]

    def lookup(self, free_dirs: np.ndarray) -> np.ndarray:
        """(n, 3) unit directions -> (n, T) float32 interpolated C_t."""
        d = np.asarray(free_dirs, np.float64).reshape(-1, 3)
        R = self.map_res
        x, y, z = d[:, 0], d[:, 1], d[:, 2]
        theta = np.nan_to_num(np.arctan2(np.hypot(x, y), z))
        phi = np.nan_to_num(np.arctan2(y, x))
        # row coordinate: row i's centre at i, poles at -0.5 and R - 0.5
        ry = np.clip(theta * (R / np.pi) - 0.5, -0.5, R - 0.5)
        i0 = np.minimum(np.floor(ry), R - 1)
        ty = ry - i0
        # the pole segments are half a row long
        ty = np.where(i0 < 0, 2.0 * ty - 1.0, np.where(i0 >= R - 1, 2.0 * ty, ty))
        cx = phi * (R / np.pi) - 0.5
        j0f = np.floor(cx)
        tx = cx - j0f
        j0 = np.mod(j0f.astype(np.int64), 2 * R)
        j1 = np.where(j0 == 2 * R - 1, 0, j0 + 1)
        r0 = (i0.astype(np.int64) + 1) * (2 * R)       # table row of the upper neighbour
        r1 = r0 + 2 * R
        corners = (r0 + j0, r0 + j1, r1 + j0, r1 + j1)
        ty = ty.astype(np.float32)[:, None]
        tx = tx.astype(np.float32)[:, None]
        weights = ((1 - ty) * (1 - tx), (1 - ty) * tx, ty * (1 - tx), ty * tx)
        rows = self._rows
        T = rows.shape[1]
        out = np.empty((d.shape[0], T), np.float32)
        # blocks of points small enough for the scratch rows to stay in cache (~2x faster
        # than whole-array passes for n x T in the hundreds of MB)
        step = max(16, _LOOKUP_BLOCK_ENTRIES // max(1, T))
        scratch = np.empty((min(step, d.shape[0]), T), np.float32)
        for s in range(0, d.shape[0], step):
            e = min(d.shape[0], s + step)
            o, tmp = out[s:e], scratch[:e - s]
            np.take(rows, corners[0][s:e], axis=0, out=o, mode="clip")
            o *= weights[0][s:e]
            for idx, w in zip(corners[1:], weights[1:]):
                np.take(rows, idx[s:e], axis=0, out=tmp, mode="clip")
                tmp *= w[s:e]
                o += tmp
        return out

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"kind": np.array(self.lobe.kind), "alpha": np.array(self.lobe.alpha),
                "map_res": np.array(self.map_res, np.int64),
                "values": np.ascontiguousarray(self.values),
                "pole_values": np.ascontiguousarray(self.pole_values)}

    def usable_as_weights(self) -> bool:
        """Every texel and pole value finite and non-negative."""
        t = self._table
        return bool(np.isfinite(t).all() and (t >= 0).all())

    @classmethod
    def from_arrays(cls, arrays) -> "ConvolutionMap":
        lobe = LobeSpec(str(np.asarray(arrays["kind"])), float(np.asarray(arrays["alpha"])))
        poles = arrays["pole_values"] if "pole_values" in arrays else None
        return cls(lobe, int(np.asarray(arrays["map_res"])), arrays["values"], poles)


# -- building ----------------------------------------------------------------------------
def _free_directions(map_res: int) -> np.ndarray:
    """(2 R^2 + 2, 3) float64: every texel centre, then +Z and -Z."""
    tex = texel_directions(map_res).reshape(-1, 3)
    return np.concatenate([tex, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])


def _quadratic_forms(f: np.ndarray) -> np.ndarray:
    """(n, 6) so that forms @ [Cxx, Cyy, Czz, Cxy, Cxz, Cyz] = f^T C f."""
    x, y, z = f[:, 0], f[:, 1], f[:, 2]
    return np.stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z], axis=-1)


def _sample_spacing(environment, tris: np.ndarray, omega: np.ndarray,
                    max_lookups: int) -> np.ndarray:
    """(T,) angular spacing of the energy supersamples: half an environment pixel where the
    triangle is, its narrower side (columns narrow with sin(theta) in map space, down to
    half their equator width), widened for all triangles alike if over budget."""
    if environment.is_constant:
        return np.full(len(tris), np.inf)
    H, W = max(1, environment.height), max(1, environment.width)
    centre = environment.to_map(tris.sum(axis=1))
    sin_theta = np.sqrt(np.clip(1.0 - centre[:, 2] ** 2, 0.0, 1.0))
    pixel = np.minimum(np.pi / H, 2 * np.pi / W * np.maximum(sin_theta, 0.5))
    spacing = SUPERSAMPLE_SPACING_PIXELS * pixel
    lookups = float(np.sum(omega / spacing ** 2))
    if lookups > max_lookups:
        spacing = spacing * np.sqrt(lookups / max(1, max_lookups))
    return spacing


def _luminance(environment, dirs: np.ndarray) -> np.ndarray:
    lum = luminance(environment.radiance(dirs)).astype(np.float64)
    return np.where(np.isfinite(lum) & (lum > 0), lum, 0.0)


def _cell_grid(K: int, S: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Supersample coordinates (K*S,) along u0 and u1, and each cell's area share (K, K).

    sample_uniform puts u1 = 0 on a vertex, with the distance from it growing like
    sqrt(u1); uniform u1 steps would make the cells at that vertex slivers sqrt(K) times
    longer than the rest. Quadratic steps in u1 keep the cells about as long as wide;
    the map preserves area, so a cell's weight is still exactly its share of the square."""
    e0 = np.arange(K + 1) / K
    e1 = e0 ** 2
    s = (np.arange(S) + 0.5) / S
    u0 = (e0[:-1, None] + np.diff(e0)[:, None] * s).reshape(-1)
    u1 = (e1[:-1, None] + np.diff(e1)[:, None] * s).reshape(-1)
    return u0, u1, np.outer(np.diff(e0), np.diff(e1))


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _grid_ends(tris: np.ndarray, g0: np.ndarray):
    """sample_uniform at (g0, 0) and (g0, 1): start, end (n, len(g0), 3), and (n,) whether
    the triangle is so small that its u1 = 0 points differ (then filled in along chords)."""
    return _grid_ends_of_groups(tris, [(np.arange(tris.shape[0]), g0)])[0]


def _grid_ends_of_groups(tris: np.ndarray, groups) -> list:
    """_grid_ends(tris[members], g0) for each (members, g0), from one sample_uniform call
    (its fixed cost, paid per group of a few triangles, was half a compiled build)."""
    if not groups:
        return []
    rows = np.concatenate([np.repeat(m, g0.size) for m, g0 in groups])
    u0 = np.concatenate([np.tile(g0, m.size) for m, g0 in groups])
    u = np.stack([np.repeat(u0, 2), np.tile([0.0, 1.0], u0.size)], axis=-1)
    a, b, c = (tris[np.repeat(rows, 2), k] for k in range(3))
    ends = np.nan_to_num(sph.sample_uniform(a, b, c, u)).reshape(-1, 2, 3)
    out, at = [], 0
    for m, g0 in groups:
        e = ends[at:at + m.size * g0.size].reshape(m.size, g0.size, 2, 3)
        at += m.size * g0.size
        start, end = np.ascontiguousarray(e[:, :, 0]), np.ascontiguousarray(e[:, :, 1])
        flat = np.abs(start - start[:, :1]).max(axis=(1, 2)) > 1e-12
        out.append((start, end, flat))
    return out


def _grid_points(tris: np.ndarray, g0: np.ndarray, g1: np.ndarray) -> np.ndarray:
    """sample_uniform on the product grid g0 x g1 for each triangle: (n, len(g0), len(g1), 3).

    Calls sample_uniform only at u1 = 0 and 1 and fills in u1 the way Arvo's map does:
    for fixed u0 the sample lies on the arc from B (u1 = 0) to C' (u1 = 1) with
    1 - cos(angle from B) proportional to u1. Triangles so small that sample_uniform
    maps them flat (u1 = 0 is then not one point) are filled in linearly along the chord.
    A test checks that this equals sample_uniform."""
    n = tris.shape[0]
    start, end, flat = _grid_ends(tris, g0)
    # (n, G0, 1) x (1, 1, G1) broadcasting from here on
    t = g1[None, None, :, None]
    one_minus_cos = t[..., 0] * (0.5 * np.sum((end - start) ** 2, axis=-1))[..., None]
    sin_angle = np.sqrt(np.clip(one_minus_cos * (2.0 - one_minus_cos), 0.0, 1.0))
    side = _unit(end - np.sum(end * start, axis=-1, keepdims=True) * start)
    p = ((1.0 - one_minus_cos)[..., None] * start[:, :, None]
         + sin_angle[..., None] * side[:, :, None])
    if flat.any():
        chord = _unit((1.0 - t) * start[flat][:, :, None] + t * end[flat][:, :, None])
        p[flat] = chord
    return p.reshape(n, g0.size, g1.size, 3)


class _LuminancePyramid:
    """The environment's luminance (strength included, NaN and negatives as 0) box-filtered
    into levels 2^l pixels wide, each with a 3 x 3-dilated block maximum, for bilinear
    lookups that match Environment.radiance's at level 0 (Cycles' REPEAT wrap in u and v).

    A sample at level l stands for the box-filtered image, so samples spaced up to 2^l
    pixels apart integrate it without aliasing; the dilated maximum bounds every pixel
    such a lookup touches (`peak`), which is how a cell finds out that it holds (or
    borders) a feature that the box blurs."""

    def __init__(self, environment):
        lum = np.nan_to_num(environment.luminance_image().astype(np.float32), nan=0.0,
                            posinf=_FLOAT32_MAX)
        np.maximum(lum, 0, out=lum)
        lum = lum[::-1]                       # rows counted from the bottom, as Cycles does
        self.levels, self.peaks = [], []
        peak = lum
        while True:
            H, W = lum.shape
            self.levels.append(self._padded(lum))
            self.peaks.append(self._dilated(peak))
            if H % 2 or W % 2 or min(H, W) < 4:
                break
            lum = 0.25 * (lum[0::2, 0::2] + lum[1::2, 0::2] + lum[0::2, 1::2] + lum[1::2, 1::2])
            peak = np.maximum(np.maximum(peak[0::2, 0::2], peak[1::2, 0::2]),
                              np.maximum(peak[0::2, 1::2], peak[1::2, 1::2]))

    @staticmethod
    def _padded(img):
        """(H + 1, W + 1): row and column 0 repeated at the end, so no lookup wraps."""
        H, W = img.shape
        out = np.empty((H + 1, W + 1), np.float32)
        out[:H, :W] = img
        out[H, :W] = img[0]
        out[:, W] = out[:, 0]
        return out

    @staticmethod
    def _dilated(img):
        m = img.copy()
        for axis in (0, 1):
            np.maximum(m, np.maximum(np.roll(m, 1, axis), np.roll(m, -1, axis)), out=m)
        return m

    @property
    def max_level(self) -> int:
        return len(self.levels) - 1

    def _coords(self, level: int, m: np.ndarray):
        img = self.levels[level]
        H, W = img.shape[0] - 1, img.shape[1] - 1
        u = 0.5 - np.arctan2(m[:, 1], m[:, 0]) * (1.0 / (2 * np.pi))
        v = 1.0 - np.arccos(np.clip(m[:, 2], -1.0, 1.0)) * (1.0 / np.pi)
        return u * W - 0.5, v * H - 0.5, H, W

    def bilinear(self, level: int, m: np.ndarray) -> np.ndarray:
        """(n,) float64 luminance at unit map-space directions (n, 3)."""
        x, y, H, W = self._coords(level, m)
        x0, y0 = np.floor(x), np.floor(y)
        tx, ty = x - x0, y - y0
        ix = x0.astype(np.int64) % W
        iy = y0.astype(np.int64) % H
        flat = self.levels[level].reshape(-1)
        i = iy * (W + 1) + ix
        a, b = flat[i], flat[i + 1]
        c, d = flat[i + (W + 1)], flat[i + (W + 2)]
        return (1 - ty) * (a + tx * (b - a)) + ty * (c + tx * (d - c))

    def peak(self, level: int, m: np.ndarray) -> np.ndarray:
        """(n,) float32: at least every pixel value `bilinear(level, m)` can touch."""
        x, y, H, W = self._coords(level, m)
        ix = np.rint(x).astype(np.int64) % W
        iy = np.rint(y).astype(np.int64) % H
        return self.peaks[level][iy, ix]


def _cell_moments(tris: np.ndarray, solid_angles: np.ndarray, K: int, S: int,
                  environment, constant_lum: float | None, pyramid=None, level: int = 0,
                  peak_floor: float = 0.0, ends=None):
    """Per cell of triangles sharing grid K x K (S x S supersamples, S >= 2): the
    luminance-weighted mean direction (n, K*K, 3) (not normalised: |m| < 1 carries the
    spread along the mean), covariance (n, K*K, 6) and energy (n, K*K); and for level > 0
    which triangles (n,) bool have a cell whose samples touch a peak (see PEAK_RATIO)."""
    n = tris.shape[0]
    g0, g1, share = _cell_grid(K, S)
    if jit.enabled:
        return _cell_moments_compiled(tris, solid_angles, K, S, g0, g1, share, environment,
                                      constant_lum, pyramid, level, peak_floor, ends)
    p = _grid_points(tris, g0, g1).reshape(n, K, S, K, S, 3)
    peaky = np.zeros(n, bool)
    if constant_lum is None:
        m = environment.to_map(p.reshape(-1, 3))
        lum = pyramid.bilinear(level, m).reshape(n, K, S, K, S, 1)
        if level > 0:
            peak = pyramid.peak(level, m).reshape(n, K, S, K, S).max(axis=(2, 4))
            mean = lum.reshape(n, K, S, K, S).mean(axis=(2, 4))
            peaky = np.any(peak > PEAK_RATIO * mean + peak_floor, axis=(1, 2))
    else:
        lum = np.ones((n, K, S, K, S, 1))
    cell_area = solid_angles[:, None] * share.reshape(1, K * K)
    total = lum.sum(axis=(2, 4), keepdims=True)                       # (n, K, 1, K, 1, 1)
    energy = total.reshape(n, K * K) * (cell_area / (S * S))
    if constant_lum is not None:
        energy = energy * constant_lum
    # moments about the plain centre keep their precision for tiny cells
    centre = p.mean(axis=(2, 4), keepdims=True)
    v = p - centre
    vv = np.concatenate([v * v, v[..., :1] * v[..., 1:], v[..., 1:2] * v[..., 2:]], axis=-1)
    plain_cov = vv.mean(axis=(2, 4), keepdims=True)
    lit = total > 0
    safe_total = np.where(lit, total, 1.0)
    shift = np.where(lit, (lum * v).sum(axis=(2, 4), keepdims=True) / safe_total, 0.0)
    lum_cov = np.where(lit, (lum * vv).sum(axis=(2, 4), keepdims=True) / safe_total, plain_cov)
    outer = np.concatenate([shift * shift, shift[..., :1] * shift[..., 1:],
                            shift[..., 1:2] * shift[..., 2:]], axis=-1)
    # each supersample stands for a sub-cell S^2 times smaller than the cell, whose own
    # spread the samples cannot see: the plain samples' spread is (1 - 1/S^2) of the cell's
    sub_cov = plain_cov / (S * S - 1)
    cov = lum_cov - outer + sub_cov
    # and a sub-cell's mean direction is shorter than its centre by half its spread
    mean = (centre + shift) * (1.0 - 0.5 * sub_cov[..., :3].sum(axis=-1, keepdims=True))
    return mean.reshape(n, K * K, 3), cov.reshape(n, K * K, 6), energy, peaky


def _cell_moments_compiled(tris, solid_angles, K, S, g0, g1, share, environment, constant_lum,
                           pyramid, level, peak_floor, ends=None):
    """_cell_moments by core/convolution_maps_compiled.py: the same arrays."""
    n = tris.shape[0]
    start, end, flat = ends if ends is not None else _grid_ends(tris, g0)
    mean, cov = np.empty((n, K * K, 3)), np.empty((n, K * K, 6))
    energy, peaky = np.empty((n, K * K)), np.zeros(n, bool)
    use_lum = constant_lum is None
    image = pyramid.levels[level] if use_lum else np.zeros((2, 2), np.float32)
    peaks = pyramid.peaks[level] if use_lum else np.zeros((1, 1), np.float32)
    convolution_maps_compiled.cell_moments_kernel(
        start, end, flat, g1, share, np.ascontiguousarray(solid_angles, np.float64), K, S,
        *environment.mapping, image, peaks,
        use_lum, PEAK_RATIO, float(peak_floor),
        use_lum and level > 0, mean, cov, energy, peaky)
    if not use_lum:
        energy *= constant_lum
    return mean, cov, energy, peaky


_PYRAMIDS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
_PYRAMIDS_LOCK = threading.Lock()


def _pyramid_of(environment) -> _LuminancePyramid:
    """The environment's luminance pyramid, built by its first map and shared by the rest
    (a plan builds one map per lobe), gone with the environment."""
    with _PYRAMIDS_LOCK:
        pyramid = _PYRAMIDS.get(environment)
        if pyramid is None:
            pyramid = _PYRAMIDS[environment] = _LuminancePyramid(environment)
        return pyramid


def build_convolution_map(lobe: LobeSpec, triangles: np.ndarray, solid_angles: np.ndarray,
                          environment, map_res: int,
                          max_lookups: int = MAX_ENVIRONMENT_LOOKUPS,
                          should_stop=None) -> ConvolutionMap:
    """The map of `lobe` for triangles (T, 3, 3) (unit, counter-clockwise) with solid
    angles (T,), lit by `environment` (core.environment.Environment). `should_stop` is
    asked before every chunk of triangles (core.cancel.RenderCancelled on a yes)."""
    tris = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    omega = np.nan_to_num(np.asarray(solid_angles, np.float64).reshape(-1))
    omega = np.maximum(omega, 0.0)
    T = tris.shape[0]
    R = int(map_res)
    if R < 1:
        raise ValueError(f"map_res must be >= 1, got {map_res}")
    Rb = build_resolution(lobe, R)
    F = _free_directions(Rb)
    out = np.zeros((F.shape[0], T), np.float32)       # the values' own layout: no transpose

    constant_lum = None
    if environment.is_constant:
        constant_lum = float(_luminance(environment, np.array([[0.0, 0.0, 1.0]]))[0])
    dark = (constant_lum == 0.0 if constant_lum is not None
            else not (environment.strength > 0 and environment.image.any()))
    if T and not dark:
        size = np.sqrt(omega)
        cell_target = CELL_PER_LOBE_WIDTH * lobe.width
        K = np.clip(np.ceil(size / cell_target), MIN_CELLS_PER_SIDE,
                    MAX_CELLS_PER_SIDE).astype(np.int64)
        spacing = _sample_spacing(environment, tris, omega, max_lookups)
        # one triangle's supersamples must fit in a chunk
        S_cap = np.minimum(MAX_SUPERSAMPLES_PER_SIDE, int(np.sqrt(_SAMPLES_PER_CHUNK)) // K)
        per_side = size / K / spacing                 # full-resolution samples per cell side
        S_fine = np.clip(np.rint(per_side), 2, np.maximum(2, S_cap)).astype(np.int64)
        pyramid, level, S, peak_floor = None, np.zeros(T, np.int64), S_fine, 0.0
        if constant_lum is None:
            pyramid = _pyramid_of(environment)
            ratio = np.nan_to_num(per_side / COARSE_SUPERSAMPLES_PER_SIDE, nan=0.0, posinf=0.0)
            level = np.clip(np.floor(np.log2(np.maximum(ratio, 1.0))), 0,
                            pyramid.max_level).astype(np.int64)
            S = np.where(level > 0, np.clip(np.rint(per_side / 2.0 ** level), 2,
                                            np.maximum(2, S_cap)), S_fine).astype(np.int64)
            peak_floor = PEAK_FLOOR * float(pyramid.levels[-1][:-1, :-1].mean())
        F32, forms = F.astype(np.float32), _quadratic_forms(F).astype(np.float32)
        members_all, again = np.arange(T), []
        for fine in (False, True):
            if fine:                  # triangles whose cells touch a peak: full resolution
                members_all = np.concatenate(again) if again else np.zeros(0, np.int64)
                level[members_all] = 0
                S[members_all] = S_fine[members_all]
            tasks = []
            group_id = (K * (MAX_SUPERSAMPLES_PER_SIDE + 1) + S) * 64 + level
            groups = [members_all[group_id[members_all] == gid]
                      for gid in np.unique(group_id[members_all])]
            # the compiled moments take each group's grid ends, found for all groups at once
            ends = (_grid_ends_of_groups(tris, [(m, _cell_grid(int(K[m[0]]), int(S[m[0]]))[0])
                                                for m in groups])
                    if jit.enabled else [None] * len(groups))
            for members, group_ends in zip(groups, ends):
                k, s, lv = int(K[members[0]]), int(S[members[0]]), int(level[members[0]])
                per_chunk = max(1, _SAMPLES_PER_CHUNK // (k * k * s * s))
                tasks += [functools.partial(
                    _accumulate_chunk, out, members[i:i + per_chunk], tris, omega, k, s, lobe,
                    F32, forms, environment, constant_lum, pyramid, lv, peak_floor,
                    group_ends and tuple(a[i:i + per_chunk] for a in group_ends))
                    for i in range(0, members.size, per_chunk)]
            again = [r for r in _run_tasks(tasks, should_stop) if r.size]

    np.minimum(out, _FLOAT32_MAX, out=out)      # sums of huge radiance stay finite
    if Rb < R:                                  # read out at the texels asked for
        coarse = ConvolutionMap(lobe, Rb, out[:2 * Rb * Rb].reshape(Rb, 2 * Rb, T),
                                out[2 * Rb * Rb:])
        out = coarse.lookup(_free_directions(R))
    return ConvolutionMap(lobe, R, out[:2 * R * R].reshape(R, 2 * R, T), out[2 * R * R:])


def _run_tasks(tasks, should_stop) -> list:
    """Run the chunks in order on up to BUILD_THREADS threads (NumPy releases the GIL),
    asking `should_stop` before each one is started; their results in order."""
    workers = max(1, min(BUILD_THREADS, len(tasks)))
    if workers == 1:
        out = []
        for task in tasks:
            check_cancel(should_stop)
            out.append(task())
        return out
    results, pending = [], collections.deque()
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        try:
            for task in tasks:
                check_cancel(should_stop)
                pending.append(pool.submit(task))
                while len(pending) >= workers:
                    results.append(pending.popleft().result())
            while pending:
                results.append(pending.popleft().result())
        finally:
            for f in pending:
                f.cancel()
    return results


def _accumulate_chunk(out, idx, tris, omega, K, S, lobe, F32, forms, environment, constant_lum,
                      pyramid, level, peak_floor, ends=None) -> np.ndarray:
    """out[:, idx] = C_t at every free direction, for triangles sharing grid K x K, S x S
    read at luminance level `level`; returns those of idx to redo at full resolution
    (left untouched in out). `ends`: their _grid_ends, if found already."""
    nodes_per_tri = K * K
    # texels per block so that a single triangle's (nodes x texels) block fits the budget
    f_chunk = int(min(F32.shape[0], max(1, _BLOCK_ENTRIES // nodes_per_tri)))
    mean, cov, energy, peaky = _cell_moments(tris[idx], omega[idx], K, S, environment,
                                             constant_lum, pyramid, level, peak_floor, ends)
    redo = idx[peaky]
    if peaky.any():
        idx, mean, cov, energy = idx[~peaky], mean[~peaky], cov[~peaky], energy[~peaky]
    mean = mean.reshape(-1, 3).astype(np.float32)
    cov = cov.reshape(-1, 6).astype(np.float32)
    energy = energy.reshape(-1)
    if jit.enabled:
        convolution_maps_compiled.lobe_sums_kernel(
            mean, cov, (energy * lobe.mean_scale).astype(np.float32),
            np.ascontiguousarray(F32.T), np.ascontiguousarray(forms.T), nodes_per_tri,
            lobe.kind == "diffuse", float(lobe.alpha) ** 2, idx, out)
        return redo
    tri_block = max(1, _BLOCK_ENTRIES // (nodes_per_tri * f_chunk))
    for t0 in range(0, idx.size, tri_block):
        t1 = min(idx.size, t0 + tri_block)
        sl = slice(t0 * nodes_per_tri, t1 * nodes_per_tri)
        for f0 in range(0, F32.shape[0], f_chunk):
            f1 = min(F32.shape[0], f0 + f_chunk)
            x = mean[sl] @ F32[f0:f1].T                               # (nodes, texels)
            spread = cov[sl] @ forms[f0:f1].T                         # variance of f.w
            np.maximum(spread, 0, out=spread)
            spread *= 3                                   # uniform: half-range^2 = 3 var
            np.sqrt(spread, out=spread)
            block, scale = lobe._cell_mean(x, spread)
            del spread
            block *= (energy[sl] * scale).astype(np.float32)[:, None]
            sums = block.reshape(t1 - t0, nodes_per_tri, f1 - f0).sum(axis=1)
            out[f0:f1, idx[t0:t1]] = sums.T
    return redo
