"""The integrator: camera samples over tiles and passes, shaded by a sampling strategy.

Each pass adds a few samples to every pixel; inside a pass, tiles are shaded in parallel
threads (NumPy and Embree release the GIL in their heavy calls). A camera sample is one
jittered primary ray; at its hit point the strategy draws K directions per technique
(the light samples, which share the point's setup), shadow rays test visibility, and
delta (mirror) lobes add their reflection exactly.
Per-pixel means and variances are kept with Chan's parallel update, so the image, its
noise estimate and the sample counts come out together.

Random numbers are keyed by (seed, pixel, sample index), so the image is the same for any
tile size or thread count.
"""
from __future__ import annotations

import concurrent.futures
import dataclasses
import os
import threading
import time
from typing import Callable, Optional

import numpy as np

from . import brdf, rng, sobol
from .camera import generate_rays
from .cancel import check as check_cancel
from .color import luminance
from .environment import Environment
from .precompute_cache import PrecomputeCache
from .region_plan import build_region_plan
from .scene import Scene
from .shading import ShadingPoints
from .strategies import DIMS_PER_TECHNIQUE, STRATEGIES, estimate, make_strategy
from .tessellation import MAX_REGIONS
from .tracing import Tracer, surface_at
from .visibility_cache import TriangleVisibility
from .visibility_prepass import CacheSettings, build_visibility_cache

MIN_MAP_RES, MAX_MAP_RES = 2, 256
SAMPLE_PATTERNS = ("sobol", "random")
# points shaded together are capped so that per-point region tables (points x triangles)
# stay near this many entries: bounded memory, and arrays that stay in cache
_REGION_TABLE_ENTRIES = 1 << 20
# how often a render checks its caller's stop request (a cancel is seen this fast)
POLL_SECONDS = 0.05


@dataclasses.dataclass
class RenderSettings:
    samples: int = 16              # per pixel; 0 = until the time limit
    time_limit: float = 0.0        # seconds of rendering (build excluded); 0 = none
    strategy: str = "regions"
    seed: int = 0
    sample_pattern: str = "sobol"  # camera samples: "sobol" (stratified) or "random"
    tile_size: int = 64
    threads: int = 0               # 0 = one per core
    mis_heuristic: str = "balance"  # or "power" (benchmarks/light_samples.py measures both)
    defensive_share: float = 0.1   # BSDF share in product samplers
    pixel_map_width: int = 32      # cells across the `pixel` strategy's grid
    max_pass_samples: int = 8      # samples per pixel added by one pass at most
    light_samples: int = 2         # directions per technique per camera sample (share its setup)
    regions: int = 256             # M spherical triangles of the region sampler
    map_res: int = 64              # convolution map rows (columns are twice that)
    horizon_split: bool = True     # clip triangles cut by the horizon (claim 12)
    precompute_cache: bool = True  # read/write tessellations and maps on disk
    cache_dir: Optional[str] = None  # None: $TESSERA_CACHE_DIR or the user cache folder
    visibility_cache: bool = True  # shadows in the region weights (claims 17-19)
    cache_res: int = CacheSettings.resolution    # texels per side of each visibility image
    cache_rays: int = CacheSettings.rays         # rays cast from each visibility cache point
    cache_spacing: int = CacheSettings.spacing   # pixels between cache points (coarse grid)
    # Blender's Film > Transparent: camera rays that see the world give alpha 0 and no
    # colour (premultiplied, as Cycles), so the frame composites over a background
    transparent_background: bool = False

    def validate(self) -> "RenderSettings":
        if self.sample_pattern not in SAMPLE_PATTERNS:
            raise ValueError(f"unknown sample pattern {self.sample_pattern!r}; choose one of "
                             f"{', '.join(SAMPLE_PATTERNS)}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r}; choose one of {', '.join(STRATEGIES)}")
        if self.samples < 0 or self.time_limit < 0:
            raise ValueError("samples and time limit must not be negative")
        if self.samples == 0 and self.time_limit <= 0:
            raise ValueError("give a sample count, a time limit, or both")
        if self.tile_size < 1:
            raise ValueError("tile size must be at least 1")
        if self.mis_heuristic not in ("power", "balance"):
            raise ValueError("MIS heuristic must be 'power' or 'balance'")
        if not 0.0 < self.defensive_share <= 1.0:
            raise ValueError("defensive share must be in (0, 1]")
        if self.light_samples < 1:
            raise ValueError("light samples must be at least 1")
        if not 1 <= self.regions <= MAX_REGIONS:
            raise ValueError(f"regions must be in [1, {MAX_REGIONS}]")
        if not MIN_MAP_RES <= self.map_res <= MAX_MAP_RES:
            raise ValueError(f"map resolution must be in [{MIN_MAP_RES}, {MAX_MAP_RES}]")
        self.visibility_settings().validate()
        return self

    def worker_threads(self) -> int:
        return self.threads or os.cpu_count() or 1

    def visibility_settings(self) -> CacheSettings:
        return CacheSettings(int(self.cache_res), int(self.cache_rays), int(self.cache_spacing))


@dataclasses.dataclass
class RenderResult:
    rgba: np.ndarray        # (H, W, 4) float32, linear, row 0 at the top
    variance: np.ndarray    # (H, W, 3) float32, variance of each pixel's mean
    samples: np.ndarray     # (H, W) int32 samples per pixel
    albedo: np.ndarray      # (H, W, 3) float32, Denoising Albedo
    normal: np.ndarray      # (H, W, 3) float32, world-space shading normal
    stats: dict


class _Accumulator:
    """Per-pixel running mean / M2 (Chan et al.) plus the auxiliary passes."""

    def __init__(self, h: int, w: int):
        self.count = np.zeros((h, w), np.int64)
        self.mean = np.zeros((h, w, 3))
        self.m2 = np.zeros((h, w, 3))
        self.albedo = np.zeros((h, w, 3))
        self.normal = np.zeros((h, w, 3))
        self.coverage = np.zeros((h, w))     # share of camera samples that hit a surface

    def add(self, ys: slice, xs: slice, values: np.ndarray, albedo: np.ndarray,
            normal: np.ndarray, coverage: np.ndarray):
        """values, albedo, normal: (th, tw, m, 3) new samples of this tile; coverage (th, tw, m)."""
        m = values.shape[2]
        b_mean = values.mean(axis=2)
        b_m2 = ((values - b_mean[:, :, None, :]) ** 2).sum(axis=2)
        n_a = self.count[ys, xs][..., None].astype(np.float64)
        n = n_a + m
        delta = b_mean - self.mean[ys, xs]
        self.mean[ys, xs] += delta * (m / n)
        self.m2[ys, xs] += b_m2 + delta ** 2 * (n_a * m / n)
        self.albedo[ys, xs] += (albedo.sum(axis=2) - m * self.albedo[ys, xs]) / n
        self.normal[ys, xs] += (normal.sum(axis=2) - m * self.normal[ys, xs]) / n
        self.coverage[ys, xs] += (coverage.sum(axis=2) - m * self.coverage[ys, xs]) / n[..., 0]
        self.count[ys, xs] += m

    def variance_of_mean(self) -> np.ndarray:
        c = self.count[..., None].astype(np.float64)
        return np.where(c > 1, self.m2 / np.maximum(c - 1, 1) / np.maximum(c, 1), 0.0)


def relmse_estimate(mean: np.ndarray, variance_of_mean: np.ndarray) -> float:
    """Expected relMSE of the image from its own variance (the metric benchmarks report)."""
    return float(np.mean(variance_of_mean / (mean ** 2 + 1e-2)))


class Renderer:
    """Everything built once for a scene: BVH, environment, strategy. Render many times.

    `should_stop` is asked between the build stages and inside the long ones (the
    convolution maps); a yes raises RenderCancelled."""

    def __init__(self, scene: Scene, settings: RenderSettings,
                 should_stop: Optional[Callable[[], bool]] = None):
        self.scene, self.settings = scene, settings.validate()
        self._should_stop = should_stop
        self.timings: dict[str, float] = {}
        self.precompute: dict = {}
        self.built: list[str] = []
        self.skipped: list[str] = []
        t = time.perf_counter()
        self.tracer = Tracer(scene.positions, scene.extent())
        self._stage("bvh", t, f"Embree BVH over {scene.triangle_count} triangles",
                    "no triangles: every camera ray sees the world" if scene.triangle_count == 0 else None)
        t = time.perf_counter()
        self.environment = Environment(scene.world)
        self.env_sampler = self.environment.sampler
        self._stage("environment", t, "environment lookup and importance sampling tables"
                    if not scene.world.is_constant else None,
                    "constant world: uniform sphere sampling" if scene.world.is_constant else None)
        strategy_name = self._choose_strategy()
        plan = self._region_plan() if strategy_name == "regions" else None
        self._check_cancel()
        visibility = self._visibility(plan) if plan is not None else None
        self._check_cancel()
        t = time.perf_counter()
        self.strategy = make_strategy(strategy_name, self.environment, self.env_sampler, settings,
                                      region_plan=plan, visibility=visibility)
        self._stage("strategy", t, f"strategy {self.strategy.name}: "
                    + ", ".join(getattr(x, "name", type(x).__name__) for x in self.strategy.techniques))
        self._chunk = (max(64, _REGION_TABLE_ENTRIES // plan.tessellation.triangles.shape[0])
                       if plan is not None else None)
        self.params_table = brdf.SurfaceParams.from_materials(
            scene.materials, np.arange(len(scene.materials)))
        self.has_delta = bool(np.any(brdf.has_delta_lobe(self.params_table)))

    def _choose_strategy(self) -> str:
        """The settings' strategy, unless the scene makes its precomputation pointless."""
        name = self.settings.strategy
        if name == "regions" and self.environment.is_constant:
            self.skipped.append("regions: a constant world makes the product BRDF-shaped; "
                                "BSDF sampling used")
            return "brdf"
        if name == "regions" and self.scene.triangle_count == 0:
            self.skipped.append("regions: no surfaces to shade")
            return "env"
        return name

    def _region_plan(self):
        st = self.settings
        cache = PrecomputeCache(st.cache_dir, enabled=st.precompute_cache)
        plan, report = build_region_plan(self.environment, self.scene.materials,
                                         self.scene.material_ids, st.regions, st.map_res, cache,
                                         should_stop=self._should_stop)
        self.timings.update(report["timings"])
        self.built.extend(report["built"])
        self.skipped.extend(report.get("skipped", []))
        self.precompute = {"cache": report["cache"], "bytes": plan.nbytes,
                           "cache_dir": str(cache.directory) if st.precompute_cache else None}
        return plan

    def _visibility(self, plan) -> Optional[TriangleVisibility]:
        """The visibility cache's per-triangle factors, or None (off, or not worth it)."""
        st = self.settings
        if not st.visibility_cache:
            self.skipped.append("visibility cache: turned off")
            return None
        if plan.diffuse is None and not plan.glossy:
            self.skipped.append("visibility cache: no lobe uses the region weights")
            return None
        t0 = time.perf_counter()
        disk = PrecomputeCache(st.cache_dir, enabled=st.precompute_cache)
        cache, report = build_visibility_cache(self.tracer, self.scene, self.environment,
                                               st.visibility_settings(), disk,
                                               threads=st.worker_threads())
        self.precompute["visibility"] = report
        if cache is None:
            self.timings["visibility_cache"] = time.perf_counter() - t0
            self.skipped.append(f"visibility cache: dropped, {report['dropped']}")
            return None
        factors = TriangleVisibility(cache, plan.tessellation.triangles)
        # what the queries hold: images, their float32 copy or per-triangle table, overlap
        report["bytes"] = factors.nbytes
        self.timings["visibility_cache"] = report["seconds"] = time.perf_counter() - t0
        self.built.append(
            f"visibility cache: {report['points']} points ({report['refined_cells']} cells refined), "
            f"{report['rays_per_point']} rays each, {st.cache_res}x{st.cache_res} images, "
            f"{100 * report['occluded_share']:.0f} % of the light blocked"
            + (" (read from the precompute cache)" if report["cache_hit"] else ""))
        return factors

    def _stage(self, name: str, t0: float, built: Optional[str], skipped: Optional[str] = None):
        self.timings[name] = time.perf_counter() - t0
        if built:
            self.built.append(built)
        if skipped:
            self.skipped.append(skipped)
        self._check_cancel()

    def _check_cancel(self) -> None:
        check_cancel(self._should_stop)

    # -- shading ---------------------------------------------------------------------

    def shade(self, pixel_ids: np.ndarray, sample_idx: np.ndarray):
        """Radiance, albedo, normal and coverage (1 = hit a surface) of one camera sample
        per entry, and the camera and shadow ray counts."""
        sc, cam = self.scene, self.scene.camera
        m = pixel_ids.shape[0]
        draw = self._sampler(pixel_ids, sample_idx)
        jitter = draw(None, rng.Dimensions.PIXEL, 2)
        origins, dirs = generate_rays(cam, (pixel_ids % cam.width).astype(np.float64),
                                      (pixel_ids // cam.width).astype(np.float64), jitter)
        hits = self.tracer.intersect(origins, dirs)
        value = np.zeros((m, 3))
        albedo = np.zeros((m, 3))
        normal = np.zeros((m, 3))
        miss = ~hits.hit
        if not self.settings.transparent_background:
            value[miss] = self.environment.radiance(dirs[miss])
        shadow_rays = 0
        h = np.nonzero(hits.hit)[0]
        if h.size:
            tri = hits.prim[h]
            surface = surface_at(sc.positions, hits, h, dirs[h])
            position, ng = surface.position, surface.ng
            ns = (surface.bary[:, :, None] * sc.normals[tri].astype(np.float64)).sum(axis=1)
            length = np.linalg.norm(ns, axis=1, keepdims=True)
            # corner normals that cancel leave no shading normal: use the geometric one;
            # a back face is shaded as its front, both normals turned toward the ray
            ns = np.where(length > 1e-12, ns / np.maximum(length, 1e-300) * surface.flip, ng)
            wo = -dirs[h]
            params = self.params_table.take(sc.material_ids[tri]).expand()
            total = np.zeros((h.size, 3))
            k = self.settings.light_samples
            dims = DIMS_PER_TECHNIQUE * len(self.strategy.techniques)
            chunk = self._chunk or h.size
            for a in range(0, h.size, chunk):
                part = slice(a, min(h.size, a + chunk))
                points = ShadingPoints(position[part], ng[part], ns[part], wo[part],
                                       params.take(part), h[part])
                u_dir = draw(h[part], rng.Dimensions.STRATEGY, dims, k).reshape(-1, k, dims)
                origin = np.repeat(position[part], k, axis=0)
                normal_g = np.repeat(ng[part], k, axis=0)
                for wi, contrib in estimate(self.strategy, points, self.environment, u_dir):
                    seen = self._visible(origin, normal_g, wi.reshape(-1, 3), contrib.reshape(-1, 3))
                    total[part] += seen.reshape(-1, k, 3).mean(axis=1)
                    shadow_rays += int(np.count_nonzero(contrib.any(axis=-1)))
                albedo[h[part]] = brdf.albedo_prepared(points.bsdf)[:, 0]
            if self.has_delta:
                wi, throughput, mask = brdf.delta_lobe(params, ns[:, None], wo[:, None])
                wi, throughput, mask = wi[:, 0], throughput[:, 0], mask[:, 0]
                contrib = np.where(mask[:, None], throughput * self.environment.radiance(wi), 0.0)
                total += self._visible(position, ng, wi, contrib)
                shadow_rays += int(np.count_nonzero(contrib.any(axis=1)))
            value[h] = total
            normal[h] = ns
        # non-finite values never reach the image (a guard; each stage already avoids them)
        value = np.where(np.isfinite(value), value, 0.0)
        return value, albedo, normal, hits.hit.astype(np.float64), m, shadow_rays

    def _sampler(self, pixel_ids: np.ndarray, sample_idx: np.ndarray):
        """draw(entries or None, first_dim, count, per_sample=1): the samples' numbers in
        those dimensions, (n, count), or (n, per_sample, count) for a camera sample's
        per_sample light samples."""
        seed = self.settings.seed
        if self.settings.sample_pattern == "sobol":
            keys = sobol.pixel_keys(seed, pixel_ids)

            def draw(entries, first_dim, count, per_sample=1):
                k, s = (keys, sample_idx) if entries is None else (keys[entries], sample_idx[entries])
                if per_sample == 1:
                    return sobol.pattern(k, s, first_dim, count)
                # light sample j of camera sample s is point s * K + j of the pixel's
                # sequence: all K x N directions of a pixel are one stratified set
                points = (np.asarray(s, np.uint64)[:, None] * np.uint64(per_sample)
                          + np.arange(per_sample, dtype=np.uint64))
                return sobol.pattern(k, points, first_dim, count)
        else:
            keys = rng.stream_keys(seed, pixel_ids, sample_idx)

            def draw(entries, first_dim, count, per_sample=1):
                u = rng.uniforms(keys if entries is None else keys[entries], first_dim,
                                 count * per_sample)
                return u if per_sample == 1 else u.reshape(-1, per_sample, count)
        return draw

    def _visible(self, position, ng, wi, contrib):
        """contrib where the shadow ray along wi escapes to the world, else 0."""
        active = np.nonzero(contrib.any(axis=1))[0]
        if active.size == 0:
            return np.zeros_like(contrib)
        side = np.where((ng[active] * wi[active]).sum(axis=1) >= 0, 1.0, -1.0)[:, None]
        origin = self.tracer.spawn_origins(position[active], ng[active] * side)
        blocked = self.tracer.occluded(origin, wi[active])
        out = np.zeros_like(contrib)
        out[active] = np.where(blocked[:, None], 0.0, contrib[active])
        return out

    # -- passes and tiles ----------------------------------------------------------

    def render(self, progress: Optional[Callable[[float, dict], None]] = None,
               should_stop: Optional[Callable[[], bool]] = None,
               tile_done: Optional[Callable[[int, int, int, int], None]] = None,
               region: Optional[tuple[int, int, int, int]] = None) -> RenderResult:
        """Render until the sample count, the time limit or `should_stop`.

        region (x0, y0, x1, y1; row 0 at the top) renders only that window of the frame
        (Blender's border render): the image keeps its size, with 0 samples outside it.

        progress(fraction, info) follows each pass; tile_done(x0, y0, x1, y1) each tile
        (the current image is in `self.acc`). Both run on the calling thread."""
        st, cam = self.settings, self.scene.camera
        W, H = cam.width, cam.height
        acc = _Accumulator(H, W)
        self.acc = acc
        ts = st.tile_size
        rx0, ry0, rx1, ry1 = region if region is not None else (0, 0, W, H)
        if not (0 <= rx0 < rx1 <= W and 0 <= ry0 < ry1 <= H):
            raise ValueError(f"render region {region} is not inside the {W}x{H} frame")
        self._window = (slice(ry0, ry1), slice(rx0, rx1))
        tiles = [(x, y, min(x + ts, rx1), min(y + ts, ry1))
                 for y in range(ry0, ry1, ts) for x in range(rx0, rx1, ts)]
        threads = st.worker_threads()
        t_start = time.perf_counter()
        deadline = t_start + st.time_limit if st.time_limit > 0 else None
        target = st.samples if st.samples > 0 else None
        counters = {"camera_rays": 0, "shadow_rays": 0}
        lock = threading.Lock()
        stop = threading.Event()          # no more tiles: cancelled, time up or an error
        cancelled = threading.Event()     # the caller's should_stop said so

        def asked_to_stop() -> bool:
            if should_stop is not None and should_stop():
                cancelled.set()
            return cancelled.is_set()
        done_samples = 0
        passes = 0

        def run_tile(tile, s0: int, count: int):
            # the first pass always completes (a time limit never yields a black frame);
            # a user's cancel (`stop`, set by the calling thread) stops at once
            late = deadline is not None and s0 > 0 and time.perf_counter() >= deadline
            if stop.is_set() or late:
                stop.set()
                return False
            x0, y0, x1, y1 = tile
            ys, xs = np.arange(y0, y1), np.arange(x0, x1)
            pid = (ys[:, None] * W + xs[None, :]).reshape(-1)
            pids = np.repeat(pid, count)
            sidx = np.tile(np.arange(s0, s0 + count), pid.size)
            value, albedo, normal, coverage, cams, shadows = self.shade(pids, sidx)
            shape = (y1 - y0, x1 - x0, count, 3)
            acc.add(slice(y0, y1), slice(x0, x1), value.reshape(shape),
                    albedo.reshape(shape), normal.reshape(shape), coverage.reshape(shape[:3]))
            with lock:
                counters["camera_rays"] += cams
                counters["shadow_rays"] += shadows
            return True

        pool = concurrent.futures.ThreadPoolExecutor(max_workers=threads) if threads > 1 else None
        try:
            while not stop.is_set():
                remaining = (target - done_samples) if target is not None else st.max_pass_samples
                if remaining <= 0:
                    break
                # short first passes give a quick full-frame preview; later ones amortise overhead
                count = int(min(remaining, st.max_pass_samples, max(1, 2 ** max(passes - 1, 0))))
                finished = self._run_pass(pool, tiles, lambda t: run_tile(t, done_samples, count),
                                          tile_done, asked_to_stop, stop)
                if any(finished):
                    passes += 1
                if not all(finished):
                    break
                done_samples += count
                if progress is not None:
                    frac = done_samples / target if target else \
                        min(1.0, (time.perf_counter() - t_start) / max(st.time_limit, 1e-9))
                    progress(frac, {"samples": done_samples, "passes": passes,
                                    "elapsed": time.perf_counter() - t_start,
                                    "est_relmse": self._relmse()})
        except BaseException:
            stop.set()          # queued tiles return at once (Ctrl-C, an error in a tile)
            raise
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        elapsed = time.perf_counter() - t_start
        return self._result(acc, elapsed, counters, passes, cancelled.is_set(),
                            time_up=stop.is_set() and not cancelled.is_set())

    def current_rgba(self) -> np.ndarray:
        """The image so far, (H, W, 4) float32 (alpha 1 unless the background is transparent)."""
        acc = self.acc
        rgba = np.empty(acc.mean.shape[:2] + (4,), np.float32)
        rgba[..., :3] = acc.mean
        rgba[..., 3] = acc.coverage if self.settings.transparent_background else 1.0
        return rgba

    @staticmethod
    def _run_pass(pool, tiles, run_tile, tile_done, should_stop, stop) -> list[bool]:
        """Shade every tile once; True for each tile that finished.

        Callbacks run on the calling thread (Blender allows its render-result calls only
        there): `tile_done` as each tile finishes, `should_stop` at least every
        POLL_SECONDS, which then stops the tiles not yet started."""
        def cancelled() -> bool:
            if should_stop is not None and not stop.is_set() and should_stop():
                stop.set()
            return stop.is_set()

        if pool is None:
            finished = []
            for tile in tiles:
                ok = not cancelled() and run_tile(tile)
                finished.append(ok)
                if ok and tile_done is not None:
                    tile_done(*tile)
            return finished
        futures = {pool.submit(run_tile, tile): i for i, tile in enumerate(tiles)}
        finished = [False] * len(tiles)
        pending = set(futures)
        while pending:
            done, pending = concurrent.futures.wait(pending, timeout=POLL_SECONDS,
                                                    return_when=concurrent.futures.FIRST_COMPLETED)
            for f in done:
                i = futures[f]
                finished[i] = f.result()       # re-raises a tile's error here
                if finished[i] and tile_done is not None:
                    tile_done(*tiles[i])
            cancelled()
        return finished

    def _relmse(self) -> float:
        """The estimated relMSE of the rendered window."""
        acc, window = self.acc, self._window
        return relmse_estimate(acc.mean[window], acc.variance_of_mean()[window])

    def _result(self, acc: _Accumulator, elapsed: float, counters: dict, passes: int,
                stopped: bool, time_up: bool):
        H, W = acc.count.shape
        var = acc.variance_of_mean()
        rgba = self.current_rgba()
        count = acc.count[self._window]
        total_samples = int(count.sum())
        timings = dict(self.timings)
        timings["render"] = elapsed
        stats = {
            "strategy": self.strategy.name,
            "resolution": [W, H],
            "samples_per_pixel": {"min": int(count.min()), "max": int(count.max()),
                                  "mean": float(count.mean())},
            "passes": passes,
            "stopped_early": bool(stopped),      # by the caller (Esc)
            "time_limit_reached": bool(time_up),
            "time": timings,
            "rays": dict(counters, total=counters["camera_rays"] + counters["shadow_rays"]),
            "samples_per_second": total_samples / elapsed if elapsed > 0 else 0.0,
            "rays_per_second": (counters["camera_rays"] + counters["shadow_rays"]) / elapsed
            if elapsed > 0 else 0.0,
            "est_relmse": self._relmse(),
            "mean_luminance": float(luminance(acc.mean[self._window]).mean()),
            "precompute": dict(self.precompute),
            "light_samples": self.settings.light_samples,
            "built": list(self.built),
            "skipped": list(self.skipped),
            "warnings": list(self.scene.warnings),
        }
        return RenderResult(rgba, var.astype(np.float32), acc.count.astype(np.int32),
                            acc.albedo.astype(np.float32), acc.normal.astype(np.float32), stats)


def render(scene: Scene, settings: RenderSettings, **callbacks) -> RenderResult:
    return Renderer(scene, settings, callbacks.get("should_stop")).render(**callbacks)
