"""The environment: radiance of a `World` as Cycles' Environment Texture node sees it, and
an importance sampler for it.

Cycles facts reproduced here (intern/cycles, Blender 5.0):
- Mapping node, type POINT (kernel/svm/mapping_util.h): ``p = R @ (v * scale) + location``
  with ``R = euler_to_transform(rot) = Rz @ Ry @ Rx`` (Euler XYZ). The world's lookup vector
  v is the (unit) ray direction; `World.rotation` holds R.
- Environment Texture (kernel/svm/image.h, svm_node_tex_environment): ``co = safe_normalize(p)``
  then direction_to_equirectangular (kernel/camera/projection.h):
  ``u = 0.5 - atan2(y, x) / 2pi``, ``v = 1 - acos(z) / pi``; a zero vector gives (u, v) = (0, 0).
  So +X is the image centre, +Y is u = 0.25 (left of centre), +Z is the top row.
- Texture lookup (kernel/device/cpu/image.h, interp_linear): texel centres at (i + 0.5) / N,
  ``x = u * W - 0.5``, bilinear between floor(x) and floor(x) + 1, and the environment node
  registers its image with EXTENSION_REPEAT (scene/shader_nodes.cpp), so both u AND v wrap
  periodically: within half a texel of a pole the top row blends with the bottom row.
- Cycles' texture row 0 is the bottom of the picture; `World.image` has row 0 at the top
  (OpenImageIO order), so Cycles' texel row iy is our row H - 1 - iy.

Map space is the space of the lookup vector after the Mapping node; world space is the
ray direction. For pixel (row i from the top, column j) of an H x W map:
  theta in [pi i / H, pi (i + 1) / H] (polar angle from +Z), cos theta decreasing with i,
  phi = pi - 2 pi u with u in [j / W, (j + 1) / W]  (so phi decreases with j).
"""
from __future__ import annotations

import threading
from typing import Optional

import numpy as np

from . import environment_compiled, frames, jit
from .color import luminance
from .interval_index import IntervalIndex, locate_in_order
from .scene import World

FOUR_PI = 4.0 * np.pi
# the bilinear lookup gathers each cell's 2 x 2 texels as one row of a patch table
# (48 bytes per texel: 25 MB for a 1k map, 100 MB for 2k, 400 MB for 4k, 1.6 GB for 8k);
# maps whose table would pass this size gather their four texels one by one
PATCH_TABLE_BYTES = 256 << 20


def safe_normalize(d: np.ndarray) -> np.ndarray:
    """Unit vectors (float64); zero (or non-finite) vectors give zero, as Cycles does."""
    return frames.safe_normalize(d, fallback=(0.0, 0.0, 0.0))


def direction_to_equirect(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cycles' direction_to_equirectangular for unit (or zero) map-space vectors."""
    zero = ~frames.any3(np.abs(m) > 0)
    u = 0.5 - np.arctan2(m[..., 1], m[..., 0]) / (2 * np.pi)
    v = 1.0 - np.arccos(np.clip(m[..., 2], -1.0, 1.0)) / np.pi
    return np.where(zero, 0.0, u), np.where(zero, 0.0, v)


def equirect_to_direction(phi: np.ndarray, cos_theta: np.ndarray) -> np.ndarray:
    z = np.clip(cos_theta, -1.0, 1.0)
    s = np.sqrt(np.maximum(0.0, (1.0 - z) * (1.0 + z)))
    return np.stack(np.broadcast_arrays(s * np.cos(phi), s * np.sin(phi), z), axis=-1)


def _uniform_sphere(u: np.ndarray) -> np.ndarray:
    z = 1.0 - 2.0 * u[..., 1]
    return equirect_to_direction(2 * np.pi * u[..., 0], z)


class Environment:
    """Radiance of a World as a function of world-space direction, Cycles-exact."""

    def __init__(self, world: World):
        self.world = world
        self.strength = float(world.strength)
        self.color = np.asarray(world.color, np.float64).reshape(-1)[:3]
        img = None if world.image is None else np.asarray(world.image, np.float32)
        if img is not None:
            if img.ndim == 2:
                img = img[..., None]
            if img.shape[2] == 1:
                img = np.repeat(img, 3, axis=2)
            img = np.ascontiguousarray(img[..., :3])
        self.image = img
        self._patches: Optional[np.ndarray] = None
        self._patches_lock = threading.Lock()
        self.rotation = np.asarray(world.rotation, np.float64).reshape(3, 3)
        self.scale = np.asarray(world.mapping_scale, np.float64).reshape(3)
        self.location = np.asarray(world.mapping_location, np.float64).reshape(3)
        self._matrix = self.rotation * self.scale[None, :]      # R @ diag(scale)
        self._identity = (np.array_equal(self._matrix, np.eye(3))
                          and not self.location.any())
        # A mapping that is a rotation (or reflection) up to a positive factor preserves
        # solid angle, so the sampler can work in map space and rotate.
        mtm = self._matrix.T @ self._matrix
        c2 = float(np.trace(mtm)) / 3.0
        # Blender hands over float32 rotations: accept float32 rounding, then snap to the
        # nearest scaled orthogonal matrix so that lookups, sampling and pdf agree exactly
        self._orthogonal = (c2 > 0 and not self.location.any()
                            and np.allclose(mtm, c2 * np.eye(3), rtol=0, atol=1e-5 * c2))
        if self._orthogonal and not self._identity:
            u_, _, vt = np.linalg.svd(self._matrix)
            self._matrix = (u_ @ vt) * np.sqrt(c2)
        self._q = self._matrix / np.sqrt(c2) if self._orthogonal else None
        self._sampler: Optional[EnvironmentSampler] = None

    # -- basic properties ------------------------------------------------------------
    @property
    def is_constant(self) -> bool:
        return self.image is None

    @property
    def is_rotation_only(self) -> bool:
        """True when the Mapping node preserves solid angle (map <-> world by a rotation)."""
        return self._orthogonal

    @property
    def height(self) -> int:
        return 0 if self.image is None else self.image.shape[0]

    @property
    def width(self) -> int:
        return 0 if self.image is None else self.image.shape[1]

    # -- spaces ----------------------------------------------------------------------
    def to_map(self, dirs) -> np.ndarray:
        """World directions -> unit map-space lookup vectors (Mapping node, then normalize).

        The input is normalized first because Cycles feeds the mapping the unit ray
        direction (this only matters when location is non-zero)."""
        d = safe_normalize(dirs)
        if self._identity:
            return d
        p = d @ self._matrix.T + self.location
        return safe_normalize(p)

    def to_world(self, map_dirs) -> np.ndarray:
        """Map-space directions -> world directions; only for rotation-only mappings."""
        if not self._orthogonal:
            raise ValueError("mapping with location or non-uniform scale has no inverse "
                             "on directions")
        m = safe_normalize(map_dirs)
        return m if self._identity else m @ self._q      # q is orthogonal: inverse = q.T

    # -- radiance --------------------------------------------------------------------
    def radiance(self, dirs) -> np.ndarray:
        """(..., 3) world directions -> (..., 3) float32 RGB radiance, strength included."""
        dirs = np.asarray(dirs)
        shape = dirs.shape[:-1]
        if self.image is None:
            c = (self.color * self.strength).astype(np.float32)
            return np.broadcast_to(c, shape + (3,)).copy()
        if jit.enabled:
            out = np.empty(shape + (3,), np.float32)
            environment_compiled.radiance_kernel(
                np.ascontiguousarray(dirs.reshape(-1, 3), np.float64), self._matrix,
                self.location, self._identity, self.image, np.float32(self.strength),
                out.reshape(-1, 3))
            return out
        m = self.to_map(dirs.reshape(-1, 3))
        u, v = direction_to_equirect(m)
        return (self.lookup(u, v) * np.float32(self.strength)).reshape(shape + (3,))

    def lookup(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Bilinear texture lookup at Cycles (u, v) (v = 0 at the bottom), REPEAT wrap.

        Returns float32 (n, 3), without strength: the texels are float32, and so is
        the blend (half the memory traffic of float64, for a 1e-7 relative error)."""
        img = self.image
        H, W = img.shape[:2]
        x = np.asarray(u, np.float64) * W - 0.5
        y = np.asarray(v, np.float64) * H - 0.5
        x0 = np.floor(x)
        y0 = np.floor(y)
        tx = (x - x0).astype(np.float32)[..., None]
        ty = (y - y0).astype(np.float32)[..., None]
        ix = np.mod(x0.astype(np.int64), W)
        iy = np.mod(y0.astype(np.int64), H)
        patches = self._patch_table()
        if patches is not None:
            # one gather of the cell's four texels (the same float32 values as below)
            p = patches.take(iy * W + ix, axis=0)
            c00, c01, c10, c11 = p[..., 0:3], p[..., 3:6], p[..., 6:9], p[..., 9:12]
        else:
            flat = img.reshape(-1, 3)
            nix = np.mod(ix + 1, W)
            niy = np.mod(iy + 1, H)
            r0 = (H - 1 - iy) * W          # Cycles counts rows from the bottom
            r1 = (H - 1 - niy) * W
            c00, c01, c10, c11 = (flat.take(i, axis=0) for i in (r0 + ix, r0 + nix, r1 + ix, r1 + nix))
        one = np.float32(1)
        return ((one - ty) * ((one - tx) * c00 + tx * c01)
                + ty * ((one - tx) * c10 + tx * c11))

    def _patch_table(self) -> Optional[np.ndarray]:
        """(H * W, 12) float32: row iy * W + ix (Cycles' texel, rows counted from the
        bottom) holds the texels (iy, ix), (iy, ix + 1), (iy + 1, ix), (iy + 1, ix + 1),
        wrapping in both directions; built on first use. None for maps over
        PATCH_TABLE_BYTES."""
        if self._patches is None and self.image.size * 16 <= PATCH_TABLE_BYTES:
            with self._patches_lock:        # render threads share the environment
                if self._patches is None:
                    self._patches = _patch_table(self.image)
        return self._patches

    # -- per-pixel helpers (map space) -----------------------------------------------
    def pixel_edges(self) -> tuple[np.ndarray, np.ndarray]:
        """(cos_theta_edges (H+1,) decreasing from 1 to -1, phi_edges (W+1,) decreasing from
        pi to -pi): the bounds of every pixel in map space."""
        H, W = self.height, self.width
        theta = np.pi * np.arange(H + 1) / H
        z = np.cos(theta)
        z[0], z[-1] = 1.0, -1.0
        phi = np.pi - 2 * np.pi * np.arange(W + 1) / W
        return z, phi

    def pixel_directions(self, space: str = "map") -> np.ndarray:
        """(H, W, 3) float64 direction of each pixel centre, in "map" or "world" space.

        Pixel centre = texel centre: u = (j + 0.5) / W, theta = pi (i + 0.5) / H. "world"
        needs a rotation-only mapping. Meant for downsampled maps (8k x 4k is 800 MB)."""
        H, W = self.height, self.width
        theta = np.pi * (np.arange(H) + 0.5) / H
        phi = np.pi - 2 * np.pi * (np.arange(W) + 0.5) / W
        d = equirect_to_direction(phi[None, :], np.cos(theta)[:, None])
        if space == "map":
            return d
        if space == "world":
            return self.to_world(d.reshape(-1, 3)).reshape(H, W, 3)
        raise ValueError(f"space must be 'map' or 'world', got {space!r}")

    def pixel_solid_angles(self) -> np.ndarray:
        """(H, W) float64 solid angle of each pixel (a broadcast view; the same in map and
        world space for a rotation-only mapping). Sums to 4 pi."""
        z, _ = self.pixel_edges()
        row = (z[:-1] - z[1:]) * (2 * np.pi / self.width)
        return np.broadcast_to(row[:, None], (self.height, self.width))

    def luminance_image(self) -> np.ndarray:
        """(H, W) float32 pixel luminance including strength."""
        return (luminance(self.image) * np.float32(self.strength)).astype(np.float32)

    def integral(self) -> np.ndarray:
        """(3,) float64 integral of radiance over the sphere, pixels taken as constant."""
        if self.image is None:
            return self.color * self.strength * FOUR_PI
        z, _ = self.pixel_edges()
        row = (z[:-1] - z[1:]) * (2 * np.pi / self.width)
        sums = self.image.sum(axis=1, dtype=np.float64)          # (H, 3)
        return (sums * row[:, None]).sum(axis=0) * self.strength

    def downsample(self, factor: Optional[float] = None,
                   target_width: Optional[int] = None) -> "Environment":
        """A smaller lat-long map with the same mean radiance per solid angle in every
        output pixel (area-weighted box filter with fractional coverage, so any size
        works). Mapping and strength are kept. A constant world is returned as is."""
        if self.image is None:
            return self
        H, W = self.height, self.width
        if target_width is None:
            if factor is None or factor <= 0:
                raise ValueError("give factor > 0 or target_width")
            target_width = int(round(W / factor))
        Wt = max(1, int(target_width))
        Ht = max(1, int(round(H * Wt / W)))
        img = self.image
        # along u the measure is uniform, along theta it is (1 - cos theta)
        tmp = np.empty((H, Wt, 3), np.float64)
        src_u = np.arange(W + 1) / W
        dst_u = np.arange(Wt + 1) / Wt
        chunk = max(1, (1 << 20) // max(W, 1))
        for r in range(0, H, chunk):
            tmp[r:r + chunk] = _box_reduce(img[r:r + chunk].astype(np.float64), 1,
                                           src_u, dst_u)
        src_m = 1.0 - np.cos(np.pi * np.arange(H + 1) / H)
        dst_m = 1.0 - np.cos(np.pi * np.arange(Ht + 1) / Ht)
        src_m[-1] = dst_m[-1] = 2.0
        out = _box_reduce(tmp, 0, src_m, dst_m)
        w = World(color=self.world.color, image=out.astype(np.float32),
                  strength=self.strength, rotation=self.rotation,
                  mapping_scale=self.scale, mapping_location=self.location,
                  name=self.world.name)
        return Environment(w)

    # -- sampling --------------------------------------------------------------------
    @property
    def sampler(self) -> "EnvironmentSampler":
        if self._sampler is None:
            self._sampler = EnvironmentSampler(self)
        return self._sampler

    def sample(self, u):
        return self.sampler.sample(u)

    def pdf(self, wi):
        return self.sampler.pdf(wi)


def _patch_table(image: np.ndarray) -> np.ndarray:
    """Environment._patch_table of an (H, W, 3) image (row 0 at the top)."""
    H, W = image.shape[:2]
    rows = image[::-1]                          # Cycles' order: row 0 at the bottom
    p = np.empty((H, W, 4, 3), np.float32)
    p[:, :, 0] = rows
    p[:, :-1, 1] = rows[:, 1:]
    p[:, -1, 1] = rows[:, 0]
    p[:-1, :, 2:] = p[1:, :, :2]
    p[-1, :, 2:] = p[0, :, :2]
    return p.reshape(H * W, 12)


def _box_reduce(a: np.ndarray, axis: int, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Mean of the piecewise-constant function `a` (cells bounded by increasing `src`
    along `axis`) over the cells bounded by `dst` (same range), measure-weighted."""
    a = np.moveaxis(a, axis, 0)
    widths = np.diff(src).reshape((-1,) + (1,) * (a.ndim - 1))
    cum = np.concatenate([np.zeros((1,) + a.shape[1:]), np.cumsum(a * widths, axis=0)])
    k = np.clip(np.searchsorted(src, dst, side="right") - 1, 0, len(src) - 2)
    frac = ((dst - src[k]) / (src[k + 1] - src[k])).reshape((-1,) + (1,) * (a.ndim - 1))
    # exact integral of a piecewise-constant function at each dst edge
    at = cum[k] + frac * (cum[k + 1] - cum[k])
    out = np.diff(at, axis=0) / np.diff(dst).reshape((-1,) + (1,) * (a.ndim - 1))
    return np.moveaxis(out, 0, axis)


class EnvironmentSampler:
    """Piecewise-constant importance sampling of an Environment in solid angle.

    The sphere is cut into cells of a lat-long grid (cos theta edges `z_edges`, u edges
    `u_edges` with phi = pi - 2 pi u, in the sampler's own space); a cell is chosen from a
    marginal (rows) / conditional (columns) CDF and a direction drawn uniformly in solid
    angle inside it (uniform in phi and in cos theta), so pdf = P(cell) / solid_angle(cell),
    exactly. Both CDFs are slices of one float64
    cumulative sum over all cells in row-major order.

    Rotation-only mapping: the grid is the map's own pixels (pixel blocks for maps over
    `max_cells`), in map space; samples are rotated to world and pdf() rotates back.
    Each pixel's weight is its luminance filtered by the exact pixel-mean weights of the
    bilinear reconstruction ([1, 6, 1] / 8 on each axis, wrapping in u and, like Cycles'
    REPEAT extension, in v), so every pixel where radiance can be non-zero gets weight,
    plus a floor of `floor` times the mean, so pdf > 0 everywhere.
    Other mappings (location, non-uniform scale): a world-space grid of up to
    `world_grid` rows, weighted by radiance at 4 x 4 points per cell; there the floor (at
    least 1e-2) is what guarantees pdf > 0 wherever radiance > 0.
    Constant or black worlds sample the sphere uniformly.
    """

    def __init__(self, env: Environment, max_cells: int = 4096 * 2048, floor: float = 1e-3,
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
            weights, rows, cols = self._map_weights(env, max_cells)
            H, W = env.height, env.width
            theta = np.pi * rows / H
            phi_u = cols / W
            floor_frac = floor
        else:
            weights, theta, phi_u = self._world_weights(env, world_grid)
            floor_frac = max(floor, 1e-2)
        z = np.cos(theta)
        z[0], z[-1] = 1.0, -1.0
        area = np.outer(z[:-1] - z[1:], np.diff(phi_u) * 2 * np.pi)     # (Hs, Ws)
        mass = weights * area
        total = float(mass.sum())
        if not np.isfinite(total) or total <= 0:
            return
        # floor relative to the mean radiance luminance over the sphere
        mass += floor_frac * total / FOUR_PI * area
        del area
        self.uniform = False
        self.z_edges = z                            # (Hs+1,) decreasing
        self.u_edges = phi_u                        # (Ws+1,) increasing, phi = pi - 2 pi u
        self.shape = mass.shape
        self.cdf = np.concatenate([[0.0], np.cumsum(mass.reshape(-1), dtype=np.float64)])
        self.total = float(self.cdf[-1])
        Ws = self.shape[1]
        self.row_cdf = np.ascontiguousarray(self.cdf[::Ws])     # (Hs+1,) marginal
        self._dz = z[:-1] - z[1:]                   # cell solid angle = dz[i] * dphi[j]
        self._dphi = np.diff(phi_u) * 2 * np.pi
        self._row_of_cdf = IntervalIndex(self.row_cdf)
        self._row_of_z = IntervalIndex(-z)          # increasing
        self._column_of_u = IntervalIndex(phi_u)
        # the map -> world rotation as the kernels take it (identity when there is none)
        self._rotation = np.eye(3) if self._q is None else np.ascontiguousarray(self._q)

    def cell_solid_angle(self, i, j) -> np.ndarray:
        return self._dz[i] * self._dphi[j]

    @staticmethod
    def _map_weights(env: Environment, max_cells: int):
        lum = luminance(env.image).astype(np.float32)
        np.maximum(lum, 0, out=lum)
        # pixel mean of the bilinear reconstruction: [1, 6, 1] / 8, both axes wrapping
        a = lum * np.float32(0.75)
        a += np.float32(0.125) * (np.roll(lum, 1, axis=1) + np.roll(lum, -1, axis=1))
        del lum
        b = a * np.float32(0.75)
        b += np.float32(0.125) * (np.roll(a, 1, axis=0) + np.roll(a, -1, axis=0))
        del a
        H, W = b.shape
        f = 1
        while (H // f) * (W // f) > max_cells and f < min(H, W):
            f *= 2
        rows = np.unique(np.round(np.linspace(0, H, max(1, H // f) + 1)).astype(np.int64))
        cols = np.unique(np.round(np.linspace(0, W, max(1, W // f) + 1)).astype(np.int64))
        if f > 1:
            # block-mean in solid angle: weight rows by their solid angle first
            z = np.cos(np.pi * np.arange(H + 1) / H)
            row_area = (z[:-1] - z[1:])[:, None]
            m = np.add.reduceat(np.add.reduceat(b * row_area.astype(np.float32), rows[:-1],
                                                axis=0, dtype=np.float64), cols[:-1], axis=1)
            zb = np.cos(np.pi * rows / H)
            blk_area = np.outer(zb[:-1] - zb[1:], np.diff(cols))
            b = m / blk_area
        return b.astype(np.float64), rows.astype(np.float64), cols.astype(np.float64)

    @staticmethod
    def _world_weights(env: Environment, n_rows: int):
        Hs = max(2, min(n_rows, env.height))
        Ws = 2 * Hs
        theta = np.pi * np.arange(Hs + 1) / Hs
        phi_u = np.arange(Ws + 1) / Ws
        s = (np.arange(4) + 0.5) / 4
        zc = np.cos(theta)
        z = zc[:-1, None] + (zc[1:] - zc[:-1])[:, None] * s[None, :]        # (Hs, 4)
        uu = phi_u[:-1, None] + (1.0 / Ws) * s[None, :]                     # (Ws, 4)
        phi = np.pi - 2 * np.pi * uu
        d = equirect_to_direction(phi[None, None, :, :], z[:, :, None, None])
        lum = luminance(env.radiance(d.reshape(-1, 3)).astype(np.float64))
        w = lum.reshape(Hs, 4, Ws, 4).mean(axis=(1, 3))
        return w, theta, phi_u

    # -- sampling ----------------------------------------------------------------------
    def sample(self, u) -> tuple[np.ndarray, np.ndarray]:
        """u (..., 2) in [0, 1) -> (wi (..., 3) float64 unit world directions, pdf (...))."""
        u = np.asarray(u, np.float64)
        shape = u.shape[:-1]
        u = np.clip(np.nan_to_num(u.reshape(-1, 2)), 0.0, 1.0)
        if self.uniform:
            wi = _uniform_sphere(u)
            return wi.reshape(shape + (3,)), np.full(shape, 1.0 / FOUR_PI)
        if jit.enabled:
            wi, pdf = np.empty((u.shape[0], 3)), np.empty(u.shape[0])
            environment_compiled.sample_kernel(
                np.ascontiguousarray(u), self.cdf, self.row_cdf, self.total, self.z_edges,
                self.u_edges, self._dz, self._dphi, self._rotation, self._q is not None, wi, pdf)
            return wi.reshape(shape + (3,)), pdf.reshape(shape)
        Hs, Ws = self.shape
        cdf, rc = self.cdf, self.row_cdf
        # row from the marginal
        t1 = np.minimum(u[:, 1] * self.total, np.nextafter(self.total, 0))
        i = self._row_of_cdf.locate(t1)
        r0, r1 = rc[i], rc[i + 1]
        fy = np.clip((t1 - r0) / (r1 - r0), 0.0, 1.0)
        # column from the row's conditional: same cumulative sum, restricted to the row
        t0 = np.clip(r0 + u[:, 0] * (r1 - r0), r0, np.nextafter(r1, 0))
        c = np.clip(locate_in_order(cdf, t0) - 1, i * Ws, i * Ws + Ws - 1)
        fx = np.clip((t0 - cdf[c]) / (cdf[c + 1] - cdf[c]), 0.0, 1.0)
        j = c - i * Ws
        ze, ue = self.z_edges, self.u_edges
        z = ze[i] + fy * (ze[i + 1] - ze[i])
        uu = ue[j] + fx * (ue[j + 1] - ue[j])
        d = equirect_to_direction(np.pi - 2 * np.pi * uu, z)
        pdf = (cdf[c + 1] - cdf[c]) / (self.total * self.cell_solid_angle(i, j))
        d = self.to_world(d)
        return d.reshape(shape + (3,)), pdf.reshape(shape)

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
                np.ascontiguousarray(wi.reshape(-1, 3)), self.cdf, self.total, self.z_edges,
                self.u_edges, self._dz, self._dphi, self._rotation, self._q is not None, pdf)
            return pdf.reshape(shape)
        d = self.to_own(wi.reshape(-1, 3))
        valid = frames.any3(np.abs(d) > 0)
        if self.uniform:
            return np.where(valid, 1.0 / FOUR_PI, 0.0).reshape(shape)
        Hs, Ws = self.shape
        z = np.clip(d[:, 2], -1.0, 1.0)
        # z_edges decrease: row i holds z_edges[i+1] <= z <= z_edges[i]
        i = self._row_of_z.locate(-z)
        uu = np.mod(0.5 - np.arctan2(d[:, 1], d[:, 0]) / (2 * np.pi), 1.0)
        j = self._column_of_u.locate(uu)
        c = i * Ws + j
        p = (self.cdf[c + 1] - self.cdf[c]) / (self.total * self.cell_solid_angle(i, j))
        return np.where(valid, p, 0.0).reshape(shape)
