"""The integrator: a whole render of a plan.

Camera samples are shaded by core/camera_samples.py, over the passes and tiles of
core/scheduler.py, into core/film.py's per-pixel accumulation. Each sample's random
numbers are keyed by (seed, pixel, sample index), so the image is the same for any tile
size or thread count.
"""
from __future__ import annotations

import dataclasses
import threading
from typing import Callable, Optional

import numpy as np

from . import heap
from .adaptive_sampling import AdaptiveSampling
from .camera_samples import CameraSampleShader
from .film import Film
from .irradiance import takes_control
from .render_passes import SHADED, requested
from .plan import RenderPlan, plan_render
from .render_stats import RenderStats
from .scheduler import run_passes, window_tiles


@dataclasses.dataclass
class RenderResult:
    rgba: np.ndarray        # (H, W, 4) float32, linear, row 0 at the top
    variance: np.ndarray    # (H, W, 3) float32, variance of each pixel's mean
    samples: np.ndarray     # (H, W) int32 samples per pixel
    albedo: np.ndarray      # (H, W, 3) float32, Denoising Albedo
    normal: np.ndarray      # (H, W, 3) float32, world-space shading normal
    stats: RenderStats
    # the render passes asked for, by Blender's names (core/render_passes.py)
    passes: dict = dataclasses.field(default_factory=dict)


class Renderer:
    """Renders a RenderPlan (core/plan.py), as many times as asked."""

    def __init__(self, plan: RenderPlan):
        self.plan = plan
        self.scene, self.settings = plan.scene, plan.settings
        self.tracer, self.environment, self.strategy = plan.tracer, plan.environment, plan.strategy
        self.film: Optional[Film] = None
        # the last render's pixels that took the irradiance control variate (H, W)
        self.controlled: Optional[np.ndarray] = None
        self.shader = CameraSampleShader(plan.scene, plan.settings, plan.tracer,
                                         plan.environment, plan.strategy, plan.region_plan,
                                         plan.irradiance)
        self.shade = self.shader.shade
        self.params_table = self.shader.params_table

    # -- a whole render ------------------------------------------------------------

    def render(self, progress: Optional[Callable[[float, dict], None]] = None,
               should_stop: Optional[Callable[[], bool]] = None,
               tile_done: Optional[Callable[[int, int, int, int], None]] = None,
               region: Optional[tuple[int, int, int, int]] = None,
               passes=()) -> RenderResult:
        """Render until the sample count, the time limit or `should_stop`.

        region (x0, y0, x1, y1; row 0 at the top) renders only that window of the frame
        (Blender's border render): the image keeps its size, with 0 samples outside it.

        progress(fraction, info) follows each pass; tile_done(x0, y0, x1, y1) each tile
        (the current image is in `self.film`). Both run on the calling thread.
        `passes`: names of core/render_passes.py's passes to render beside Combined."""
        st, cam = self.settings, self.scene.camera
        heap.keep_freed_memory()        # each tile's arrays reuse the last one's memory
        W, H = cam.width, cam.height
        window = region if region is not None else (0, 0, W, H)
        rx0, ry0, rx1, ry1 = window
        if not (0 <= rx0 < rx1 <= W and 0 <= ry0 < ry1 <= H):
            raise ValueError(f"render region {region} is not inside the {W}x{H} frame")
        control = self.plan.irradiance is not None
        names = requested(tuple(passes) + (("sky known", "sky blocked") if control else ()))
        shaded = tuple(n for n in names if n in SHADED)
        film = self.film = Film(H, W, (slice(ry0, ry1), slice(rx0, rx1)),
                                st.transparent_background, names)
        counters = {"camera_rays": 0, "shadow_rays": 0}
        lock = threading.Lock()
        # a shadow catcher's pixels are 0 in the image, which adaptive sampling would stop
        # at its minimum: its pass would stay that noisy
        catching = "Shadow Catcher" in names and self.shader.catcher_tracer is not None
        adaptive = (None if catching
                    else AdaptiveSampling.for_settings(st, self.strategy.light_samples))
        # the pixels that take the next pass's samples; changed only between passes
        sampling = np.zeros((H, W), bool)
        sampling[ry0:ry1, rx0:rx1] = True
        # the pixels whose Lambert points take the control variate; changed between passes
        controlled = np.zeros((H, W), bool)

        def shade_tile(tile, s0: int, count: int) -> None:
            x0, y0, x1, y1 = tile
            rows, cols = np.nonzero(sampling[y0:y1, x0:x1])
            if rows.size == 0:
                return
            rows, cols = rows + y0, cols + x0
            pid = rows * W + cols
            pids = np.repeat(pid, count)
            sidx = np.tile(np.arange(s0, s0 + count), pid.size)
            value, albedo, normal, coverage, cams, shadows, extra = self.shade(
                pids, sidx, passes=shaded,
                controlled=np.repeat(controlled[rows, cols], count) if control else None)
            shape = (pid.size, count, 3)
            film.add(rows, cols, value.reshape(shape), albedo.reshape(shape),
                     normal.reshape(shape), coverage.reshape(shape[:2]),
                     {k: v.reshape(pid.size, count, -1) for k, v in extra.items()}, s0 == 0)
            with lock:
                counters["camera_rays"] += cams
                counters["shadow_rays"] += shadows

        def pass_done(samples: int, passes: int, elapsed: float) -> bool:
            if control:     # from the passes so far: a pass never chooses its own estimator
                controlled[:] = takes_control(film.passes.values["sky known"][..., 0],
                                              film.passes.values["sky blocked"][..., 0])
            if adaptive is not None:
                win = (slice(ry0, ry1), slice(rx0, rx1))
                sampling[win] &= adaptive.still_sampling(
                    film.mean[win], film.variance_of_mean()[win], samples)
            if progress is not None:
                fraction = (samples / st.samples if st.samples
                            else min(1.0, elapsed / max(st.time_limit, 1e-9)))
                progress(fraction, {"samples": samples, "passes": passes, "elapsed": elapsed,
                                    "est_relmse": film.relmse()})
            return not sampling.any()

        outcome = run_passes(window_tiles(window, st.tile_size), shade_tile,
                             samples=st.samples, time_limit=st.time_limit,
                             max_pass_samples=st.max_pass_samples,
                             threads=st.worker_threads(), should_stop=should_stop,
                             tile_done=tile_done, pass_done=pass_done)
        report = None if adaptive is None else {
            "threshold": adaptive.threshold, "min_samples": adaptive.min_samples,
            "converged": float(1.0 - sampling[ry0:ry1, rx0:rx1].mean()),
            "ended_converged": bool(outcome.converged)}
        self.controlled = controlled
        control_report = None if not control else {
            "pixels": float(controlled[ry0:ry1, rx0:rx1].mean())}
        return self._result(film, outcome, counters, report, control_report)

    def _result(self, film: Film, outcome, counters: dict, adaptive=None,
                control=None) -> RenderResult:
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
            light_samples=self.strategy.light_samples,
            build=log,
            precompute=dict(self.plan.precompute),
            warnings=list(self.scene.warnings),
            settings=self.settings.to_json(),
            adaptive=adaptive,
            irradiance_control=control,
            directions=dict(zip(self.strategy.technique_names(), self.strategy.counts())))
        passes = ({} if film.passes is None else
                  film.passes.images(film.count, self.settings.samples or int(count.max())))
        return RenderResult(film.rgba(), film.variance_of_mean().astype(np.float32),
                            film.count.astype(np.int32), film.albedo.astype(np.float32),
                            film.normal.astype(np.float32), stats, passes)


def render(scene, settings, **callbacks) -> RenderResult:
    """Plan and render `scene` in one call (tests, benchmarks)."""
    return Renderer(plan_render(scene, settings, callbacks.get("should_stop"))).render(**callbacks)
