"""The visibility pre-pass (claim 19): where the cache points go and the rays cast from them.

Cache points are the surfaces the camera sees: the hit points of rays through pixel
centres on a grid every `spacing` pixels. The grid is then refined once: every cell whose
point differs from a grid neighbour (one hits and the other doesn't, the normals disagree,
or their visibility images differ by more than REFINE_DIFFERENCE on average) gets four
more points at half the spacing, so density follows the scene (edges, contact shadows).

From each cache point, `rays` rays stratified over its hemisphere (uniform in solid angle;
a rank-1 lattice rotated per point) are traced with Embree; their escaped/blocked counts per
texel form the point's low-resolution image. The pre-pass also measures how much of the
direct light its rays saw blocked (cosine- and radiance-weighted): below DROP_SHARE the
cache can barely change a weight, and it is dropped.

The result depends on the geometry, the camera, the world (through that share only) and
the settings, and on nothing else (no render seed), so it is keyed by all of them in the
on-disk precompute cache: a second render of an unchanged shot reads it back.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import time
import warnings
from typing import Optional

import numpy as np

from . import rng
from .camera import generate_rays
from .color import luminance
from .frames import frame_from_normal
from .precompute_cache import (PrecomputeCache, PrecomputeCacheWarning, content_key,
                               environment_fingerprint)
from .visibility_cache import MAX_RES, MIN_RES, VisibilityCache, decode, encode, texel_index

FORMAT_VERSION = 1
MIN_RAYS, MAX_RAYS = 1, 16384
MIN_SPACING, MAX_SPACING = 1, 256
DROP_SHARE = 0.25            # occluded share of the direct light below which the cache goes
REFINE_DIFFERENCE = 0.1      # mean |visibility difference| of grid neighbours that refines
REFINE_RES = 4               # ... compared on images averaged down to this resolution
REFINE_NORMAL_COS = 0.9
RADIUS_SPACINGS = 1.5        # a cache point's image reaches this many grid spacings
MAX_IMAGE_BYTES = 1 << 30    # images beyond this coarsen the grid instead
_RAYS_PER_CHUNK = 1 << 20
_GOLDEN = 0.6180339887498949


@dataclasses.dataclass(frozen=True)
class CacheSettings:
    resolution: int = 16    # texels per side of each cache image (R x R over the sphere)
    rays: int = 1024        # rays per cache point
    spacing: int = 8        # pixels between cache points of the coarse grid

    def validate(self) -> "CacheSettings":
        if not MIN_RES <= self.resolution <= MAX_RES:
            raise ValueError(f"cache resolution must be in [{MIN_RES}, {MAX_RES}]")
        if not MIN_RAYS <= self.rays <= MAX_RAYS:
            raise ValueError(f"rays per cache point must be in [{MIN_RAYS}, {MAX_RAYS}]")
        if not MIN_SPACING <= self.spacing <= MAX_SPACING:
            raise ValueError(f"cache spacing must be in [{MIN_SPACING}, {MAX_SPACING}] pixels")
        return self


@dataclasses.dataclass
class _Points:
    position: np.ndarray    # (n, 3)
    normal: np.ndarray      # (n, 3) geometric, toward the camera
    radius: np.ndarray      # (n,)


def _camera_points(tracer, scene, px: np.ndarray, py: np.ndarray, spacing: float):
    """Hit points of rays through (px, py) in pixels; (hit mask, _Points of the hits)."""
    cam = scene.camera
    zero = np.zeros((px.size, 2))
    origin, d = generate_rays(cam, px, py, zero)
    hits = tracer.intersect(origin, d)
    h = np.nonzero(hits.hit)[0]
    tri = hits.prim[h]
    corners = scene.positions[tri].astype(np.float64)
    u, v = hits.u[h].astype(np.float64), hits.v[h].astype(np.float64)
    p = corners[:, 0] * (1 - u - v)[:, None] + corners[:, 1] * u[:, None] + corners[:, 2] * v[:, None]
    ng = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    ng /= np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-300)
    cos = (ng * d[h]).sum(axis=1)
    ng = np.where(cos[:, None] > 0, -ng, ng)
    # one pixel's footprint at the hit, from the neighbouring pixel's ray, stretched by
    # the slant of the surface (a grazing floor's points are far apart along it)
    o1, d1 = generate_rays(cam, px[h] + 1.0, py[h], zero[h])
    dist = np.linalg.norm(p - origin[h], axis=1)
    footprint = np.linalg.norm(o1 - origin[h], axis=1) + dist * np.linalg.norm(d1 - d[h], axis=1)
    radius = RADIUS_SPACINGS * spacing * footprint / np.maximum(np.abs(cos), 0.2)
    radius = np.maximum(radius, tracer.min_offset * 10)
    return hits.hit, _Points(p, ng, radius)


def _directions(normal: np.ndarray, first_id: int, rays: int) -> np.ndarray:
    """(n, rays, 3) stratified directions over each normal's hemisphere."""
    n = normal.shape[0]
    keys = rng.stream_keys(0x5EED, np.arange(first_id, first_id + n), 0)
    shift = rng.uniforms(keys, 0, 2)                             # per point rotation
    k = np.arange(rays)
    u1 = ((k[None, :] + shift[:, :1]) / rays) % 1.0              # z = cos(theta), uniform
    u2 = (k[None, :] * _GOLDEN + shift[:, 1:]) % 1.0
    z = np.maximum(u1, 1e-4)
    s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * u2
    t, b = frame_from_normal(normal)
    return (s * np.cos(phi))[..., None] * t[:, None] + (s * np.sin(phi))[..., None] * b[:, None] \
        + z[..., None] * normal[:, None]


def _cast(tracer, environment, pts: _Points, first_id: int, res: int, rays: int):
    """Images (n, R*R) uint8 of the points, and the light sums (blocked, total)."""
    n = pts.position.shape[0]
    X = res * res
    d = _directions(pts.normal, first_id, rays)                     # (n, K, 3)
    offset = tracer.offset_at(pts.position)
    origin = pts.position + pts.normal * offset[:, None]
    blocked = tracer.occluded(np.repeat(origin, rays, axis=0), d.reshape(-1, 3)).reshape(n, rays)
    cell = np.arange(n)[:, None] * X + texel_index(d, res)
    total = np.bincount(cell.reshape(-1), minlength=n * X).reshape(n, X)
    free = np.bincount(cell.reshape(-1), weights=(~blocked).reshape(-1).astype(np.float64),
                       minlength=n * X).reshape(n, X)
    # how much of the light (radiance x cosine) the rays found blocked
    light = luminance(environment.radiance(d)).astype(np.float64) * (d * pts.normal[:, None]).sum(-1)
    light = np.maximum(light, 0.0)
    return encode(free, total), float((light * blocked).sum()), float(light.sum())


def _cast_all(tracer, environment, pts: _Points, first_id: int, st: CacheSettings, threads: int):
    n = pts.position.shape[0]
    step = max(1, _RAYS_PER_CHUNK // st.rays)
    parts = [slice(a, min(n, a + step)) for a in range(0, n, step)]

    def job(s):
        sub = _Points(pts.position[s], pts.normal[s], pts.radius[s])
        return _cast(tracer, environment, sub, first_id + s.start, st.resolution, st.rays)

    with concurrent.futures.ThreadPoolExecutor(max(1, threads)) as pool:
        out = list(pool.map(job, parts))
    images = (np.concatenate([o[0] for o in out]) if out
              else np.zeros((0, st.resolution ** 2), np.uint8))
    return images, sum(o[1] for o in out), sum(o[2] for o in out)


def _coarse_images(images: np.ndarray, res: int):
    """(n, r*r) visibility and known mask of images averaged into r x r blocks
    (r = min(res, REFINE_RES)): single texels hold a few rays each, too noisy to compare.
    When r does not divide res, the blocks cover the first rows and columns only."""
    r = min(res, REFINE_RES)
    f = res // r
    n = images.shape[0]
    vis, known = decode(images)
    known = known.astype(np.float32).reshape(n, res, res)[:, :r * f, :r * f]
    vis = vis.reshape(n, res, res)[:, :r * f, :r * f] * known
    k = known.reshape(n, r, f, r, f).sum(axis=(2, 4)).reshape(n, -1)
    v = vis.reshape(n, r, f, r, f).sum(axis=(2, 4)).reshape(n, -1)
    return v / np.maximum(k, 1), k > 0


def _cells_to_refine(hit: np.ndarray, index: np.ndarray, normal: np.ndarray, images: np.ndarray,
                     res: int):
    """(gh, gw) cells whose point differs from a right or lower grid neighbour."""
    gh, gw = hit.shape
    change = np.zeros((gh, gw), bool)
    vis, known = _coarse_images(images, res)

    def compare(a: tuple, b: tuple):
        ha, hb = hit[a], hit[b]
        both = ha & hb
        ia, ib = index[a][both], index[b][both]
        cos = (normal[ia] * normal[ib]).sum(axis=1)
        k = known[ia] & known[ib]
        diff = (np.abs(vis[ia] - vis[ib]) * k).sum(axis=1) / np.maximum(k.sum(axis=1), 1)
        d = ha != hb
        d[both] = (cos < REFINE_NORMAL_COS) | (diff > REFINE_DIFFERENCE)
        change[a] |= d
        change[b] |= d

    if gw > 1:
        compare((slice(None), slice(0, -1)), (slice(None), slice(1, None)))
    if gh > 1:
        compare((slice(0, -1), slice(None)), (slice(1, None), slice(None)))
    return change


def _fit_spacing(width: int, height: int, spacing: int, texels: int) -> int:
    """The spacing, coarsened until the coarse grid's images fit half the image budget."""
    s = spacing
    while s < MAX_SPACING * 4 and math.ceil(width / s) * math.ceil(height / s) * texels > MAX_IMAGE_BYTES // 2:
        s *= 2
    return s


def camera_key(camera) -> list:
    return [[f.name, getattr(camera, f.name)] for f in dataclasses.fields(camera)]


def run_prepass(tracer, scene, environment, st: CacheSettings, threads: int = 1):
    """The cache (or None if it is not worth it) and a report of what was done."""
    t0 = time.perf_counter()
    cam = scene.camera
    W, H = cam.width, cam.height
    X = st.resolution ** 2
    s = _fit_spacing(W, H, st.spacing, X)
    gw, gh = math.ceil(W / s), math.ceil(H / s)
    gx, gy = np.meshgrid((np.arange(gw) + 0.5) * s, (np.arange(gh) + 0.5) * s)
    gx, gy = np.minimum(gx, W - 0.5).reshape(-1), np.minimum(gy, H - 0.5).reshape(-1)
    hit, coarse = _camera_points(tracer, scene, gx, gy, s)
    images, blocked, light = _cast_all(tracer, environment, coarse, 0, st, threads)
    index = np.full(hit.size, -1, np.int64)
    index[hit] = np.arange(int(hit.sum()))
    refined = 0
    parts, image_parts = [coarse], [images]
    if s >= 2 and coarse.position.shape[0] and 5 * coarse.position.shape[0] * X <= MAX_IMAGE_BYTES:
        cells = _cells_to_refine(hit.reshape(gh, gw), index.reshape(gh, gw), coarse.normal,
                                 images, st.resolution)
        refined = int(cells.sum())
        if refined:
            cy, cx = np.nonzero(cells)
            q = np.array([0.25, 0.75]) * s
            fx = (cx[:, None, None] * s + q[None, None, :]) + np.zeros((1, 2, 1))
            fy = (cy[:, None, None] * s + q[None, :, None]) + np.zeros((1, 1, 2))
            fx = np.minimum(fx.reshape(-1), W - 0.5)
            fy = np.minimum(fy.reshape(-1), H - 0.5)
            _, fine = _camera_points(tracer, scene, fx, fy, s / 2)
            # (the blocked share stays the coarse grid's: an even sample of the image)
            fine_images, _, _ = _cast_all(tracer, environment, fine,
                                          coarse.position.shape[0], st, threads)
            parts.append(fine)
            image_parts.append(fine_images)
    pts = _Points(*(np.concatenate([getattr(p, f) for p in parts])
                    for f in ("position", "normal", "radius")))
    count = pts.position.shape[0]
    share = blocked / light if light > 0 else 0.0
    stats = {"points": count, "coarse_points": int(hit.sum()), "refined_cells": refined,
             "spacing": s, "rays": count * st.rays, "occluded_share": share,
             "seconds": time.perf_counter() - t0}
    cache = VisibilityCache(st.resolution, pts.position, pts.normal, pts.radius,
                            np.concatenate(image_parts), stats)
    return cache


def drop_reason(cache: VisibilityCache) -> Optional[str]:
    """Why the cache would not be worth using, or None."""
    if len(cache) == 0:
        return "the camera sees no surface"
    share = cache.stats.get("occluded_share", 0.0)
    if share < DROP_SHARE:
        return (f"only {100 * share:.1f} % of the direct light at the cache points is "
                f"blocked (< {100 * DROP_SHARE:.0f} %)")
    return None


def _to_arrays(cache: VisibilityCache) -> dict:
    arrays = cache.to_arrays()
    arrays["stats"] = np.array([cache.stats[k] for k in _STAT_KEYS], np.float64)
    return arrays


def _from_arrays(arrays) -> VisibilityCache:
    stats = np.asarray(arrays["stats"], np.float64).reshape(-1)
    if stats.size != len(_STAT_KEYS) or not np.all(np.isfinite(stats)):
        raise ValueError("visibility cache stats do not fit")
    cache = VisibilityCache.from_arrays(arrays, dict(zip(_STAT_KEYS, stats.tolist())))
    for k in _STAT_KEYS[:-1]:
        cache.stats[k] = int(cache.stats[k])
    return cache


def build_visibility_cache(tracer, scene, environment, st: CacheSettings,
                           disk: PrecomputeCache, threads: int = 1):
    """(VisibilityCache or None, report). The pre-pass runs, or is read from `disk`."""
    st = st.validate()
    t0 = time.perf_counter()
    key = content_key("visibility", geometry=np.ascontiguousarray(scene.positions, np.float32),
                      camera=camera_key(scene.camera), environment=environment_fingerprint(environment),
                      resolution=st.resolution, rays=st.rays, spacing=st.spacing,
                      format=FORMAT_VERSION)
    before = len(disk.stats["calls"])
    arrays = disk.get_or_build(
        "visibility", key, lambda: _to_arrays(run_prepass(tracer, scene, environment, st, threads)))
    hit = bool(disk.stats["calls"][before]["hit"])
    try:
        cache = _from_arrays(arrays)
    except (ValueError, KeyError, TypeError) as e:
        warnings.warn(f"precompute cache: visibility entry {key[:12]} unusable ({e}); "
                      "rebuilding it", PrecomputeCacheWarning, stacklevel=2)
        cache, hit = run_prepass(tracer, scene, environment, st, threads), False
        disk.store("visibility", key, _to_arrays(cache))
    reason = drop_reason(cache)
    report = {"points": len(cache), "coarse_points": cache.stats["coarse_points"],
              "refined_cells": cache.stats["refined_cells"], "spacing_px": cache.stats["spacing"],
              "rays": cache.stats["rays"], "resolution": st.resolution,
              "rays_per_point": st.rays, "occluded_share": float(cache.stats["occluded_share"]),
              "bytes": cache.nbytes, "cache_hit": hit,
              "seconds": time.perf_counter() - t0, "dropped": reason}
    return (None if reason else cache), report


_STAT_KEYS = ("points", "coarse_points", "refined_cells", "spacing", "rays", "occluded_share")
