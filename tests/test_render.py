"""Whole renders of synthetic scenes: furnace, determinism, bad data, extremes."""
import numpy as np
import pytest

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core.integrator import Renderer, render
from tessera.core.plan import plan_render
from tessera.core.settings import RenderSettings
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, World

WHITE = dict(name="white", kind=DIFFUSE, base_color=(1.0, 1.0, 1.0))


@pytest.mark.parametrize("strategy", ["env", "brdf", "mis", "pixel"])
def test_white_furnace_white_lambert_sphere_renders_one(strategy):
    # a convex sphere sees only the world: every visible point reflects exactly 1.0
    scene = make_scene([(*uv_sphere(), 0)], [WHITE], World(color=np.ones(3, np.float32)),
                       eye=(0, -5, 0), target=(0, 0, 0), res=(32, 32))
    res = render(scene, RenderSettings(samples=16, strategy=strategy))
    rgb = res.rgba[..., :3]
    assert np.isfinite(rgb).all()
    # BSDF sampling of a Lambert lobe under a constant world is exact: tight tolerance for
    # it; the others carry MIS noise but their mean is still 1
    sphere = res.samples > 0
    err = np.abs(rgb - 1.0)
    if strategy == "brdf":
        # exact but for the rare direction that grazes the shading horizon yet lies below
        # a facet of the tessellated sphere: its shadow ray hits the sphere (as in Cycles)
        assert np.mean(err.max(axis=-1) < 1e-4) > 0.99, err.max()
        assert np.all(err < 0.1)
    else:
        # each pixel is within a few of its own estimated standard errors of 1, and the
        # frame's mean within a few of the mean's
        se = np.sqrt(res.variance)
        assert np.mean(err <= 4 * se + 1e-6) > 0.995
        assert abs(rgb.mean() - 1.0) < 4 * np.sqrt(res.variance.mean() / rgb[..., 0].size) + 1e-6


@pytest.mark.parametrize("strategy", ["regions", "mis", "pixel"])
def test_same_seed_same_image_for_any_tile_size_and_thread_count(strategy):
    world = World(image=sun_sky_image(64, 32, sun_ratio=1e3))
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.3)
    scene = make_scene([(*uv_sphere(rings=12, segments=24), 0), (*plane(), 1)],
                       [glossy, WHITE], world, res=(40, 30))
    def run(**kw):
        # 6 samples: passes of 1, 1, 2 and 2, so that a pixel's samples share a pass (and
        # with the regions, a region table)
        return render(scene, RenderSettings(samples=6, strategy=strategy, **kw)).rgba
    base = run(tile_size=64, threads=1, seed=9)
    # small tiles on two threads: techniques must keep no per-batch state of their own
    for tile, threads in ((7, 2), (16, 1), (13, 2)):
        other = run(tile_size=tile, threads=threads, seed=9)
        assert np.array_equal(base, other), (tile, threads)
    different = run(seed=10)
    assert not np.array_equal(base, different)


@pytest.mark.parametrize("regions", [1, 64])
@pytest.mark.parametrize("light_samples", [1, 3])
def test_white_furnace_with_the_region_sampler(regions, light_samples):
    # a white *image* world (not a constant colour, which would skip the regions)
    world = World(image=np.ones((16, 32, 3), np.float32))
    scene = make_scene([(*uv_sphere(), 0)], [WHITE], world, eye=(0, -5, 0), target=(0, 0, 0),
                       res=(32, 32))
    r = Renderer(plan_render(scene, RenderSettings(samples=8, strategy="regions", regions=regions,
                                                   light_samples=light_samples)))
    assert r.strategy.name == "regions"
    res = r.render()
    rgb = res.rgba[..., :3]
    se = np.sqrt(res.variance)
    assert np.mean(np.abs(rgb - 1.0) <= 4 * se + 1e-6) > 0.99
    assert abs(rgb.mean() - 1.0) < 4 * np.sqrt(res.variance.mean() / rgb[..., 0].size) + 1e-6
    assert res.stats.light_samples == light_samples


def test_regions_are_skipped_where_they_cannot_help():
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0)], [WHITE],
                       World(color=np.ones(3, np.float32)), res=(8, 8))
    r = Renderer(plan_render(scene, RenderSettings(samples=1)))
    assert r.strategy.name == "brdf"
    assert any("constant world" in s for s in r.plan.log.skipped)
    empty = Renderer(plan_render(make_scene([], [], World(image=sun_sky_image(32, 16))), RenderSettings(samples=1)))
    assert any("no surfaces" in s for s in empty.plan.log.skipped)
    assert "tessellation" not in empty.plan.log.timings


def test_the_second_render_reads_the_precompute_cache(tmp_path):
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0)], [WHITE],
                       World(image=sun_sky_image(64, 32)), res=(8, 8))
    settings = RenderSettings(samples=1, strategy="regions", regions=128,
                              precompute_cache_dir=str(tmp_path))
    first = Renderer(plan_render(scene, settings))
    second = Renderer(plan_render(scene, settings))
    assert first.plan.precompute["cache"] and not any(c["hit"] for c in first.plan.precompute["cache"])
    assert all(c["hit"] for c in second.plan.precompute["cache"])
    assert np.array_equal(first.render().rgba, second.render().rgba)
    off = Renderer(plan_render(scene, RenderSettings(
        samples=1, strategy="regions", regions=128, precompute_cache_dir=str(tmp_path / "x"),
        use_precompute_cache=False)))
    assert not (tmp_path / "x").exists() and not any(c["hit"] for c in off.plan.precompute["cache"])


def test_nan_inf_negative_hdri_pixels_never_reach_the_image():
    img = sun_sky_image(64, 32)
    img[3, 5] = np.nan
    img[10, 20] = [np.inf, 1, 1]
    img[20, 40] = -5.0
    img[0, :] = np.nan        # a whole pole row
    scene = None
    with pytest.warns(RuntimeWarning, match="NaN/Inf/negative"):
        scene = make_scene([(*uv_sphere(rings=12, segments=24), 0), (*plane(), 0)], [WHITE],
                           World(image=img), res=(24, 16))
    for strategy in ("regions", "env", "brdf", "mis", "pixel"):
        res = render(scene, RenderSettings(samples=4, strategy=strategy))
        assert np.isfinite(res.rgba).all(), strategy
        assert (res.rgba[..., :3] >= 0).all()


def test_empty_scene_shows_the_world_and_builds_no_bvh():
    world = World(color=np.array([0.2, 0.4, 0.6], np.float32), strength=2.0)
    scene = make_scene([], [], world, res=(8, 6))
    r = Renderer(plan_render(scene, RenderSettings(samples=1)))
    res = r.render()
    np.testing.assert_allclose(res.rgba[..., :3], np.broadcast_to([0.4, 0.8, 1.2], (6, 8, 3)), rtol=1e-6)
    assert res.rgba[..., 3].min() == 1.0
    assert any("no triangles" in s for s in res.stats.skipped)
    assert res.stats.rays["shadow_rays"] == 0


def test_black_world_renders_black_without_nan():
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0)], [WHITE],
                       World(image=np.zeros((16, 32, 3), np.float32)), res=(16, 16))
    for strategy in ("regions", "env", "brdf", "mis", "pixel"):
        res = render(scene, RenderSettings(samples=2, strategy=strategy))
        assert np.array_equal(res.rgba[..., :3], np.zeros((16, 16, 3), np.float32)), strategy


def test_time_limit_and_cancel_are_told_apart():
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0)], [WHITE],
                       World(color=np.ones(3, np.float32)), res=(24, 18))
    # without adaptive sampling: a plain sky converges long before either
    timed = render(scene, RenderSettings(samples=0, time_limit=0.2, strategy="mis",
                                         use_adaptive_sampling=False))
    assert timed.stats.time_limit_reached and not timed.stats.stopped_early
    calls = []
    renderer = Renderer(plan_render(scene, RenderSettings(samples=4096, strategy="mis", tile_size=6,
                                                    light_samples=2, use_adaptive_sampling=False)))
    stopped = renderer.render(should_stop=lambda: calls.append(1) or len(calls) > 3)
    assert stopped.stats.stopped_early and not stopped.stats.time_limit_reached
    done = render(scene, RenderSettings(samples=2, strategy="mis"))
    assert not done.stats.stopped_early and not done.stats.time_limit_reached


def test_one_sample_and_the_time_limit():
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0)], [WHITE],
                       World(color=np.ones(3, np.float32)), res=(16, 12))
    one = render(scene, RenderSettings(samples=1))
    assert one.samples.min() == one.samples.max() == 1
    assert np.isfinite(one.rgba).all()
    # however small the limit, the first pass completes: never a black frame
    tiny = render(scene, RenderSettings(samples=0, time_limit=1e-6, tile_size=4))
    assert tiny.samples.min() == 1
    timed = render(scene, RenderSettings(samples=0, time_limit=0.5))
    assert timed.samples.min() >= 1
    assert timed.stats.time["render"] < 3.0


def test_mirror_reflects_the_world_exactly():
    # roughness 0 is a delta lobe: a mirror plane seen from above shows the world colour
    # times the mirror colour with no noise at all
    mirror = dict(name="m", kind=GLOSSY, base_color=(0.5, 0.7, 0.9), roughness=0.0)
    world = World(color=np.array([1.0, 2.0, 3.0], np.float32))
    scene = make_scene([(*plane(size=100), 0)], [mirror], world, eye=(0, 0, 3), target=(0, 0.001, 0),
                       res=(8, 8))
    for strategy in ("regions", "env", "brdf", "mis", "pixel"):
        res = render(scene, RenderSettings(samples=2, strategy=strategy))
        np.testing.assert_allclose(res.rgba[..., :3], np.broadcast_to([0.5, 1.4, 2.7], (8, 8, 3)),
                                   rtol=1e-5, err_msg=strategy)


def test_mirror_under_an_image_world_with_the_region_sampler():
    # regions give a mirror no weight; the delta lobe is exact: no noise at all
    mirror = dict(name="m", kind=GLOSSY, base_color=(0.5, 0.7, 0.9), roughness=0.0)
    img = np.ones((16, 32, 3), np.float32) * np.array([1.0, 2.0, 3.0], np.float32)
    scene = make_scene([(*plane(size=100), 0)], [mirror], World(image=img), eye=(0, 0, 3),
                       target=(0, 0.001, 0), res=(8, 8))
    r = Renderer(plan_render(scene, RenderSettings(samples=2, strategy="regions", regions=16)))
    assert r.strategy.name == "regions"
    np.testing.assert_allclose(r.render().rgba[..., :3],
                               np.broadcast_to([0.5, 1.4, 2.7], (8, 8, 3)), rtol=1e-5)


def test_occluder_casts_a_shadow_and_the_ground_does_not_shadow_itself():
    # a diffuse ground under a constant sky: unoccluded points receive exactly albedo x sky
    # (no self-intersection darkening); points under a sphere receive less
    scene = make_scene([(*plane(size=40), 0), (*uv_sphere(center=(0, 0, 1.2), radius=1.0), 0)],
                       [dict(name="d", kind=DIFFUSE, base_color=(0.5, 0.5, 0.5))],
                       World(color=np.ones(3, np.float32)), eye=(0, 0, 30), target=(0, 0.0001, 0),
                       res=(64, 64), lens=120.0)
    res = render(scene, RenderSettings(samples=64, strategy="brdf", light_samples=2))
    img = res.rgba[..., 0]
    corner = img[:6, :6].mean()
    centre_ring = img[24:28, 40:44].mean()
    assert abs(corner - 0.5) < 0.02, corner
    assert centre_ring < 0.45


def test_cleaning_warnings_name_the_objects():
    from tessera.core import scene as sc
    pos, nrm = plane()
    bad = pos.copy()
    bad[0, 1] = bad[0, 0]                     # a zero-area triangle in the second object
    s = sc.Scene(np.concatenate([pos, bad]), np.concatenate([nrm, nrm]), np.zeros(4, np.int32),
                 sc.Materials.from_list([WHITE]), make_scene([], [], World()).camera, World(),
                 object_names=["Ground", "Broken"], object_ids=np.array([0, 0, 1, 1]))
    with pytest.warns(RuntimeWarning, match=r"1 zero-area triangles were dropped \(in 'Broken'\)"):
        s.validate()
    assert s.triangle_count == 3 and list(s.object_ids) == [0, 0, 1]


def test_transparent_background_keeps_surfaces_and_clears_the_world():
    # Film > Transparent: the world's pixels become alpha 0 and black (premultiplied);
    # the surfaces' shading is the same sample for sample, and the silhouette's pixels
    # carry the share of their camera samples that hit
    world = World(image=sun_sky_image(64, 32, sun_ratio=1e2))
    scene = make_scene([(*uv_sphere(rings=12, segments=24), 0)], [WHITE], world, res=(40, 30))
    opaque = render(scene, RenderSettings(samples=8, strategy="mis"))
    clear = render(scene, RenderSettings(samples=8, strategy="mis", transparent_background=True))
    assert (opaque.rgba[..., 3] == 1).all()
    alpha = clear.rgba[..., 3]
    inside, outside = alpha == 1, alpha == 0
    edge = ~inside & ~outside
    assert inside.sum() > 50 and outside.sum() > 300 and edge.sum() > 4
    assert (alpha >= 0).all() and (alpha <= 1).all()
    assert (clear.rgba[outside, :3] == 0).all() and opaque.rgba[outside, :3].min() > 0
    np.testing.assert_allclose(clear.rgba[inside, :3], opaque.rgba[inside, :3], rtol=1e-6)
    # a silhouette pixel's colour is its surface samples only: never more than the opaque one
    assert (clear.rgba[edge, :3] <= opaque.rgba[edge, :3] + 1e-6).all()


def test_auto_chooses_the_candidate_with_the_lower_error_at_equal_time_and_says_so(monkeypatch):
    from tessera.core import strategy_choice, visibility_prepass
    # the pilot compares only where the visibility cache is kept (see the test below):
    # keep it here whatever share of the light the sphere blocks
    monkeypatch.setattr(visibility_prepass, "DROP_SHARE", 0.0)
    world = World(image=sun_sky_image(64, 32, sun_ratio=1e4))
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.4)
    scene = make_scene([(*uv_sphere(rings=12, segments=24), 0), (*plane(), 1)],
                       [glossy, WHITE], world, res=(40, 30))
    r = Renderer(plan_render(scene, RenderSettings(samples=1, regions=64, seed=2)))
    stage = r.plan.log.find("strategy_choice")
    assert stage is not None and stage.built.startswith(f"auto: {r.strategy.name} at ")
    errors = {name: d["relative_variance"] * d["relative_cost"] for name, d in stage.details.items()}
    assert set(errors) == {"regions", "mis"} and all(e > 0 for e in errors.values())
    assert r.strategy.name == min(errors, key=errors.get)
    # a render this short keeps the default count: the pilot compares at it alone
    assert r.strategy.light_samples == stage.details[r.strategy.name]["light_samples"] == 2
    # the cost is a model and the pilot has its own seed: the same scene makes the same
    # choice, whatever the render's seed (an animated seed must not flip it)
    again = Renderer(plan_render(scene, RenderSettings(samples=1, regions=64, seed=7)))
    assert again.strategy.name == r.strategy.name
    assert again.plan.log.find("strategy_choice").details == stage.details
    assert any(b.startswith("auto:") for b in r.render().stats.built)
    # a region sampler made cheap enough wins wherever its variance is lower
    assert strategy_choice.relative_cost("regions", 64) > strategy_choice.relative_cost("mis")


def test_auto_without_a_visibility_cache_renders_with_mis_and_builds_no_region_plan():
    # the probe drops the cache (a sphere over a plane blocks little of the sky): the
    # regions' product alone has not paid for its cost on any measured scene, so `auto`
    # takes mis at once, with no tessellation, maps or pilot for the regions
    world = World(image=sun_sky_image(64, 32, sun_ratio=1e4))
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.4)
    scene = make_scene([(*uv_sphere(rings=12, segments=24), 0), (*plane(), 1)],
                       [glossy, WHITE], world, res=(40, 30))
    r = Renderer(plan_render(scene, RenderSettings(samples=1)))
    names = [s.name for s in r.plan.log.stages]
    assert r.strategy.name == "mis" and r.plan.region_plan is None
    assert "tessellation" not in names and "convolution_maps" not in names
    assert "dropped" in r.plan.log.find("visibility_cache").skipped
    assert r.plan.log.find("strategy").skipped.startswith("auto: mis, since there is no visibility cache")
    # turned off, the same; asked for by name, the regions still get their plan
    off = Renderer(plan_render(scene, RenderSettings(samples=1, use_visibility_cache=False)))
    assert off.strategy.name == "mis" and off.plan.region_plan is None
    named = Renderer(plan_render(scene, RenderSettings(samples=1, strategy="regions")))
    assert named.strategy.name == "regions" and named.plan.region_plan is not None


def test_auto_needs_no_pilot_where_the_regions_cannot_help():
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0)], [WHITE],
                       World(color=np.ones(3, np.float32)), res=(8, 8))
    r = Renderer(plan_render(scene, RenderSettings(samples=1, strategy="auto")))
    assert r.strategy.name == "brdf" and r.plan.log.find("strategy_choice") is None
    assert any(s.startswith("auto: a constant world") for s in r.plan.log.skipped)


def test_a_pixels_shared_region_table_leaves_the_image_unbiased():
    # one region table per pixel and pass (built at its first sample, used by all of its
    # samples) changes the density each sample is drawn from, never the expected value:
    # converged renders with and without sharing agree within their noise, block by
    # block, on a curved glossy sphere, its shadow and its silhouette under a sun
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.35)
    world = World(image=sun_sky_image(64, 32, sun_dir=(0.3, 0.5, 0.8), sun_ratio=1e3))
    scene = make_scene([(*uv_sphere(center=(0, 0, 1.0), radius=1.0, rings=16, segments=32), 0),
                        (*plane(size=20), 1)], [glossy, WHITE], world, eye=(0, -4, 1.5),
                       target=(0, 0, 0.6), res=(16, 12))
    images = {}
    for share in (True, False):
        r = render(scene, RenderSettings(samples=512, strategy="regions", regions=64, seed=4,
                                         use_pixel_region_tables=share,
                                         use_visibility_cache=False))
        images[share] = (r.rgba[..., :3].astype(np.float64), r.variance.astype(np.float64))
    (a, va), (b, vb) = images[True], images[False]
    blocks = lambda x: x.reshape(3, 4, 4, 4, 3).sum(axis=(1, 3))       # 4x4-pixel blocks
    z = (blocks(a) - blocks(b)) / np.sqrt(blocks(va) + blocks(vb) + 1e-30)
    assert np.abs(z).max() < 4.5, np.abs(z).max()
    assert abs(a.mean() / b.mean() - 1) < 0.01


@pytest.mark.parametrize("samples", [1, 2, 3, 7, 8, 16, 33, 100])
def test_auto_counts_the_region_tables_the_scheduler_will_build(samples):
    # the cost model's tables per camera sample are the scheduler's passes per sample
    from tessera.core import strategy_choice
    from tessera.core.scheduler import run_passes
    counts = []
    run_passes([(0, 0, 1, 1)], lambda tile, s0, count: counts.append(count), samples=samples,
               time_limit=0, max_pass_samples=8, threads=1)
    assert sum(counts) == samples
    assert strategy_choice.tables_per_sample(samples, 8, True) == pytest.approx(len(counts) / samples)
    assert strategy_choice.tables_per_sample(samples, 8, False) == 1.0


@pytest.mark.parametrize("alpha", [0.0, 0.5])
def test_rays_through_a_hundred_stacked_transparent_planes_stay_finite_and_stop(alpha):
    # a hundred cut-out planes 1 cm apart between the camera and a bright world: camera and
    # shadow rays cross at most MAX_CROSSINGS of them (Cycles' Transparent bounces), so the
    # render ends, every pixel is finite, and the camera sees a surface, not the world
    # behind all hundred (which the fully transparent stack would show if it were unbounded)
    from tessera.core.cutouts import MAX_CROSSINGS
    card = dict(WHITE, name="card", base_color=(0.2, 0.2, 0.2), alpha=alpha)
    parts = [(*plane(size=4, z=-0.01 * i), 0) for i in range(100)]
    scene = make_scene(parts, [card], World(color=np.full(3, 4.0, np.float32)),
                       eye=(0.0, -0.3, 3.0), target=(0.0, 0.0, 0.0), res=(16, 12))
    r = render(scene, RenderSettings(samples=4, strategy="mis", light_samples=2, seed=1,
                                     use_adaptive_sampling=False))
    assert np.isfinite(r.rgba).all() and r.rgba.max() < 1e3
    assert MAX_CROSSINGS < 100
    # the frame's middle looks straight down the stack: every sample there stopped on a
    # card of albedo 0.2, which reflects about 0.8 of this world (the world gives 4.0)
    middle = r.rgba[4:8, 6:10, :3]
    assert (middle < 1.2).all(), middle.max()
