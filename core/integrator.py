"""The integrator: what one camera sample computes, and a whole render of a plan.

A camera sample is one jittered primary ray; at its hit point the strategy draws K
directions per technique (the light samples, which share the point's setup), shadow rays
test visibility, and delta (mirror) lobes add their reflection exactly. The passes and
tiles are core/scheduler.py's, the per-pixel accumulation core/film.py's and the random
numbers core/sample_pattern.py's, keyed by (seed, pixel, sample index), so the image is
the same for any tile size or thread count.
"""
from __future__ import annotations

import dataclasses
import threading
from typing import Callable, Optional

import numpy as np

from . import brdf, rng, strategy_choice
from .camera import generate_rays
from .film import Film
from .frames import any3, dot3, norm3, weighted_corners
from .plan import RenderPlan, plan_render
from .render_stats import RenderStats
from .sample_pattern import SampleNumbers
from .scheduler import run_passes, window_tiles
from .shading import ShadingPoints
from .strategies import DIMS_PER_TECHNIQUE, estimate
from .tracing import surface_at

# points shaded together are capped so that per-point region tables (points x triangles)
# stay near this many entries: bounded memory, and arrays that stay in cache
_REGION_TABLE_ENTRIES = 1 << 20


@dataclasses.dataclass
class RenderResult:
    rgba: np.ndarray        # (H, W, 4) float32, linear, row 0 at the top
    variance: np.ndarray    # (H, W, 3) float32, variance of each pixel's mean
    samples: np.ndarray     # (H, W) int32 samples per pixel
    albedo: np.ndarray      # (H, W, 3) float32, Denoising Albedo
    normal: np.ndarray      # (H, W, 3) float32, world-space shading normal
    stats: RenderStats


class Renderer:
    """Renders a RenderPlan (core/plan.py), as many times as asked."""

    def __init__(self, plan: RenderPlan):
        self.plan = plan
        self.scene, self.settings = plan.scene, plan.settings
        self.tracer, self.environment, self.strategy = plan.tracer, plan.environment, plan.strategy
        self.film: Optional[Film] = None
        self._chunk = (max(64, _REGION_TABLE_ENTRIES // plan.region_plan.tessellation.triangles.shape[0])
                       if plan.region_plan is not None else None)
        self.params_table = brdf.SurfaceParams.from_materials(
            self.scene.materials, np.arange(len(self.scene.materials)))
        self.has_delta = bool(np.any(brdf.has_delta_lobe(self.params_table)))
        if plan.candidates:
            self.strategy = self._pilot_choice(plan.candidates)

    def _pilot_choice(self, strategies):
        """The `auto` strategy's choice among `strategies` (core/strategy_choice.py),
        recorded in the build log."""
        region_plan = self.plan.region_plan
        candidates = [strategy_choice.Candidate(s, strategy_choice.relative_cost(
            s.name, region_plan.tessellation.triangles.shape[0], self.plan.visibility is not None))
            for s in strategies]

        def shade(strategy, pixel_ids, sample_idx):
            self.strategy = strategy
            return self.shade(pixel_ids, sample_idx)[0]
        cam = self.scene.camera
        with self.plan.log.stage("strategy_choice") as stage:
            best, stage.built = strategy_choice.choose(candidates, shade, cam.width, cam.height)
            stage.details = {c.strategy.name: {"relative_variance": c.variance,
                                               "relative_cost": c.cost} for c in candidates}
        return best.strategy

    # -- shading ---------------------------------------------------------------------

    def shade(self, pixel_ids: np.ndarray, sample_idx: np.ndarray):
        """Radiance, albedo, normal and coverage (1 = hit a surface) of one camera sample
        per entry, and the camera and shadow ray counts."""
        sc, cam = self.scene, self.scene.camera
        m = pixel_ids.shape[0]
        numbers = SampleNumbers(self.settings.sample_pattern, self.settings.seed, pixel_ids,
                                sample_idx)
        jitter = numbers.draw(None, rng.Dimensions.PIXEL, 2)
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
            ns = weighted_corners(surface.bary, sc.normals[tri].astype(np.float64))
            length = norm3(ns)[:, None]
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
                u_dir = numbers.draw(h[part], rng.Dimensions.STRATEGY, dims, k).reshape(-1, k, dims)
                origin = np.repeat(position[part], k, axis=0)
                normal_g = np.repeat(ng[part], k, axis=0)
                for wi, contrib in estimate(self.strategy, points, self.environment, u_dir):
                    seen = self._visible(origin, normal_g, wi.reshape(-1, 3), contrib.reshape(-1, 3))
                    total[part] += seen.reshape(-1, k, 3).mean(axis=1)
                    shadow_rays += int(np.count_nonzero(any3(contrib)))
                albedo[h[part]] = brdf.albedo_prepared(points.bsdf)[:, 0]
            if self.has_delta:
                wi, throughput, mask = brdf.delta_lobe(params, ns[:, None], wo[:, None])
                wi, throughput, mask = wi[:, 0], throughput[:, 0], mask[:, 0]
                contrib = np.where(mask[:, None], throughput * self.environment.radiance(wi), 0.0)
                total += self._visible(position, ng, wi, contrib)
                shadow_rays += int(np.count_nonzero(any3(contrib)))
            value[h] = total
            normal[h] = ns
        # non-finite values never reach the image (a guard; each stage already avoids them)
        value = np.where(np.isfinite(value), value, 0.0)
        return value, albedo, normal, hits.hit.astype(np.float64), m, shadow_rays

    def _visible(self, position, ng, wi, contrib):
        """contrib where the shadow ray along wi escapes to the world, else 0."""
        active = np.nonzero(any3(contrib))[0]
        if active.size == 0:
            return np.zeros_like(contrib)
        side = np.where(dot3(ng[active], wi[active]) >= 0, 1.0, -1.0)[:, None]
        origin = self.tracer.spawn_origins(position[active], ng[active] * side)
        blocked = self.tracer.occluded(origin, wi[active])
        out = np.zeros_like(contrib)
        out[active] = np.where(blocked[:, None], 0.0, contrib[active])
        return out

    # -- a whole render ------------------------------------------------------------

    def render(self, progress: Optional[Callable[[float, dict], None]] = None,
               should_stop: Optional[Callable[[], bool]] = None,
               tile_done: Optional[Callable[[int, int, int, int], None]] = None,
               region: Optional[tuple[int, int, int, int]] = None) -> RenderResult:
        """Render until the sample count, the time limit or `should_stop`.

        region (x0, y0, x1, y1; row 0 at the top) renders only that window of the frame
        (Blender's border render): the image keeps its size, with 0 samples outside it.

        progress(fraction, info) follows each pass; tile_done(x0, y0, x1, y1) each tile
        (the current image is in `self.film`). Both run on the calling thread."""
        st, cam = self.settings, self.scene.camera
        W, H = cam.width, cam.height
        window = region if region is not None else (0, 0, W, H)
        rx0, ry0, rx1, ry1 = window
        if not (0 <= rx0 < rx1 <= W and 0 <= ry0 < ry1 <= H):
            raise ValueError(f"render region {region} is not inside the {W}x{H} frame")
        film = self.film = Film(H, W, (slice(ry0, ry1), slice(rx0, rx1)),
                                st.transparent_background)
        counters = {"camera_rays": 0, "shadow_rays": 0}
        lock = threading.Lock()

        def shade_tile(tile, s0: int, count: int) -> None:
            x0, y0, x1, y1 = tile
            ys, xs = np.arange(y0, y1), np.arange(x0, x1)
            pid = (ys[:, None] * W + xs[None, :]).reshape(-1)
            pids = np.repeat(pid, count)
            sidx = np.tile(np.arange(s0, s0 + count), pid.size)
            value, albedo, normal, coverage, cams, shadows = self.shade(pids, sidx)
            shape = (y1 - y0, x1 - x0, count, 3)
            film.add(slice(y0, y1), slice(x0, x1), value.reshape(shape),
                     albedo.reshape(shape), normal.reshape(shape), coverage.reshape(shape[:3]))
            with lock:
                counters["camera_rays"] += cams
                counters["shadow_rays"] += shadows

        def pass_done(samples: int, passes: int, elapsed: float) -> None:
            if progress is None:
                return
            fraction = (samples / st.samples if st.samples
                        else min(1.0, elapsed / max(st.time_limit, 1e-9)))
            progress(fraction, {"samples": samples, "passes": passes, "elapsed": elapsed,
                                "est_relmse": film.relmse()})

        outcome = run_passes(window_tiles(window, st.tile_size), shade_tile,
                             samples=st.samples, time_limit=st.time_limit,
                             max_pass_samples=st.max_pass_samples,
                             threads=st.worker_threads(), should_stop=should_stop,
                             tile_done=tile_done, pass_done=pass_done)
        return self._result(film, outcome, counters)

    def current_rgba(self) -> np.ndarray:
        """The image so far, (H, W, 4) float32."""
        return self.film.rgba()

    def _result(self, film: Film, outcome, counters: dict) -> RenderResult:
        H, W = film.count.shape
        elapsed = outcome.seconds
        count = film.window_counts()
        total_samples = int(count.sum())
        log = self.plan.log
        rays = counters["camera_rays"] + counters["shadow_rays"]
        stats = RenderStats(
            strategy=self.strategy.name,
            resolution=(W, H),
            samples_per_pixel={"min": int(count.min()), "max": int(count.max()),
                               "mean": float(count.mean())},
            passes=outcome.passes,
            stopped_early=bool(outcome.cancelled),
            time_limit_reached=bool(outcome.time_up),
            time=dict(log.timings, render=elapsed),
            rays=dict(counters, total=rays),
            samples_per_second=total_samples / elapsed if elapsed > 0 else 0.0,
            rays_per_second=rays / elapsed if elapsed > 0 else 0.0,
            est_relmse=film.relmse(),
            mean_luminance=film.mean_luminance(),
            light_samples=self.settings.light_samples,
            build=log,
            precompute=dict(self.plan.precompute),
            warnings=list(self.scene.warnings),
            settings=self.settings.to_json())
        return RenderResult(film.rgba(), film.variance_of_mean().astype(np.float32),
                            film.count.astype(np.int32), film.albedo.astype(np.float32),
                            film.normal.astype(np.float32), stats)


def render(scene, settings, **callbacks) -> RenderResult:
    """Plan and render `scene` in one call (tests, benchmarks)."""
    return Renderer(plan_render(scene, settings, callbacks.get("should_stop"))).render(**callbacks)
