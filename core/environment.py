"""The environment: radiance of a `World` as Cycles' Environment Texture node sees it (its
importance sampler is core/environment_sampler.py).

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

import functools
import hashlib
import threading
from typing import Optional

import numpy as np

from . import environment_compiled, fine_bands, jit
from .color import luminance
from .environment_sampler import EnvironmentSampler
from .equirect import FOUR_PI, direction_to_equirect, equirect_to_direction, safe_normalize
from .scene import World
# the bilinear lookup gathers each cell's 2 x 2 texels as one row of a patch table
# (48 bytes per texel: 25 MB for a 1k map, 100 MB for 2k, 400 MB for 4k, 1.6 GB for 8k);
# maps whose table would pass this size gather their four texels one by one
PATCH_TABLE_BYTES = 256 << 20


class Environment:
    """Radiance of a World as a function of world-space direction, Cycles-exact."""

    def __init__(self, world: World, bands=()):
        """`bands`: scene.FineBand rows read in place of the map's where they lie (the
        camera's view of a baked world; core/fine_bands.py)."""
        self.world = world
        self.bands = tuple(bands) if world.image is not None else ()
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
    @functools.cached_property
    def pixels_digest(self) -> Optional[str]:
        """sha256 of the image's shape and float32 pixels (None without an image), for the
        precompute cache's keys: computed once, though several entries are keyed by it."""
        if self.image is None:
            return None
        h = hashlib.sha256(str(self.image.shape).encode())
        h.update(memoryview(np.ascontiguousarray(self.image)).cast("B"))
        return h.hexdigest()

    @property
    def is_constant(self) -> bool:
        return self.image is None

    @property
    def mapping(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """(matrix (3, 3), location (3,), identity) of the Mapping node as to_map applies
        it, for compiled loops that map directions themselves."""
        return self._matrix, self.location, self._identity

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
        flat = dirs.reshape(-1, 3)
        if jit.enabled:
            out = np.empty((flat.shape[0], 3), np.float32)
            environment_compiled.radiance_kernel(
                np.ascontiguousarray(flat, np.float64), self._matrix, self.location,
                self._identity, self.image, np.float32(self.strength), out)
            if not self.bands:
                return out.reshape(shape + (3,))
            u, v = direction_to_equirect(self.to_map(flat))
        else:
            u, v = direction_to_equirect(self.to_map(flat))
            out = self.lookup(u, v) * np.float32(self.strength)
        fine_bands.overlay(self.bands, u, v, out, self.strength)
        return out.reshape(shape + (3,))

    def sample_and_radiance(self, sampler, u):
        """sampler.sample(u) and the radiance along the draws: (wi, pdf, radiance). One
        compiled pass when `sampler` is this map's own and works in its map space."""
        if self._fuses(sampler):
            return sampler.sample_with_lookup(u, self.image, self.strength)
        wi, pdf = sampler.sample(u)
        return wi, pdf, self.radiance(wi)

    def _fuses(self, sampler) -> bool:
        """Whether `sampler`'s draws and densities can share this map's lookups."""
        return (jit.enabled and sampler is self._sampler and self.image is not None
                and not self.bands and sampler.in_map_space and not sampler.uniform)

    def radiance_and_pdf(self, dirs, sampler) -> tuple[np.ndarray, np.ndarray]:
        """(radiance(dirs), sampler.pdf(dirs)): another technique's directions need both
        for their MIS weight. One compiled pass when `sampler` is this map's own and
        works in its map space; else the two calls."""
        dirs = np.asarray(dirs)
        if not self._fuses(sampler):
            return self.radiance(dirs), sampler.pdf(dirs)
        shape = dirs.shape[:-1]
        flat = np.ascontiguousarray(dirs.reshape(-1, 3), np.float64)
        out, pdf = np.empty((flat.shape[0], 3), np.float32), np.empty(flat.shape[0])
        environment_compiled.radiance_pdf_kernel(
            flat, self._matrix, self._identity, self.image, np.float32(self.strength),
            sampler.nodes, sampler.z_edges, sampler.norm, out, pdf)
        return out.reshape(shape + (3,)), pdf.reshape(shape)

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
