"""What a scene needs before its first sample, decided and built in one place.

`plan_render(scene, settings)` builds, in order: the compiled shading kernels (or
starts compiling them, core/jit.py), the Embree BVH, the environment's
lookup and sampling tables, the strategy's choice (the settings' one, unless the scene
makes its precomputation pointless), the visibility cache (unless the probe finds too
little occlusion; `auto` then takes `mis` and needs nothing more), the region plan
(tessellation and the convolution maps of the lobes in use) and the strategy itself;
for `auto`, a seeded pilot then picks `regions` or `mis`, and with Light Samples at 0
(automatic) it picks their count too
(core/strategy_choice.py). Every stage goes into the plan's BuildLog: its time,
what it built or why it was skipped, and whether the precompute cache had it. The
Renderer only consumes the plan.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Callable, Optional

import numpy as np

from . import __version__, heap, jit, strategy_choice
from .build_log import BuildLog
from .camera_samples import CameraSampleShader
from .cancel import check as check_cancel
from .convolution_maps import minimum_alpha
from .environment import Environment
from .irradiance import Irradiance, takes_control
from .memory_budget import check_fits
from .precompute_cache import PrecomputeCache, content_key
from .region_plan import RegionPlan, build_region_plan, diffuse_in_use, lobes_in_use
from .scene import Scene
from .scene_digest import scene_digest
from .strategies import Strategy, make_strategy
from .tracing import Tracer
from .visibility_cache import TriangleVisibility
from .visibility_prepass import build_visibility_cache


# Why `auto` renders with mis when the visibility cache is off or dropped, without building
# the region plan for a pilot: the regions' product alone (BRDF x environment, no
# visibility) cost 1.96x mis per camera sample at 16 light samples and never had half
# its variance, so never won at equal time (per camera sample 0.58x on clutter, 0.88x
# on metal_sun and the character, 2026-12-22; benchmarks/README.md), while its plan
# cost 0.9-3.7 s cold. With the cache (98 % of the light blocked in the window room:
# 0.17x) the pilot decides.
AUTO_WITHOUT_VISIBILITY = ("auto: mis, since there is no visibility cache: without it "
                           "the regions' product has not paid for its cost on any "
                           "measured scene")


@dataclasses.dataclass
class RenderPlan:
    scene: Scene
    settings: "RenderSettings"  # noqa: F821 (core.settings; validated)
    tracer: Tracer
    environment: Environment
    strategy: Strategy
    region_plan: Optional[RegionPlan]
    visibility: Optional[TriangleVisibility]
    log: BuildLog
    # the precompute cache's folder (None when off), the region plan's bytes and the
    # visibility pre-pass's report (points, rays, blocked share, ...)
    precompute: dict
    # the sky's irradiance, the control variate of Lambert points (core/irradiance.py)
    irradiance: Optional[Irradiance] = None


def _strategy_for(scene: Scene, environment: Environment, name: str):
    """(strategy name, why the settings' one was not used or None). "auto" is planned as
    regions, with mis beside it for the pilot."""
    if name == "auto":
        name, why = _strategy_for(scene, environment, "regions")
        return name, (why.replace("regions:", "auto:", 1) if why else None)
    if name == "regions" and environment.is_constant:
        return "brdf", "regions: a constant world makes the product BRDF-shaped; BSDF sampling used"
    if name == "regions" and scene.triangle_count == 0:
        return "env", "regions: no surfaces to shade"
    return name, None


def plan_render(scene: Scene, settings, should_stop: Optional[Callable[[], bool]] = None,
                disk: Optional[PrecomputeCache] = None) -> RenderPlan:
    """Build what `scene` needs under `settings` (a core.settings.RenderSettings).

    `should_stop` is asked between the stages and inside the long ones (the convolution
    maps); a yes raises RenderCancelled. `disk`: the render's precompute cache, when the
    caller made it already (the export's baked World uses it too); else the settings'."""
    st = settings.validate()
    heap.keep_freed_memory()        # the build's arrays, then the passes', are reused
    cam = scene.camera
    check_fits(cam.width, cam.height, st.tile_size, st.max_pass_samples, st.worker_threads())
    log = BuildLog()
    disk = disk or PrecomputeCache.for_settings(st)
    precompute: dict = {"cache_dir": str(disk.directory) if st.use_precompute_cache else None}

    with log.stage("kernels") as stage:
        if jit.prepare_render():
            stage.built = jit.status()
        else:
            stage.skipped = jit.status()
    with log.stage("bvh") as stage:
        tracer = Tracer(scene.positions, scene.extent())
        stage.built = f"Embree BVH over {scene.triangle_count} triangles"
        if scene.triangle_count == 0:
            stage.skipped = "no triangles: every camera ray sees the world"
    check_cancel(should_stop)
    with log.stage("environment") as stage:
        environment = Environment(scene.world)
        if scene.world.is_constant:
            stage.skipped = "constant world: uniform sphere sampling"
        else:
            environment.sampler         # built here, so its time is this stage's
            stage.built = "environment lookup and importance sampling tables"
    check_cancel(should_stop)
    irradiance = _irradiance(scene, environment, st, log, disk)

    name, not_regions = _strategy_for(scene, environment, st.strategy)
    region_plan = visibility = None
    if name == "regions":
        # the visibility cache first: without it `auto` needs no region plan at all
        need_diffuse, levels = lobes_in_use(scene.materials, scene.material_ids,
                                            minimum_alpha(st.map_res), scene.textures, scene)
        cache = _visibility_cache(tracer, scene, environment, st, need_diffuse or levels.size > 0,
                                  disk, log, precompute)
        check_cancel(should_stop)
        if st.strategy == "auto" and cache is None:
            name, not_regions = "mis", AUTO_WITHOUT_VISIBILITY
        else:
            region_plan = build_region_plan(environment, scene.materials, scene.material_ids,
                                            st.regions, st.map_res, disk, log, should_stop,
                                            lobes=(need_diffuse, levels))
            precompute["bytes"] = region_plan.nbytes
            visibility = _triangle_visibility(cache, region_plan, log, precompute)
            check_cancel(should_stop)

    auto = st.strategy == "auto" and name == "regions"
    counts = strategy_choice.light_sample_choices(st.light_samples,
                                                  cam.width * cam.height * st.samples)
    with log.stage("strategy") as stage:
        strategy = make_strategy(name, environment, st, region_plan=region_plan,
                                 visibility=visibility, suns=scene.suns)
        stage.built = f"strategy {strategy.name}: " + ", ".join(strategy.technique_names())
        stage.skipped = not_regions
        if auto:
            stage.built = f"strategy auto: regions ({stage.built.split(': ', 1)[1]}) or mis, by a pilot"
        if len(counts) == 1:
            stage.built += (f"; {counts[0]} light samples" + (
                " (a render this short is not worth a pilot for the count)"
                if st.light_samples == 0 else ""))
    if auto or len(counts) > 1:
        candidates = [strategy] + ([make_strategy("mis", environment, st, suns=scene.suns)]
                                   if auto else [])
        strategy = _pilot_choice(scene, st, tracer, environment, region_plan, candidates,
                                 counts, log, should_stop, irradiance, disk)
        if strategy.name != "regions":
            # the render shades without region tables: no chunking for them, and the
            # maps and the visibility cache need not stay in memory
            region_plan = visibility = None
    precompute["cache"] = [dict(c, stage=s.name) for s in log.stages for c in (s.cache or [])]
    check_cancel(should_stop)
    return RenderPlan(scene, st, tracer, environment, strategy, region_plan, visibility, log,
                      precompute, irradiance)


def _irradiance(scene, environment, st, log: BuildLog, disk) -> Optional[Irradiance]:
    """The sky's irradiance for the Lambert points' control variate, or None (its World
    tables from the precompute cache `disk` when it has them)."""
    with log.stage("irradiance", disk) as stage:
        if not st.use_irradiance_control:
            stage.skipped = "known sky light: turned off"
            return None
        if scene.triangle_count == 0:
            stage.skipped = "known sky light: no surfaces"
            return None
        if not diffuse_in_use(scene.materials, scene.material_ids):
            stage.skipped = "known sky light: no material has a diffuse lobe"
            return None
        if not Irradiance.available(environment):
            stage.skipped = ("known sky light: the World's Mapping is not a rotation, so a "
                             "normal cannot be turned into its space")
            return None
        stage.built = "known sky light: the irradiance of the World and the suns"
        return Irradiance(environment, scene.suns, disk)


# Settings that a pilot's measurements do not depend on: left out of its cache key, so
# that a farm's frames with an animated seed, or another thread count or sample count,
# read it back (the samples reach a pilot only through the counts it may choose and each
# count's camera samples, which its key holds)
_NOT_IN_PILOT_KEY = ("seed", "samples", "threads", "tile_size", "time_limit",
                     "adaptive_threshold", "adaptive_min_samples", "use_denoising_passes",
                     "use_precompute_cache", "precompute_cache_dir", "precompute_cache_limit")


def _pilot_key(scene, environment, st, candidates, counts) -> Optional[str]:
    """The precompute cache key of a pilot's measurements: the whole scene, the settings
    that shading reads, the candidates and each count's camera samples; None when the
    scene holds something that cannot be hashed (the pilot then runs every render)."""
    image = scene.world.image
    # the World's pixels are hashed once per render (Environment.pixels_digest), and the
    # environment renders from them alone
    digest = scene_digest(scene, None if image is None else {id(image): environment.pixels_digest})
    if digest is None:
        return None
    settings = sorted([k, v] for k, v in st.to_json().items() if k not in _NOT_IN_PILOT_KEY)
    return content_key(
        "pilot", scene=digest, settings=settings, version=__version__,
        format=strategy_choice.PILOT_FORMAT, pixels=strategy_choice.PILOT_PIXELS,
        seeds=list(strategy_choice.PILOT_SEEDS),
        split=list(strategy_choice.SPLIT_SHARES) if st.use_light_sample_split else [],
        candidates=[[c.strategy.name,
                     c.strategy.technique_names(),
                     [[k, strategy_choice.pilot_samples(c.cost, k)] for k in counts]]
                    for c in candidates])


def _measured_arrays(candidates) -> dict:
    """A pilot's measurements as arrays: per candidate the light samples, the shares of
    each technique (the even split's all 1), the variance and the camera samples."""
    out = {}
    for i, c in enumerate(candidates):
        keys = c.measured_keys()
        techniques = len(c.strategy.techniques)
        out[f"k{i}"] = np.array([k for k, _ in keys], np.int64)
        out[f"shares{i}"] = np.array([shares or (1.0,) * techniques for _, shares in keys],
                                     np.float64).reshape(len(keys), techniques)
        out[f"variance{i}"] = np.array([c.measured[e][0] for e in keys], np.float64)
        out[f"samples{i}"] = np.array([c.measured[e][1] for e in keys], np.int64)
    return out


def _measured_from_arrays(arrays, candidates, counts) -> list:
    """Per candidate {(light samples, shares): (relative variance, camera samples)},
    refusing what no pilot of these candidates and counts can have measured."""
    allowed = {1.0, *strategy_choice.SPLIT_SHARES}
    known = []
    for i, c in enumerate(candidates):
        k, var, n = (np.asarray(arrays[f"{m}{i}"]).reshape(-1)
                     for m in ("k", "variance", "samples"))
        shares = np.asarray(arrays[f"shares{i}"])
        if not (k.size == var.size == n.size) or k.dtype.kind not in "iu" \
                or n.dtype.kind not in "iu" \
                or shares.shape != (k.size, len(c.strategy.techniques)):
            raise ValueError("pilot measurements do not fit")
        if not (np.isfinite(var).all() and (var >= 0).all()):
            raise ValueError("pilot variances must be finite and non-negative")
        if not set(shares.reshape(-1).tolist()) <= allowed:
            raise ValueError("pilot shares are not this pilot's")
        keys = [(int(a), None if (row == 1.0).all() else tuple(row.tolist()))
                for a, row in zip(k, shares)]
        if len(set(keys)) != len(keys):
            raise ValueError("pilot measurements do not fit")
        if not all(a in counts and int(b) == strategy_choice.pilot_samples(c.cost, a, sh)
                   for (a, sh), b in zip(keys, n)):
            raise ValueError("pilot counts or camera samples are not this pilot's")
        known.append({key: (float(b), int(m)) for key, b, m in zip(keys, var, n)})
    return known


def _pilot_choice(scene, st, tracer, environment, region_plan, strategies, counts: tuple,
                  log: BuildLog, should_stop, irradiance, disk: PrecomputeCache):
    """The pilot's choice among `strategies` and of the light samples per camera sample
    among `counts` (core/strategy_choice.py). Its measurements are kept in the precompute
    cache `disk`: a render of the same scene and settings reads them back and makes the
    same choice without tracing a ray."""
    triangles = 0 if region_plan is None else region_plan.tessellation.triangles.shape[0]
    tables = strategy_choice.tables_per_sample(st.samples, st.max_pass_samples,
                                               st.use_pixel_region_tables)

    def cost_of(strategy):
        return lambda k, shares=None: strategy_choice.relative_cost(
            strategy.name, triangles, tables, k, len(strategy.techniques), shares)
    candidates = [strategy_choice.Candidate(s, cost_of(s)) for s in strategies]
    shader = CameraSampleShader(scene, st, tracer, environment, strategies[0], region_plan,
                                irradiance)

    decided = {}        # the pilot pixels that take the irradiance control variate

    def shade(strategy, light_samples, shares, pixel_ids, sample_idx, seed):
        check_cancel(should_stop)
        shader.strategy = strategy
        strategy.light_samples, strategy.shares = light_samples, shares
        controlled = None
        if irradiance is not None:
            if not decided:
                decided.update(_pilot_control(shader, pixel_ids, sample_idx, seed))
            controlled = np.array([decided[p] for p in pixel_ids.tolist()], bool)
        return shader.shade(pixel_ids, sample_idx, seed=seed, controlled=controlled)[0]

    def choose(known=None):
        return strategy_choice.choose(candidates, shade, scene.camera.width,
                                      scene.camera.height, light_samples=counts, known=known,
                                      split=bool(st.use_light_sample_split))

    def measure() -> dict:
        choose()
        return _measured_arrays(candidates)
    with log.stage("strategy_choice", disk) as stage:
        key = _pilot_key(scene, environment, st, candidates, counts)
        known = None if key is None else disk.get_or_build(
            "pilot", key, measure, lambda a: _measured_from_arrays(a, candidates, counts))
        read_back = key is not None and disk.calls[-1]["hit"]
        best, why = choose(known)
        stage.built = ("auto: " if len(candidates) > 1 else "light samples: ") + why + (
            " (its measurements read from the precompute cache)" if read_back else "")
        stage.details = {c.strategy.name: {
            "relative_variance": c.variance(c.light_samples, c.shares),
            "relative_cost": c.cost(c.light_samples, c.shares),
            "light_samples": c.light_samples,
            "directions": c.counts(c.light_samples, c.shares),
            # per count (and split) measured: (relative variance, camera samples per pixel)
            "pilot": {c.label(k, shares): list(m) for (k, shares), m in c.measured.items()}}
            for c in candidates}
    for c in candidates:
        c.strategy.light_samples, c.strategy.shares = c.light_samples, c.shares
    return best.strategy


def _pilot_control(shader, pixel_ids, sample_idx, seed) -> dict:
    """{pilot pixel: whether it takes the irradiance control variate}: as a render decides
    it after its first pass (core/integrator.py), from a pass of the pilot's own at
    another seed, so that the pilot measures the variance the render will have."""
    extra = shader.shade(pixel_ids, sample_idx, seed=seed + len(strategy_choice.PILOT_SEEDS),
                         passes=("sky known", "sky blocked"))[6]
    pixels, inverse = np.unique(pixel_ids, return_inverse=True)
    known, lost = (np.bincount(inverse, extra[n][:, 0]) for n in ("sky known", "sky blocked"))
    return dict(zip(pixels.tolist(), takes_control(known, lost).tolist()))


def _visibility_cache(tracer, scene, environment, st, uses_weights: bool,
                      disk: PrecomputeCache, log: BuildLog, precompute: dict):
    """The visibility cache (core/visibility_prepass.py), or None: turned off, no lobe
    of the scene's materials `uses_weights` of the regions, scipy missing, or dropped by
    its probe (too little light blocked)."""
    with log.stage("visibility_cache", disk) as stage:
        if not st.use_visibility_cache:
            stage.skipped = "visibility cache: turned off"
            return None
        if not uses_weights:
            stage.skipped = "visibility cache: no lobe uses the region weights"
            return None
        try:        # scipy, for its k-d tree and sparse matrices; without, regions without it
            cache, report = build_visibility_cache(tracer, scene, environment,
                                                   st.visibility_settings(), disk,
                                                   threads=st.worker_threads())
        except ImportError as exc:
            stage.skipped = f"visibility cache: scipy cannot be loaded ({exc})"
            return None
        precompute["visibility"] = stage.details = report
        if cache is None:
            stage.skipped = f"visibility cache: dropped, {report['dropped']}"
            return None
        stage.built = (
            f"visibility cache: {report['points']} points ({report['refined_cells']} cells "
            f"refined), {report['rays_per_point']} rays each, {st.visibility_resolution}x"
            f"{st.visibility_resolution} images, {100 * report['occluded_share']:.0f} % of the "
            "light blocked" + (" (read from the precompute cache)" if report["cache_hit"] else ""))
        return cache


def _triangle_visibility(cache, region_plan: RegionPlan, log: BuildLog, precompute: dict):
    """The visibility cache's per-triangle factors for the plan's tessellation, or None;
    their time is the visibility stage's."""
    if cache is None:
        return None
    start = time.perf_counter()
    factors = TriangleVisibility(cache, region_plan.tessellation.triangles)
    # what the queries hold: images, their float32 copy or per-triangle table, overlap
    precompute["visibility"]["bytes"] = factors.nbytes
    log.find("visibility_cache").seconds += time.perf_counter() - start
    return factors
