"""The visibility cache (claims 17-19): pre-pass images against brute force, an unbiased
estimator whatever the cache says, sample() against pdf() with visibility weights,
extremes, settings, the on-disk cache and determinism."""
import functools

import numpy as np
import pytest

from support.chi2 import ChiSquareTest, SphericalBins
from support.points import as_sampler, one_point
from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core import rng
from tessera.core.camera import generate_rays
from tessera.core.environment import Environment
from tessera.core.integrator import Renderer
from tessera.core.plan import plan_render
from tessera.core.settings import RenderSettings
from tessera.core.precompute_cache import PrecomputeCache, PrecomputeCacheWarning
from tessera.core.region_plan import build_region_plan
from tessera.core.region_sampler import RegionTechnique
from tessera.core.scene import DIFFUSE, GLOSSY, Materials, World
from tessera.core.shading import ShadingPoints
from tessera.core.strategies import DIMS_PER_TECHNIQUE, estimate, make_strategy
from tessera.core.tracing import Tracer
from tessera.core import visibility_cache as vc
from tessera.core.visibility_prepass import CacheSettings, build_visibility_cache, probe, run_prepass

GROUND = dict(name="ground", kind=DIFFUSE, base_color=(0.8, 0.8, 0.8))
SHINY = dict(name="shiny", kind=GLOSSY, base_color=(0.8, 0.8, 0.8), roughness=0.4)
# the sun stands behind the sphere, so its shadow falls toward the camera, in view
SUN_DIR = (0.3, 0.5, 0.8)
RES = (32, 24)


# -- scenes ---------------------------------------------------------------------------

def occluder_parts():
    return [(*plane(size=20), 0),
            (*uv_sphere(center=(0, 0, 1.1), radius=1.0, rings=16, segments=32), 1)]


def occluder_scene(res=RES, eye=(0, -4, 1.5), sun_ratio=1e3, materials=(GROUND, SHINY)):
    """A diffuse ground and a glossy sphere just above it, under a sky with a sun, seen
    from close by: about 40 % of the light at the cache points is blocked."""
    world = World(image=sun_sky_image(64, 32, sun_dir=SUN_DIR, sun_ratio=sun_ratio))
    return make_scene(occluder_parts(), list(materials), world, eye=eye, target=(0, 0, 0.5),
                      res=res)


@functools.lru_cache(maxsize=None)
def scene_and_tracer():
    scene = occluder_scene()
    return scene, Tracer(scene.positions, scene.extent()), Environment(scene.world)


@functools.lru_cache(maxsize=None)
def prepass(resolution, rays, spacing=8):
    scene, tracer, env = scene_and_tracer()
    return run_prepass(tracer, scene, env, CacheSettings(resolution, rays, spacing))


def box(half=2.0):
    """A closed cube around the origin (12 triangles)."""
    v = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * half
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    idx = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    pos = v[idx].astype(np.float32)
    n = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return pos, np.repeat(n[:, None], 3, axis=1).astype(np.float32)


def settings(**kw):
    base = dict(samples=2, strategy="regions", regions=64, map_res=32, use_precompute_cache=False)
    base.update(kw)
    return RenderSettings(**base)


def camera_hits(scene, tracer, px, py, jitter=None, drop_misses=False):
    """Surface points seen through pixels (like the renderer's primary hits): position,
    geometric normal flipped toward the camera, wo, material id."""
    px, py = np.asarray(px, float), np.asarray(py, float)
    jitter = np.full((px.size, 2), 0.5) if jitter is None else jitter
    o, d = generate_rays(scene.camera, px, py, jitter)
    h = tracer.intersect(o, d)
    if drop_misses:
        o, d, h = o[h.hit], d[h.hit], type(h)(h.prim[h.hit], h.t[h.hit], h.u[h.hit], h.v[h.hit])
    assert h.hit.all()
    c = scene.positions[h.prim].astype(np.float64)
    u, v = h.u.astype(np.float64)[:, None], h.v.astype(np.float64)[:, None]
    p = c[:, 0] * (1 - u - v) + c[:, 1] * u + c[:, 2] * v
    ng = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    ng /= np.linalg.norm(ng, axis=1, keepdims=True)
    ng = np.where(((ng * d).sum(axis=1) > 0)[:, None], -ng, ng)
    return p, ng, -d, scene.material_ids[h.prim]


def with_images(cache, images):
    return vc.VisibilityCache(cache.resolution, cache.position, cache.normal, cache.radius, images)


# -- 1. the pre-pass images against brute force -----------------------------------------

def texel_patch(t, res, s, gen):
    """s*s jittered-stratified directions inside texel t (rows uniform in z, columns in
    phi, as texel_index cuts them)."""
    row, col = divmod(t, res)
    j = gen.random((s, s, 2))
    a = (np.arange(s)[:, None] + j[..., 0]) / s
    b = (np.arange(s)[None, :] + j[..., 1]) / s
    z = 1.0 - 2.0 * (row + a) / res
    phi = 2.0 * np.pi * (col + b) / res
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1).reshape(-1, 3)


def texel_max_height(t, res, normal, s=64):
    """max of d . n over a fine grid that includes the texel's edges."""
    row, col = divmod(t, res)
    z = 1.0 - 2.0 * (row + np.linspace(0, 1, s)) / res
    phi = 2.0 * np.pi * (col + np.linspace(0, 1, s)) / res
    Z, P = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(np.maximum(0.0, 1.0 - Z * Z))
    return float((np.stack([r * np.cos(P), r * np.sin(P), Z], -1) @ normal).max())


def test_texel_helpers_are_consistent():
    for res in (1, 3, 8, 64):
        centres = vc.texel_directions(res)
        np.testing.assert_array_equal(vc.texel_index(centres, res), np.arange(res * res))
    # codes round-trip and 255 means unknown (decoded as 1, i.e. "no information")
    codes = vc.encode(np.array([0.0, 1.0, 3.0, 0.0]), np.array([4.0, 4.0, 3.0, 0.0]))
    np.testing.assert_array_equal(codes, [0, 64, 254, vc.UNKNOWN])
    vis, known = vc.decode(codes)
    np.testing.assert_allclose(vis, [0.0, 64 / 254, 1.0, 1.0], rtol=1e-6)
    np.testing.assert_array_equal(known, [True, True, True, False])


def test_cached_images_match_brute_force_visibility():
    R, K = 4, 4096
    scene, tracer, _ = scene_and_tracer()
    cache = prepass(R, K)
    vis, known = vc.decode(cache.images)
    # rays never go below a point's horizon: texels wholly below are unknown, and a texel
    # is unknown only when very few of the K rays could have fallen into it
    gen = np.random.default_rng(0)
    S = 48
    above = np.zeros((len(cache), R * R))
    for t in range(R * R):
        d = texel_patch(t, R, S, gen)
        above[:, t] = (cache.normal @ d.T > 0).mean(axis=1)
    n_expected = 2.0 * K * above / R ** 2          # rays uniform over the hemisphere
    for i in range(len(cache)):
        for t in range(R * R):
            if above[i, t] == 0 and texel_max_height(t, R, cache.normal[i]) < -0.02:
                assert not known[i, t], (i, t)
    assert np.all(n_expected[~known] < 8), n_expected[~known].max()

    # points with the most occlusion: a few on the sphere, a few on the ground beneath it
    mean_vis = np.where(known, vis, np.nan)
    mean_vis = np.nanmean(mean_vis, axis=1)
    ground = np.nonzero(cache.normal[:, 2] > 0.999)[0]
    sphere = np.nonzero(cache.normal[:, 2] < 0.999)[0]
    chosen = list(ground[np.argsort(mean_vis[ground])[:4]]) + \
        list(sphere[np.argsort(mean_vis[sphere])[:4]])
    checked, partial, dark = 0, 0, 0
    errors, variances = [], []
    for i in chosen:
        p, n = cache.position[i], cache.normal[i]
        origin = p + n * tracer.offset_at(p[None])[0]        # as the pre-pass offsets
        for t in range(R * R):
            if above[i, t] < 0.25:      # mostly below the horizon: few rays, no claim
                continue
            d = texel_patch(t, R, S, gen)
            d = d[d @ n > 0]
            free = ~tracer.occluded(np.repeat(origin[None], len(d), axis=0), d)
            v = free.mean()
            n_c, n_b = n_expected[i, t], len(d)
            # binomial standard errors of both (the pre-pass's lattice does better),
            # plus the code's quantisation and a lattice discrepancy term
            sd = np.sqrt(v * (1 - v) * (1 / n_c + 1 / n_b))
            tol = 4.0 * sd + 1.0 / 254 + 2.0 / n_c
            assert known[i, t], (i, t)
            assert abs(vis[i, t] - v) <= tol, (i, t, vis[i, t], v, tol)
            errors.append(vis[i, t] - v)
            variances.append(sd ** 2)
            checked += 1
            partial += 0.05 < v < 0.95
            dark += v < 0.05
    # the comparison has power: partly and fully occluded texels were among them
    assert checked >= 60 and partial >= 5 and dark >= 5, (checked, partial, dark)
    # and no systematic bias (a shifted origin or a texel off by one would show here):
    # the mean error is within 4 standard errors of the mean, plus half a code step
    bias_tol = 4.0 * np.sqrt(np.sum(variances)) / checked + 0.5 / 254
    assert abs(np.mean(errors)) <= bias_tol, (np.mean(errors), bias_tol)


# -- 2. unbiased whatever the cache says; and it helps -------------------------------------

@functools.lru_cache(maxsize=None)
def occluder_renderer():
    return Renderer(plan_render(occluder_scene(), settings(visibility_resolution=8, visibility_rays=512)))


def point_estimate(renderer, strategy, p, ng, wo, mid, count, seed):
    """Mean and standard error of the direct light at one fixed shading point: the
    strategy's samples, each tested for occlusion by a shadow ray (as the renderer does)."""
    params = renderer.params_table.take(np.full(count, mid)).expand()
    P, N = np.tile(p, (count, 1)), np.tile(ng, (count, 1))
    points = ShadingPoints(P, N, N.copy(), np.tile(wo, (count, 1)), params, np.arange(count))
    keys = rng.stream_keys(seed, np.arange(count), 0)
    u = rng.uniforms(keys, 0, DIMS_PER_TECHNIQUE * len(strategy.techniques))[:, None, :]
    origin = P + N * renderer.tracer.offset_at(P)[:, None]
    total = np.zeros((count, 3))
    for wi, c in estimate(strategy, points, renderer.environment, u):
        wi, c = wi[:, 0], c[:, 0]
        live = c.any(axis=1)
        blocked = np.ones(count, bool)
        blocked[live] = renderer.tracer.occluded(origin[live], wi[live])
        total += np.where(blocked[:, None], 0.0, c)
    lum = total.mean(axis=1)
    return lum.mean(), lum.std() / np.sqrt(count)


# pixels (x, y) of the 32 x 24 view: ground in the sun's shadow, lit ground beside the
# sphere, the glossy sphere's lit top, its underside facing the ground
POINTS = {"shadow": (10, 19), "lit": (28, 18), "top": (24, 2), "underside": (16, 10)}


def test_wrong_caches_cost_variance_never_the_mean():
    r = occluder_renderer()
    regions = r.strategy.techniques[0]
    assert regions.visibility is not None, r.plan.log.skipped
    plan, good = regions.plan, regions.visibility.cache
    tri = plan.tessellation.triangles
    img = good.images
    inverted = np.where(img == vc.UNKNOWN, img, 254 - img.astype(np.int64)).astype(np.uint8)
    perm = np.random.default_rng(1).permutation(len(good))
    caches = {"none": None, "correct": regions.visibility,
              "all occluded": vc.TriangleVisibility(with_images(good, np.zeros_like(img)), tri),
              "all visible": vc.TriangleVisibility(with_images(good, np.full_like(img, 254)), tri),
              "shuffled": vc.TriangleVisibility(with_images(good, img[perm]), tri),
              "inverted": vc.TriangleVisibility(with_images(good, inverted), tri)}
    scene = r.scene
    xs, ys = zip(*POINTS.values())
    p, ng, wo, mid = camera_hits(scene, r.tracer, xs, ys)
    assert ng[0, 2] > 0.99 and ng[3, 2] < 0       # ground; the sphere's lower half
    count = 20_000
    results = {}
    for k, (name, tv) in enumerate(caches.items()):
        s = make_strategy("regions", r.environment, r.settings,
                          region_plan=plan, visibility=tv)
        results[name] = [point_estimate(r, s, p[i], ng[i], wo[i], mid[i], count, seed=11 + k)
                         for i in range(len(POINTS))]
    ref = results["none"]
    for name, res in results.items():
        for (m, se), (m0, se0), where in zip(res, ref, POINTS):
            assert abs(m - m0) <= 4.0 * np.hypot(se, se0) + 1e-3 * abs(m0), (name, where, m, m0, se, se0)
    # the cache exists for points like the sphere's underside (it sees mostly ground)
    # and the ground in the sun's shadow: fewer samples wasted on blocked directions
    gain = {where: (ref[i][1] / results["correct"][i][1]) ** 2 for i, where in enumerate(POINTS)}
    assert gain["underside"] > 1.8, gain
    assert gain["shadow"] > 1.15, gain


def test_a_uniform_cache_changes_no_density():
    # all-occluded or all-visible images scale every triangle alike: the cdf is the one
    # without a cache (the floor scales with the total), up to float32 rounding
    r = occluder_renderer()
    regions = r.strategy.techniques[0]
    plan, good = regions.plan, regions.visibility.cache
    p, ng, wo, mid = camera_hits(r.scene, r.tracer, np.arange(0, 32, 3), np.full(11, 14))
    params = r.params_table.take(mid).expand()

    def cdf(tv):
        tech = RegionTechnique(plan, visibility=tv)
        points = ShadingPoints(p, ng, ng.copy(), wo, params, np.arange(len(p)))
        tech.prepare(points)
        return points.scratch[tech]["cdf"]

    base = cdf(None)
    for code in (0, 254):
        tv = vc.TriangleVisibility(with_images(good, np.full_like(good.images, code)),
                                   plan.tessellation.triangles)
        np.testing.assert_allclose(cdf(tv), base, atol=1e-6)
    # while the real cache does change it
    assert np.abs(cdf(regions.visibility) - base).max() > 0.05


# -- 3. sample() against pdf() with visibility weights -------------------------------------

NORMAL = np.array([0.5, 0.1, 0.86]) / np.linalg.norm([0.5, 0.1, 0.86])


@functools.lru_cache(maxsize=None)
def soft_sun_plan(regions, kind, rough):
    env = Environment(World(image=sun_sky_image(128, 64, sun_dir=(0.2, 0.5, 0.8), sun_ratio=30)))
    mats = Materials.from_list([dict(kind=kind, roughness=rough, base_color=(0.8, 0.6, 0.4))])
    plan = build_region_plan(env, mats, np.zeros(1, np.int64), regions, 32,
                                PrecomputeCache(enabled=False))
    return plan


def half_dark_cache(res=8):
    """One cache point at the origin whose image is black for azimuths in [0, pi)."""
    col = np.arange(res * res) % res
    image = np.where(col < res // 2, 0, 254).astype(np.uint8)
    return vc.VisibilityCache(res, [[0, 0, 0]], [NORMAL], [1.0], image[None])


def real_cache_point():
    """The cache point of the occluder scene whose triangle factors vary the most."""
    cache = prepass(8, 1024)
    tri = soft_sun_plan(64, DIFFUSE, 1.0).tessellation.triangles
    f = vc.TriangleVisibility(cache, tri).factors(cache.position, cache.normal)
    i = int(np.argmax(f.max(axis=1) / f.min(axis=1) + (f < 0.3).mean(axis=1)))
    scene, _, _ = scene_and_tracer()
    eye = np.asarray(scene.camera.matrix_world)[:3, 3]
    return cache, cache.position[i], cache.normal[i], eye - cache.position[i]


LOBES = [("diffuse", DIFFUSE, 1.0), ("glossy-0.3", GLOSSY, 0.3)]


@pytest.mark.parametrize("regions", [8, 64])
@pytest.mark.parametrize("lobe", LOBES, ids=[x[0] for x in LOBES])
@pytest.mark.parametrize("which", ["synthetic", "real"])
def test_visibility_weighted_sampler_chi2(which, lobe, regions, tmp_path):
    _, kind, rough = lobe
    if which == "synthetic":
        cache, position, normal = half_dark_cache(), np.zeros(3), NORMAL
        wo = (-0.5, 0.2, 0.84) if kind == GLOSSY else (0.3, 0.2, 0.93)
    else:
        cache, position, normal, wo = real_cache_point()
    plan = soft_sun_plan(regions, kind, rough)
    tv = vc.TriangleVisibility(cache, plan.tessellation.triangles)
    point = one_point(kind, rough, normal, wo, position=position)
    f = tv.factors(point.position, point.ng)[0]
    up = (plan.tessellation.triangles @ normal > 0).any(axis=1)
    # the factors vary strongly over the visible triangles
    assert f[up].min() < 0.35 and f[up].max() > 2.5 * f[up].min(), (f[up].min(), f[up].max())
    tech = RegionTechnique(plan, narrow_lobe_ratio=0.0, visibility=tv)
    tech.prepare(point)
    assert tech.active(point)[0]
    sample, pdf = as_sampler(tech, point)
    res = ChiSquareTest(SphericalBins(normal, sub=16), sample, pdf, n_samples=150_000)
    res.check(1e-3, out_dir=tmp_path)
    assert abs(res.pdf_integral - 1.0) < 3e-3, str(res)
    # claim 17 exactly: against no cache, each triangle's probability is scaled by its
    # factor (up to renormalisation, and where the small solid-angle floor is negligible)
    plain = RegionTechnique(plan, narrow_lobe_ratio=0.0)
    plain.prepare(point)
    p0, p1 = plain.triangle_probabilities(point)[0], tech.triangle_probabilities(point)[0]
    sel = up & (p0 > 2e-3) & (f > 0.2)
    assert sel.sum() >= 2
    ratio = p1[sel] / (p0[sel] * f[sel])
    assert ratio.max() / ratio.min() < 1.05, ratio
    dark = up & (f < 0.35)
    assert p1[dark].sum() / p0[dark].sum() < 0.7 * p1[sel].sum() / p0[sel].sum()


def test_triangle_factors_are_floored_blends():
    cache = half_dark_cache()
    tri = soft_sun_plan(64, DIFFUSE, 1.0).tessellation.triangles
    tv = vc.TriangleVisibility(cache, tri)
    np.testing.assert_allclose(np.asarray(tv.overlap.sum(axis=1)).ravel(), 1.0, rtol=1e-12)
    f = tv.factors(np.zeros((1, 3)), NORMAL[None])[0]
    assert f.min() >= vc.VISIBILITY_FLOOR - 1e-6 and f.max() <= 1.0 + 1e-6
    # far away, or with a normal that disagrees: no cache point counts, factors are 1
    np.testing.assert_array_equal(tv.factors(np.array([[5.0, 0, 0]]), NORMAL[None]), 1.0)
    np.testing.assert_array_equal(tv.factors(np.zeros((1, 3)), -NORMAL[None]), 1.0)
    # the blend of a point between two cache points lies between their images
    two = vc.VisibilityCache(1, [[0, 0, 0], [0.2, 0, 0]], [[0, 0, 1]] * 2, [1.0, 1.0],
                             np.array([[0], [254]], np.uint8))
    b, seen = two.blend(np.array([[0.1, 0, 0], [0.0, 0, 0]]), np.array([[0, 0, 1.0]] * 2))
    assert seen.all() and b[0, 0] == pytest.approx(0.5, abs=1e-6) and 0 < b[1, 0] < 0.5


# -- 4. extremes ----------------------------------------------------------------------

def test_a_closed_box_blocks_every_ray_and_renders_black():
    world = World(image=sun_sky_image(64, 32, sun_dir=SUN_DIR, sun_ratio=1e3))
    scene = make_scene([(*box(), 0)], [GROUND], world, eye=(0, -0.5, 0.2), target=(0.5, 1, 0),
                       res=(16, 12))
    r = Renderer(plan_render(scene, settings(visibility_spacing=4)))
    report = r.plan.precompute["visibility"]
    assert report["dropped"] is None and report["points"] > 0
    assert report["occluded_share"] > 0.999, report
    images = r.strategy.techniques[0].visibility.cache.images
    known = images != vc.UNKNOWN
    assert known.any() and np.all(images[known] == 0)
    res = r.render()
    assert res.stats.precompute["visibility"]["occluded_share"] == report["occluded_share"]
    assert any(s.startswith("visibility cache:") for s in res.stats.built)
    assert np.isfinite(res.rgba).all()
    # the world is the only light and the box hides it
    assert res.rgba[..., :3].max() < 1e-6


def test_a_sky_beyond_float32_still_measures_the_blocked_share():
    # radiance x strength overflows to inf: the probe must not turn that into NaN (and
    # then into "nothing blocked", which would drop the cache of a closed box)
    world = World(image=np.full((16, 32, 3), 3e38, np.float32), strength=4.0)
    scene = make_scene([(*box(), 0)], [GROUND], world, eye=(0, -0.5, 0.2), target=(0.5, 1, 0),
                       res=(16, 12))
    tracer, env = Tracer(scene.positions, scene.extent()), Environment(scene.world)
    found = probe(tracer, scene, env, CacheSettings(4, 16, 4))
    assert found["coarse_points"] > 0 and found["occluded_share"] > 0.999, found


def test_open_sky_drops_the_cache_and_says_why():
    world = World(image=sun_sky_image(64, 32, sun_dir=SUN_DIR, sun_ratio=1e3))
    scene = make_scene([(*plane(size=20), 0)], [GROUND], world, res=(16, 12))
    r = Renderer(plan_render(scene, settings(visibility_spacing=4)))
    report = r.plan.precompute["visibility"]
    # dropped after the probe, before any image is cast
    assert report["coarse_points"] > 0 and report["points"] == 0, report
    assert report["occluded_share"] < 1e-3, report
    assert report["dropped"]
    assert r.strategy.techniques[0].visibility is None
    res = r.render()
    assert any(s.startswith("visibility cache: dropped") for s in res.stats.skipped)
    assert res.stats.precompute["visibility"]["dropped"] == report["dropped"]
    assert np.isfinite(res.rgba).all()


@pytest.mark.parametrize("kw", [dict(visibility_resolution=1), dict(visibility_resolution=vc.MAX_RES),
                                dict(visibility_rays=1, visibility_spacing=1), dict(visibility_spacing=1)],
                         ids=["res-1", "res-64", "one-ray", "spacing-1"])
def test_extreme_cache_settings_render_finite_images(kw):
    scene = occluder_scene(res=(16, 12))
    kw = dict(dict(visibility_spacing=2), **kw)
    r = Renderer(plan_render(scene, settings(**kw)))
    report = r.plan.precompute["visibility"]
    assert report["dropped"] is None, report      # the cache is in use
    cache = r.strategy.techniques[0].visibility.cache
    assert cache.images.shape == (report["points"], report["resolution"] ** 2)
    if kw.get("visibility_rays") == 1:
        # one ray per point: exactly one known texel each
        np.testing.assert_array_equal((cache.images != vc.UNKNOWN).sum(axis=1), 1)
    if kw["visibility_spacing"] == 1:
        # a point per pixel that sees a surface, and nothing left to refine
        ys, xs = np.mgrid[0:12, 0:16]
        o, d = generate_rays(scene.camera, xs.ravel() + 0.5, ys.ravel() + 0.5, np.zeros((192, 2)))
        seen = int(r.tracer.intersect(o, d).hit.sum())
        assert 100 < seen < 192
        assert report["refined_cells"] == 0
        assert report["points"] == report["coarse_points"] == seen
    res = r.render()
    assert np.isfinite(res.rgba).all() and (res.rgba[..., :3] >= 0).all()
    assert 0.05 < res.rgba[..., :3].mean() < 50


def test_one_triangle_and_the_world_alone():
    world = World(image=sun_sky_image(64, 32, sun_dir=SUN_DIR, sun_ratio=1e3))
    # one triangle cannot shadow itself: the pre-pass runs and drops the cache
    one = plane(size=20)
    scene = make_scene([(one[0][:1], one[1][:1], 0)], [GROUND], world, res=(16, 12))
    r = Renderer(plan_render(scene, settings(visibility_spacing=2)))
    report = r.plan.precompute["visibility"]
    assert report["coarse_points"] > 0 and report["points"] == 0
    assert report["occluded_share"] == 0.0 and report["dropped"]
    assert np.isfinite(r.render().rgba).all()
    # the camera looks up at the sky, the ground is behind it: no cache points
    scene = make_scene([(*plane(size=20), 0)], [GROUND], world, eye=(0, 0, 1), target=(0, 0.5, 5),
                       res=(16, 12))
    r = Renderer(plan_render(scene, settings()))
    assert r.strategy.name == "regions"
    report = r.plan.precompute["visibility"]
    assert report["points"] == 0 and "no surface" in report["dropped"]
    res = r.render()
    assert np.isfinite(res.rgba).all() and res.stats.rays["shadow_rays"] == 0
    # no triangles at all: no regions, no pre-pass; and the pre-pass itself copes
    scene = make_scene([], [], world, res=(16, 12))
    r = Renderer(plan_render(scene, settings()))
    assert r.strategy.name == "env" and "visibility" not in r.plan.precompute
    assert not any("visibility cache" in s for s in r.plan.log.built)
    assert np.isfinite(r.render().rgba).all()
    cache, report = build_visibility_cache(Tracer(scene.positions, scene.extent()), scene,
                                           Environment(world), CacheSettings(),
                                           PrecomputeCache(enabled=False))
    assert cache is None and report["points"] == 0 and report["dropped"]


def test_the_cache_is_skipped_when_off_or_useless():
    scene = occluder_scene(res=(16, 12))
    r = Renderer(plan_render(scene, settings(use_visibility_cache=False)))
    assert "visibility" not in r.plan.precompute and r.strategy.techniques[0].visibility is None
    assert any("turned off" in s for s in r.plan.log.skipped)
    # a mirror uses no region weights: no pre-pass for it
    mirror = dict(name="m", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.0)
    scene = occluder_scene(res=(16, 12), materials=(mirror, mirror))
    r = Renderer(plan_render(scene, settings()))
    assert "visibility" not in r.plan.precompute
    assert any("no lobe uses the region weights" in s for s in r.plan.log.skipped)


# -- 5. settings ----------------------------------------------------------------------

@pytest.mark.parametrize("kw", [dict(visibility_resolution=0), dict(visibility_resolution=65), dict(visibility_rays=0),
                                dict(visibility_rays=16385), dict(visibility_spacing=0),
                                dict(visibility_spacing=257)])
def test_bad_cache_settings_are_refused(kw):
    with pytest.raises(ValueError):
        RenderSettings(**kw).validate()


def test_edge_cache_settings_are_accepted():
    for kw in (dict(visibility_resolution=1), dict(visibility_resolution=64), dict(visibility_rays=1), dict(visibility_spacing=1)):
        RenderSettings(**kw).validate()


# -- 6. the on-disk cache -------------------------------------------------------------

def test_the_prepass_is_read_back_and_keyed_by_what_it_depends_on(tmp_path):
    def build(scene, **kw):
        r = Renderer(plan_render(scene, settings(use_precompute_cache=True, precompute_cache_dir=str(tmp_path), **kw)))
        return r, r.plan.precompute["visibility"]

    scene = occluder_scene(res=(16, 12))
    first, rep1 = build(scene, visibility_spacing=4)
    second, rep2 = build(scene, visibility_spacing=4)
    assert not rep1["cache_hit"] and rep2["cache_hit"]
    assert len(list(tmp_path.glob("visibility-*.npz"))) == 1
    c1 = first.strategy.techniques[0].visibility.cache
    c2 = second.strategy.techniques[0].visibility.cache
    for name in ("images", "position", "radius"):
        np.testing.assert_array_equal(getattr(c1, name), getattr(c2, name))
    # (normals are stored as float32)
    np.testing.assert_allclose(c1.normal, c2.normal, atol=1e-6)
    for k in ("points", "coarse_points", "refined_cells", "spacing_px", "rays", "occluded_share"):
        assert rep1[k] == rep2[k], k
    assert any("read from the precompute cache" in s for s in second.plan.log.built)
    # materials don't change what is visible: still a hit
    other_mats = occluder_scene(res=(16, 12), materials=(SHINY, GROUND))
    assert build(other_mats, visibility_spacing=4)[1]["cache_hit"]
    # nor does the world: only the probe (re-run every time) depends on it
    dimmer = occluder_scene(res=(16, 12), sun_ratio=1e2)
    rep = build(dimmer, visibility_spacing=4)[1]
    assert rep["cache_hit"] and rep["occluded_share"] != rep1["occluded_share"]
    # a moved camera, a moved triangle, other settings: misses
    moved_camera = occluder_scene(res=(16, 12), eye=(0.5, -4, 1.5))
    moved = occluder_scene(res=(16, 12))
    moved.positions = moved.positions.copy()
    moved.positions[-1] += np.float32(0.05)
    for s, kw in ((moved_camera, {}), (moved, {}), (scene, dict(visibility_rays=128))):
        assert not build(s, visibility_spacing=4, **kw)[1]["cache_hit"]


def test_an_unusable_entry_is_rebuilt(tmp_path):
    scene = occluder_scene(res=(16, 12))
    st = settings(use_precompute_cache=True, precompute_cache_dir=str(tmp_path), visibility_spacing=4)
    first = Renderer(plan_render(scene, st))
    [entry] = tmp_path.glob("visibility-*.npz")
    with np.load(entry) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["images"] = arrays["images"][:, :-1]        # a layout that does not fit
    with open(entry, "wb") as f:
        np.savez(f, **arrays)
    with pytest.warns(PrecomputeCacheWarning, match="checksum|unusable"):
        again = Renderer(plan_render(scene, st))
    assert not again.plan.precompute["visibility"]["cache_hit"]
    np.testing.assert_array_equal(first.strategy.techniques[0].visibility.cache.images,
                                  again.strategy.techniques[0].visibility.cache.images)
    # and the rebuilt entry is good again
    assert Renderer(plan_render(scene, st)).plan.precompute["visibility"]["cache_hit"]


def test_a_rebuilt_entry_renders_what_a_cold_build_renders(tmp_path):
    scene = occluder_scene(res=(24, 18))
    st = settings(samples=2, seed=3, use_precompute_cache=True, precompute_cache_dir=str(tmp_path),
                  visibility_spacing=4)
    cold = Renderer(plan_render(scene, st))
    [entry] = tmp_path.glob("visibility-*.npz")
    with np.load(entry) as npz:
        arrays = {k: npz[k] for k in npz.files}
    arrays["images"] = arrays["images"][:, :-1]
    with open(entry, "wb") as f:
        np.savez(f, **arrays)
    with pytest.warns(PrecomputeCacheWarning, match="checksum|unusable"):
        rebuilt = Renderer(plan_render(scene, st))
    warm = Renderer(plan_render(scene, st))
    assert warm.plan.precompute["visibility"]["cache_hit"]
    image = cold.render().rgba
    # the same shot, the same seed: the same image whatever state the disk cache was in
    assert np.array_equal(image, warm.render().rgba)
    assert np.array_equal(image, rebuilt.render().rgba)


# -- 7. determinism -------------------------------------------------------------------

@pytest.mark.parametrize("regions", [64, 1024], ids=["table", "images"])
def test_factors_do_not_depend_on_the_batch_or_the_thread(regions):
    scene, tracer, _ = scene_and_tracer()
    cache = prepass(8, 256)
    tv = vc.TriangleVisibility(cache, soft_sun_plan(regions, DIFFUSE, 1.0).tessellation.triangles)
    # few triangles blend a per-point table, many blend the images: test both routes
    assert (tv._table is not None) == (regions == 64)
    gen = np.random.default_rng(3)
    n = 257
    p, ng, _, _ = camera_hits(scene, tracer, gen.integers(0, RES[0], n), gen.integers(0, RES[1], n),
                              gen.random((n, 2)), drop_misses=True)
    n = len(p)
    assert n > 200
    full = tv.factors(p, ng)
    assert (full < 0.9).any()             # some points are shadowed
    for idx in (np.arange(1), np.arange(5, 6), np.arange(3, 200, 7), np.arange(n)[::-1],
                gen.permutation(n)[:31], np.arange(100, n)):
        np.testing.assert_array_equal(tv.factors(p[idx], ng[idx]), full[idx])
    for i in (0, 17, n - 1):
        np.testing.assert_array_equal(tv.factors(p[i:i + 1], ng[i:i + 1])[0], full[i])
    # tile threads query one cache at once
    import concurrent.futures
    parts = np.array_split(np.arange(n), 8)
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        out = list(pool.map(lambda idx: tv.factors(p[idx], ng[idx]), parts))
    np.testing.assert_array_equal(np.concatenate(out), full)


def test_an_empty_cache_leaves_the_weights_alone_and_bad_caches_are_refused():
    tri = soft_sun_plan(8, DIFFUSE, 1.0).tessellation.triangles
    empty = vc.VisibilityCache(4, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                               np.zeros((0, 16), np.uint8))
    p = np.array([[0.0, 0, 0], [1.0, 2, 3]])
    n = np.array([[0.0, 0, 1], [1.0, 0, 0]])
    np.testing.assert_array_equal(vc.TriangleVisibility(empty, tri).factors(p, n), 1.0)
    blend, covered = empty.blend(p, n)
    assert np.all(blend == 1.0) and not covered.any()
    one = dict(resolution=4, position=[[0.0, 0, 0]], normal=[[0.0, 0, 1]], radius=[1.0],
               images=np.zeros((1, 16), np.uint8))
    for bad in (dict(radius=[0.0]), dict(radius=[-1.0]), dict(normal=[[0.0, 0, 2]]),
                dict(position=[[np.nan, 0, 0]]), dict(radius=[1.0, 2.0])):
        with pytest.raises(ValueError):
            vc.VisibilityCache(**{**one, **bad})
    for floor in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError):
            vc.TriangleVisibility(vc.VisibilityCache(**one), tri, floor=floor)


@pytest.mark.parametrize("regions", [8, 1024])
def test_factors_are_the_floored_triangle_means_of_the_blend(regions):
    # the documented formula, from the public blend and overlap, whichever way factors()
    # computes it (few triangles and many take different routes)
    scene, tracer, _ = scene_and_tracer()
    cache = prepass(8, 256)
    tv = vc.TriangleVisibility(cache, soft_sun_plan(regions, DIFFUSE, 1.0).tessellation.triangles)
    gen = np.random.default_rng(4)
    p, ng, _, _ = camera_hits(scene, tracer, gen.integers(0, RES[0], 120),
                              gen.integers(0, RES[1], 120), gen.random((120, 2)), drop_misses=True)
    p = np.concatenate([p, [[50.0, 50.0, 0.0]]])            # far from every cache point
    ng = np.concatenate([ng, [[0.0, 0.0, 1.0]]])
    blend, covered = cache.blend(p, ng)
    assert covered[:-1].all() and not covered[-1]
    v = np.clip(np.asarray(tv.overlap @ blend.astype(np.float64).T).T, 0.0, 1.0)
    expected = tv.floor + (1.0 - tv.floor) * v
    expected[~covered] = 1.0
    np.testing.assert_allclose(tv.factors(p, ng), expected, atol=1e-5)


def test_renders_with_the_cache_are_the_same_for_any_tile_size_and_thread_count():
    scene = occluder_scene(res=(24, 18))

    def run(**kw):
        r = Renderer(plan_render(scene, settings(samples=3, seed=5, visibility_spacing=4, **kw)))
        return r, r.render().rgba

    r, base = run(tile_size=64, threads=1)
    assert r.strategy.techniques[0].visibility is not None
    for tile, threads in ((7, 2), (16, 1), (5, 2)):
        assert np.array_equal(base, run(tile_size=tile, threads=threads)[1]), (tile, threads)
    # the cache does change the image (same seed, other weights)
    assert not np.array_equal(base, run(use_visibility_cache=False)[1])


class _NoRays(Tracer):
    """A tracer that refuses to trace: what a render reads from the cache casts nothing."""
    def intersect(self, *a, **k):
        raise AssertionError("a ray was traced")

    occluded = intersect


@pytest.mark.parametrize("sun_ratio, kept", [(1e3, True), (1.0, False)], ids=["kept", "dropped"])
def test_the_probe_is_read_back_from_the_precompute_cache(tmp_path, sun_ratio, kept):
    # an open plane under a bright sun: the probe drops the cache; the occluder keeps it
    world = World(image=sun_sky_image(64, 32, sun_dir=SUN_DIR, sun_ratio=sun_ratio))
    scene = (occluder_scene(res=(16, 12), sun_ratio=sun_ratio) if kept else
             make_scene([(*plane(size=20), 0)], [GROUND], world, res=(16, 12)))
    st, disk = CacheSettings(4, 16, 4), PrecomputeCache(tmp_path)
    env = Environment(scene.world)
    first, built = build_visibility_cache(Tracer(scene.positions, scene.extent()), scene, env,
                                          st, disk)
    assert (first is not None) == kept and not built["probe_cache_hit"]
    again = PrecomputeCache(tmp_path)
    second, read = build_visibility_cache(_NoRays(scene.positions, scene.extent()), scene, env,
                                          st, again)
    assert read["probe_cache_hit"] and read["cache_hit"] == kept
    for k in ("occluded_share", "coarse_points", "spacing_px", "dropped", "points"):
        assert read[k] == built[k], k
    # another world (here the sun moved) is probed again
    moved = Environment(World(image=sun_sky_image(64, 32, sun_dir=(-0.3, 0.5, 0.8),
                                                  sun_ratio=sun_ratio)))
    _, other = build_visibility_cache(Tracer(scene.positions, scene.extent()), scene, moved,
                                      st, again)
    assert not other["probe_cache_hit"]
