"""The visibility pre-pass (claim 19): where the cache points go and the rays cast from them.

Cache points are the surfaces the camera sees: the hit points of camera rays through the
centres of the spacing x spacing blocks of pixels. The grid is then refined once: every cell whose
point differs from a grid neighbour (one hits and the other doesn't, the normals disagree,
or their visibility images differ by more than REFINE_DIFFERENCE on average) gets four
more points at half the spacing, so density follows the scene (edges, contact shadows).

From each cache point, `rays` rays stratified over its hemisphere (uniform in solid angle;
a rank-1 lattice rotated per point) are traced with Embree; their escaped/blocked counts per
texel form the point's low-resolution image. First, though, a probe measures how much of
the direct light is blocked at the coarse points (PROBE_RAYS rays each, drawn by the
environment's importance sampling, weighted by radiance x cosine / pdf): below DROP_SHARE
the cache changes too few weights to pay for its queries (measured: benchmarks/README.md),
so it is dropped before any image is cast.

The result depends on the geometry, the camera, the world (through that share only) and
the settings, and on nothing else (no render seed), so it is keyed by all of them in the
on-disk precompute cache: a second render of an unchanged shot reads it back.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import math
import time
from typing import Optional

import numpy as np

from . import jit, rng, visibility_prepass_compiled
from .camera import clip_lengths, generate_rays
from .color import luminance
from .frames import frame_from_normal
from .tracing import surface_at
from .precompute_cache import PrecomputeCache, camera_key, content_key, environment_fingerprint
from .visibility_cache import VisibilityCache, decode, encode, texel_index

FORMAT_VERSION = 2
MIN_RAYS, MAX_RAYS = 1, 16384
MIN_SPACING, MAX_SPACING = 1, 256
DROP_SHARE = 0.25            # occluded share of the direct light below which the cache goes
REFINE_DIFFERENCE = 0.1      # mean |visibility difference| of grid neighbours that refines
REFINE_RES = 4               # ... compared on images averaged down to this resolution
REFINE_NORMAL_COS = 0.9
PROBE_RAYS = 64              # rays per point that measure the blocked share of the light
PROBE_POINTS = 4096          # coarse points probed at most
RADIUS_SPACINGS = 1.5        # a cache point's image reaches this many grid spacings
MAX_IMAGE_BYTES = 1 << 30    # images beyond this coarsen the grid instead
_BYTES_PER_TEXEL = 10        # uint8 codes, the float32 copy queries blend, decoding's temporaries
_RAYS_PER_CHUNK = 1 << 20
_TEXELS_PER_CHUNK = 1 << 20
_GOLDEN = 0.6180339887498949


@dataclasses.dataclass(frozen=True)
class CacheSettings:
    resolution: int = 16    # texels per side of each cache image (R x R over the sphere)
    rays: int = 512         # rays per cache point
    spacing: int = 8        # pixels between cache points of the coarse grid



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
    hits = tracer.intersect(origin, d, clip_lengths(cam, d))
    h = np.nonzero(hits.hit)[0]
    surface = surface_at(scene.positions, hits, h, d[h], origin[h])
    # a zero-area triangle has no normal to blend by: no cache point there
    ok = np.linalg.norm(surface.ng, axis=1) > 0.5
    hit = hits.hit.copy()
    hit[h[~ok]] = False
    h = h[ok]
    p, ng = surface.position[ok], surface.ng[ok]
    cos = (ng * d[h]).sum(axis=1)
    # one pixel's footprint at the hit, from the neighbouring pixel's ray, stretched by
    # the slant of the surface (a grazing floor's points are far apart along it)
    o1, d1 = generate_rays(cam, px[h] + 1.0, py[h], zero[h])
    dist = np.linalg.norm(p - origin[h], axis=1)
    footprint = np.linalg.norm(o1 - origin[h], axis=1) + dist * np.linalg.norm(d1 - d[h], axis=1)
    radius = RADIUS_SPACINGS * spacing * footprint / np.maximum(np.abs(cos), 0.2)
    radius = np.maximum(radius, tracer.min_offset * 10)
    return hit, _Points(p, ng, radius)


def _shifts(n: int, first_id: int) -> np.ndarray:
    """(n, 2) each point's rotation of the ray lattice."""
    return rng.uniforms(rng.stream_keys(0x5EED, np.arange(first_id, first_id + n), 0), 0, 2)


def _directions(normal: np.ndarray, first_id: int, rays: int) -> np.ndarray:
    """(n, rays, 3) stratified directions over each normal's hemisphere."""
    shift = _shifts(normal.shape[0], first_id)
    k = np.arange(rays)
    u1 = ((k[None, :] + shift[:, :1]) / rays) % 1.0              # z = cos(theta), uniform
    u2 = (k[None, :] * _GOLDEN + shift[:, 1:]) % 1.0
    z = np.maximum(u1, 1e-4)
    s = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2.0 * np.pi * u2
    t, b = frame_from_normal(normal)
    return (s * np.cos(phi))[..., None] * t[:, None] + (s * np.sin(phi))[..., None] * b[:, None] \
        + z[..., None] * normal[:, None]


def _cast(tracer, pts: _Points, first_id: int, res: int, rays: int) -> np.ndarray:
    """Images (n, R*R) uint8 of the points."""
    n = pts.position.shape[0]
    X = res * res
    origin = tracer.spawn_origins(pts.position, pts.normal)
    if jit.enabled:
        d = np.empty((n * rays, 3), np.float32)
        texel = np.empty(n * rays, np.int64)
        visibility_prepass_compiled.hemisphere_rays_kernel(
            np.ascontiguousarray(pts.normal, np.float64),
            *(np.ascontiguousarray(v) for v in frame_from_normal(pts.normal)),
            _shifts(n, first_id), rays, res, _GOLDEN, d, texel)
        texel = texel.reshape(n, rays)
    else:
        d = _directions(pts.normal, first_id, rays)                 # (n, K, 3)
        texel = texel_index(d, res)
    blocked = tracer.occluded(np.repeat(origin, rays, axis=0), d.reshape(-1, 3)).reshape(n, rays)
    cell = (np.arange(n)[:, None] * X + texel).reshape(-1)
    total = np.bincount(cell, minlength=n * X).reshape(n, X)
    free = np.bincount(cell, weights=(~blocked).reshape(-1).astype(np.float64),
                       minlength=n * X).reshape(n, X)
    return encode(free, total)


def _cast_all(tracer, pts: _Points, first_id: int, st: CacheSettings, threads: int) -> np.ndarray:
    n = pts.position.shape[0]
    # chunks bounded in rays and in texels (binning holds ~40 bytes per texel), and at
    # least one per thread, so that every core casts
    step = max(1, min(_RAYS_PER_CHUNK // st.rays, _TEXELS_PER_CHUNK // st.resolution ** 2,
                      -(-n // max(1, threads))))
    parts = [slice(a, min(n, a + step)) for a in range(0, n, step)]

    def job(s):
        sub = _Points(pts.position[s], pts.normal[s], pts.radius[s])
        return _cast(tracer, sub, first_id + s.start, st.resolution, st.rays)

    with concurrent.futures.ThreadPoolExecutor(max(1, threads)) as pool:
        out = list(pool.map(job, parts))
    return np.concatenate(out) if out else np.zeros((0, st.resolution ** 2), np.uint8)


def _blocked_share(tracer, environment, pts: _Points) -> tuple[float, int]:
    """Share of the direct light (radiance x cosine) that PROBE_RAYS rays per point find
    blocked, and the rays cast: the cache is only worth its cost where this is large.
    The rays follow the environment's importance sampling, so a sun is found at once."""
    n = pts.position.shape[0]
    if n == 0:
        return 0.0, 0
    # a fixed-size sample of the points keeps the probe cheap at any resolution
    pick = np.linspace(0, n - 1, min(n, PROBE_POINTS)).astype(np.int64)
    position, normal = pts.position[pick], pts.normal[pick]
    keys = rng.stream_keys(0x9B0BE, pick, 0)
    d, pdf = environment.sampler.sample(rng.uniforms(keys, 0, 2 * PROBE_RAYS).reshape(-1, PROBE_RAYS, 2))
    cos = np.maximum((d * normal[:, None]).sum(-1), 0.0)
    # luminance capped as the region weights are: an overflowing sky must not make NaNs
    lum = np.minimum(luminance(environment.radiance(d)).astype(np.float64), 1e30)
    light = np.where((pdf > 0) & (cos > 0), lum * cos / np.where(pdf > 0, pdf, 1.0), 0.0)
    up = np.nonzero(light.reshape(-1) > 0)[0]
    origin = np.repeat(tracer.spawn_origins(position, normal), PROBE_RAYS, axis=0)
    blocked = tracer.occluded(origin[up], d.reshape(-1, 3)[up])
    total = light.sum()
    share = float(light.reshape(-1)[up][blocked].sum() / total) if total > 0 else 0.0
    return share, int(up.size)


def _coarse_images(images: np.ndarray, res: int):
    """(n, r*r) visibility and known mask of images averaged into r x r blocks
    (r = min(res, REFINE_RES), block edges at floor(i * res / r)): single texels hold a
    few rays each, too noisy to compare."""
    r = min(res, REFINE_RES)
    edges = (np.arange(r) * res) // r
    n = images.shape[0]
    vis, known = decode(images)
    known = known.astype(np.float32).reshape(n, res, res)
    vis = vis.reshape(n, res, res) * known

    def blocks(a):
        return np.add.reduceat(np.add.reduceat(a, edges, axis=1), edges, axis=2).reshape(n, -1)
    k = blocks(known)
    return blocks(vis) / np.maximum(k, 1), k > 0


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


def _image_bytes(points: int, texels: int) -> int:
    return points * texels * _BYTES_PER_TEXEL


def _fit_spacing(width: int, height: int, spacing: int, texels: int) -> int:
    """The spacing, coarsened until the coarse grid's images fit half the image budget."""
    s = spacing
    while (s < MAX_SPACING * 4
           and _image_bytes(math.ceil(width / s) * math.ceil(height / s), texels) > MAX_IMAGE_BYTES // 2):
        s *= 2
    return s


def _coarse_grid(tracer, scene, st: CacheSettings):
    """(spacing, grid shape, hit mask, _Points) of the coarse grid: the camera's rays through
    the centre of every spacing x spacing block of pixels (clamped into the frame)."""
    cam = scene.camera
    W, H = cam.width, cam.height
    s = _fit_spacing(W, H, st.spacing, st.resolution ** 2)
    gw, gh = math.ceil(W / s), math.ceil(H / s)
    gx, gy = np.meshgrid((np.arange(gw) + 0.5) * s, (np.arange(gh) + 0.5) * s)
    gx, gy = np.minimum(gx, W - 0.5).reshape(-1), np.minimum(gy, H - 0.5).reshape(-1)
    hit, coarse = _camera_points(tracer, scene, gx, gy, s)
    return s, (gh, gw), hit, coarse


def probe(tracer, scene, environment, st: CacheSettings, grid=None) -> dict:
    """How much of the light the coarse grid's points see blocked (cheap; decides whether
    the cache is worth casting images for). `grid`: _coarse_grid's result, if at hand."""
    s, _, hit, coarse = grid or _coarse_grid(tracer, scene, st)
    share, rays = _blocked_share(tracer, environment, coarse)
    return {"coarse_points": int(hit.sum()), "spacing": s, "occluded_share": share,
            "probe_rays": rays}


def cast_images(tracer, scene, st: CacheSettings, threads: int = 1, grid=None) -> VisibilityCache:
    """Cache points on the coarse grid, refined once where neighbours differ, and their
    images. Depends on geometry, camera and settings only (not on the world)."""
    t0 = time.perf_counter()
    W, H = scene.camera.width, scene.camera.height
    X = st.resolution ** 2
    s, (gh, gw), hit, coarse = grid or _coarse_grid(tracer, scene, st)
    images = _cast_all(tracer, coarse, 0, st, threads)
    index = np.full(hit.size, -1, np.int64)
    index[hit] = np.arange(int(hit.sum()))
    refined = 0
    parts, image_parts = [coarse], [images]
    if s >= 2 and coarse.position.shape[0]:
        cells = _cells_to_refine(hit.reshape(gh, gw), index.reshape(gh, gw), coarse.normal,
                                 images, st.resolution)
        # each refined cell adds (up to) four points: refine only within the image budget
        if _image_bytes(coarse.position.shape[0] + 4 * int(cells.sum()), X) > MAX_IMAGE_BYTES:
            cells[:] = False
        refined = int(cells.sum())
        if refined:
            cy, cx = np.nonzero(cells)
            q = np.array([0.25, 0.75]) * s
            fx = (cx[:, None, None] * s + q[None, None, :]) + np.zeros((1, 2, 1))
            fy = (cy[:, None, None] * s + q[None, :, None]) + np.zeros((1, 1, 2))
            # sub-cells past the frame's edge clamp onto each other: keep one of each
            xy = np.unique(np.stack([np.minimum(fx.reshape(-1), W - 0.5),
                                     np.minimum(fy.reshape(-1), H - 0.5)], axis=1), axis=0)
            _, fine = _camera_points(tracer, scene, xy[:, 0], xy[:, 1], s / 2)
            parts.append(fine)
            image_parts.append(_cast_all(tracer, fine, coarse.position.shape[0], st, threads))
    pts = _Points(*(np.concatenate([getattr(p, f) for p in parts])
                    for f in ("position", "normal", "radius")))
    count = pts.position.shape[0]
    stats = {"points": count, "coarse_points": int(hit.sum()), "refined_cells": refined,
             "spacing": s, "rays": count * st.rays, "seconds": time.perf_counter() - t0}
    return VisibilityCache(st.resolution, pts.position, pts.normal, pts.radius,
                           np.concatenate(image_parts), stats)


def drop_reason(found: dict) -> Optional[str]:
    """Why the cache would not be worth its cost, from the probe's findings, or None."""
    if found["coarse_points"] == 0:
        return "the camera sees no surface"
    share = found["occluded_share"]
    if share < DROP_SHARE:
        return (f"only {100 * share:.1f} % of the direct light at the cache points is "
                f"blocked (< {100 * DROP_SHARE:.0f} %)")
    return None


def _to_arrays(cache: VisibilityCache) -> dict:
    arrays = cache.to_arrays()
    arrays["stats"] = np.array([cache.stats[k] for k in _STAT_KEYS], np.int64)
    return arrays


def _from_arrays(arrays) -> VisibilityCache:
    stats = np.asarray(arrays["stats"]).reshape(-1)
    if stats.size != len(_STAT_KEYS) or stats.dtype.kind != "i" or (stats < 0).any():
        raise ValueError("visibility cache stats do not fit")
    return VisibilityCache.from_arrays(arrays, dict(zip(_STAT_KEYS, (int(x) for x in stats))))


def _probe_key(scene, environment, st: CacheSettings) -> str:
    """What the probe's findings depend on: geometry, camera, the world (its rays follow
    the world's importance sampling) and the grid's settings."""
    return content_key("visibility_probe",
                       geometry=np.ascontiguousarray(scene.positions, np.float32),
                       camera=camera_key(scene.camera), world=environment_fingerprint(environment),
                       resolution=st.resolution, spacing=st.spacing, probe_rays=PROBE_RAYS,
                       probe_points=PROBE_POINTS, format=FORMAT_VERSION)


_PROBE_KEYS = ("coarse_points", "spacing", "occluded_share", "probe_rays")


def _probe_from_arrays(arrays) -> dict:
    found = np.asarray(arrays["found"], np.float64).reshape(-1)
    if found.size != len(_PROBE_KEYS) or not np.isfinite(found).all() or (found < 0).any():
        raise ValueError("visibility probe findings do not fit")
    return {k: (float(v) if k == "occluded_share" else int(v))
            for k, v in zip(_PROBE_KEYS, found)}


def build_visibility_cache(tracer, scene, environment, st: CacheSettings,
                           disk: PrecomputeCache, threads: int = 1):
    """(VisibilityCache or None, report). The probe's findings and the images are read
    from `disk`, or measured and cast and stored (so a warm render of a scene the probe
    drops traces nothing here). ImportError: the probe kept the cache but scipy (its
    k-d tree and sparse matrices) cannot be loaded; it is imported only then, since it
    takes 0.2-0.45 s."""
    t0 = time.perf_counter()
    # the coarse grid, traced once for the probe and the images, and only if either is built
    grid = functools.cache(lambda: _coarse_grid(tracer, scene, st))
    found = disk.get_or_build(
        "visibility_probe", _probe_key(scene, environment, st),
        lambda: {"found": np.array([probe(tracer, scene, environment, st, grid())[k]
                                    for k in _PROBE_KEYS], np.float64)},
        _probe_from_arrays)
    probe_hit = bool(disk.calls[-1]["hit"])
    reason = drop_reason(found)
    report = {"points": 0, "coarse_points": found["coarse_points"], "refined_cells": 0,
              "spacing_px": found["spacing"], "rays": found["probe_rays"],
              "probe_rays": found["probe_rays"], "resolution": st.resolution,
              "rays_per_point": st.rays, "occluded_share": float(found["occluded_share"]),
              "bytes": 0, "cache_hit": False, "probe_cache_hit": probe_hit, "dropped": reason}
    cache = None
    if reason is None:
        import scipy.sparse  # noqa: F401
        import scipy.spatial  # noqa: F401
        key = content_key("visibility", geometry=np.ascontiguousarray(scene.positions, np.float32),
                          camera=camera_key(scene.camera), resolution=st.resolution,
                          rays=st.rays, spacing=st.spacing, format=FORMAT_VERSION)
        cache = disk.get_or_build(
            "visibility", key,
            lambda: _to_arrays(cast_images(tracer, scene, st, threads, grid())), _from_arrays)
        hit = bool(disk.calls[-1]["hit"])
        report.update(points=len(cache), refined_cells=cache.stats["refined_cells"],
                      rays=found["probe_rays"] + cache.stats["rays"], bytes=cache.nbytes,
                      cache_hit=hit)
        cache.stats.update(found)
    report["seconds"] = time.perf_counter() - t0
    return cache, report


def run_prepass(tracer, scene, environment, st: CacheSettings, threads: int = 1) -> VisibilityCache:
    """The pre-pass without the disk cache: its cache, or one without points when the
    probe drops it."""
    cache, _ = build_visibility_cache(tracer, scene, environment, st,
                                      PrecomputeCache(enabled=False), threads)
    if cache is None:
        X = st.resolution ** 2
        cache = VisibilityCache(st.resolution, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                                np.zeros((0, X), np.uint8))
    return cache


_STAT_KEYS = ("points", "coarse_points", "refined_cells", "spacing", "rays")
