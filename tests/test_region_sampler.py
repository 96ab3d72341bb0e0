"""The region sampler (claims 6-16, 20): sample() against pdf(), weights, horizon, extremes."""
import functools
import dataclasses

import numpy as np
import pytest
from support.chi2 import ChiSquareTest, DiscreteBins, SphericalBins
from support.points import as_sampler, one_point
from support.scenes import sun_sky_image
from tessera.core import brdf
from tessera.core.environment import Environment
from tessera.core.precompute_cache import PrecomputeCache
from tessera.core.region_plan import build_region_plan, lobes_in_use
from tessera.core.region_sampler import RegionTechnique, _count_at_or_below
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, Materials, World
from tessera.core.shading import ShadingPoints
from tessera.core import spherical_triangle as sph

SUN = np.array([0.2, 0.5, 0.8]) / np.linalg.norm([0.2, 0.5, 0.8])


@functools.lru_cache(maxsize=None)
def environment(name: str) -> Environment:
    if name == "sun":
        return Environment(World(image=sun_sky_image(128, 64, sun_dir=tuple(SUN), sun_ratio=1e4)))
    if name == "soft-sun":   # a sun the lat-long chi-square bins can still integrate
        return Environment(World(image=sun_sky_image(128, 64, sun_dir=tuple(SUN), sun_ratio=30)))
    if name == "sky":
        img = (0.3 + np.random.default_rng(5).random((32, 64, 3)) * 2).astype(np.float32)
        return Environment(World(image=img))
    if name == "tiny":       # fewer pixels than triangles
        img = (0.5 + np.random.default_rng(6).random((4, 8, 3))).astype(np.float32)
        return Environment(World(image=img))
    if name == "black":
        return Environment(World(image=np.zeros((16, 32, 3), np.float32)))
    if name == "one-pixel":
        img = np.zeros((32, 64, 3), np.float32)
        img[9, 40] = 1e5
        return Environment(World(image=img))
    raise KeyError(name)


@functools.lru_cache(maxsize=None)
def plan_for(env_name: str, regions: int, kind: int, rough: float, map_res: int = 32):
    mats = Materials.from_list([dict(kind=kind, roughness=rough, base_color=(0.8, 0.6, 0.4))])
    plan = build_region_plan(environment(env_name), mats, np.zeros(1, np.int64), regions,
                                map_res, PrecomputeCache(enabled=False))
    return plan


LOBES = [("diffuse", DIFFUSE, 1.0, (0.3, 0.2, 0.93)), ("glossy-0.3", GLOSSY, 0.3, (-0.5, 0.2, 0.84))]
MORE_LOBES = [("glossy-0.2", GLOSSY, 0.2, (-0.5, 0.2, 0.84)), ("glossy-0.8", GLOSSY, 0.8, (0.9, 0.1, 0.3))]
NORMAL = np.array([0.5, 0.1, 0.86]) / np.linalg.norm([0.5, 0.1, 0.86])


@pytest.mark.parametrize("regions", [1, 8, 64, 1024])
@pytest.mark.parametrize("split", [True, False], ids=["split", "whole"])
@pytest.mark.parametrize("lobe", LOBES, ids=[c[0] for c in LOBES])
def test_region_sampler_chi2(regions, split, lobe, tmp_path):
    _, kind, rough, wo = lobe
    # bins of a lat-long grid about the normal: checks the density inside triangles too
    # (a 10^4 sun's pixel-sized triangles are too small for these bins' integration: the
    # exact per-triangle test below covers that case)
    # narrow_lobe_ratio 0: the glossy weights are sampled even where the default would
    # leave a lobe this much narrower than an octant to BSDF sampling (M = 1, 8)
    tech = RegionTechnique(plan_for("soft-sun", regions, kind, rough), horizon_split=split,
                           narrow_lobe_ratio=0.0)
    sample, pdf = as_sampler(tech, one_point(kind, rough, NORMAL, wo))
    res = ChiSquareTest(SphericalBins(NORMAL, sub=24), sample, pdf, n_samples=200_000)
    res.check(1e-3, out_dir=tmp_path)
    assert abs(res.pdf_integral - 1.0) < 2e-3, str(res)


@pytest.mark.parametrize("regions", [64, 1024])
@pytest.mark.parametrize("lobe", MORE_LOBES, ids=[c[0] for c in MORE_LOBES])
def test_region_sampler_chi2_sharp_and_rough_lobes(regions, lobe, tmp_path):
    _, kind, rough, wo = lobe
    # map resolution 64 resolves alpha down to 2/64 (roughness 0.18); narrow_lobe_ratio 0, as
    # above: by default roughness 0.2 at M = 64 is left to BSDF sampling, and a technique that
    # samples nothing has no chi-square to pass
    tech = RegionTechnique(plan_for("soft-sun", regions, kind, rough, map_res=64),
                           narrow_lobe_ratio=0.0)
    assert tech.plan.glossy
    points = one_point(kind, rough, NORMAL, wo)
    sample, pdf = as_sampler(tech, points)
    assert tech.active(points)[0]
    ChiSquareTest(SphericalBins(NORMAL, sub=24), sample, pdf,
                  n_samples=200_000).check(1e-3, out_dir=tmp_path)


def mixed_points(count=40, seed=4):
    """Different points in one batch: diffuse, glossy at several roughnesses (between the
    plan's levels too), Principled; random normals and views."""
    rng_ = np.random.default_rng(seed)
    n = rng_.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    wo = n + 0.8 * rng_.normal(size=(count, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    kind = rng_.choice([DIFFUSE, GLOSSY, PRINCIPLED], size=count)
    rough = rng_.choice([0.1, 0.3, 0.45, 0.7], size=count)
    p = brdf.SurfaceParams(kind=kind[:, None], base_color=np.full((count, 1, 3), 0.7),
                           roughness=rough[:, None], metallic=np.zeros((count, 1)),
                           ior=np.full((count, 1), 1.5))
    return ShadingPoints(np.zeros((count, 3)), n, n, wo, p, np.arange(count))


@functools.lru_cache(maxsize=None)
def mixed_plan():
    mats = Materials.from_list([dict(kind=DIFFUSE), dict(kind=GLOSSY, roughness=0.1),
                                dict(kind=GLOSSY, roughness=0.7), dict(kind=PRINCIPLED, roughness=0.3)])
    plan = build_region_plan(environment("sun"), mats, np.arange(4), 200, 32,
                                PrecomputeCache(enabled=False))
    return plan


def test_every_point_of_a_batch_gets_what_it_would_get_alone():
    plan = mixed_plan()
    # roughness 0.1 is sharper than 32-row maps resolve: no map, those points go to MIS
    assert plan.diffuse is not None and len(plan.glossy) == 2
    tech = RegionTechnique(plan)
    batch = mixed_points()
    tech.prepare(batch)
    u = np.random.default_rng(9).random((len(batch), 5, 2))
    together = tech.sample(batch, u)
    p_together = tech.pdf(batch, together.wi)
    for i in (0, 7, 13, 21, 39):
        alone = ShadingPoints(batch.position[i:i + 1], batch.ng[i:i + 1], batch.ns[i:i + 1],
                              batch.wo[i:i + 1], batch.params.take(slice(i, i + 1)),
                              np.zeros(1, int))
        tech.prepare(alone)
        np.testing.assert_array_equal(points_cdf(tech, alone)[0], points_cdf(tech, batch)[i])
        s = tech.sample(alone, u[i:i + 1])
        np.testing.assert_array_equal(s.wi[0], together.wi[i])
        np.testing.assert_array_equal(s.pdf[0], together.pdf[i])
    np.testing.assert_allclose(together.pdf, p_together, rtol=1e-9)


def points_cdf(tech, points):
    return points.scratch[tech]["cdf"]


def test_mixed_batch_chi2_per_point(tmp_path):
    tech = RegionTechnique(mixed_plan())
    batch = mixed_points(count=8, seed=11)
    checked = 0
    for i in range(len(batch)):
        point = ShadingPoints(batch.position[i:i + 1], batch.ng[i:i + 1], batch.ns[i:i + 1],
                              batch.wo[i:i + 1], batch.params.take(slice(i, i + 1)),
                              np.zeros(1, int))
        tech.prepare(point)
        if tech.active(point)[0]:
            triangle_chi2(tech, point, n_samples=100_000, name=f"point-{i}").check(
                1e-3, out_dir=tmp_path)
            checked += 1
        else:
            assert np.all(tech.sample(point, np.full((1, 4, 2), 0.5)).pdf == 0)
    assert checked >= 4


def test_a_zero_shading_normal_uses_the_bsdf_normal():
    # the BSDF falls back to +Z for a zero normal; the regions' horizon must be the same
    tech = RegionTechnique(plan_for("sky", 64, DIFFUSE, 1.0))
    zero = one_point(DIFFUSE, 1.0, (0, 0, 1), (0.3, 0.2, 0.93))
    zero.ns = np.zeros((1, 3))
    up = one_point(DIFFUSE, 1.0, (0, 0, 1), (0.3, 0.2, 0.93))
    for points in (zero, up):
        tech.prepare(points)
    np.testing.assert_array_equal(points_cdf(tech, zero), points_cdf(tech, up))
    d = np.random.default_rng(2).normal(size=(1, 1000, 3))
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    np.testing.assert_array_equal(tech.pdf(zero, d), tech.pdf(up, d))


def triangle_chi2(tech, points, n_samples=300_000, seed=7, name=None):
    """ChiSquareTest of the triangles sample() lands in against the triangle probabilities:
    the bins are the tessellation's own triangles, so expectations are exact (and a sample in a
    triangle of probability 0 fails it by itself)."""
    tech.prepare(points)

    def sample(u):
        s = tech.sample(points, u[None])
        assert np.all(s.pdf > 0)
        np.testing.assert_allclose(s.pdf, tech.pdf(points, s.wi), rtol=1e-9)
        return s.wi[0]
    bins = DiscreteBins(tech.triangle_probabilities(points)[0], locate=tech.tess.locate)
    return ChiSquareTest(bins, sample, n_samples=n_samples, seed=seed, name=name)


@pytest.mark.parametrize("regions", [1, 8, 64, 1024])
@pytest.mark.parametrize("split", [True, False], ids=["split", "whole"])
@pytest.mark.parametrize("lobe", LOBES, ids=[c[0] for c in LOBES])
def test_triangle_frequencies_match_their_probabilities(regions, split, lobe, tmp_path):
    # under a 10^4 sun: checks the choice of triangle, the clipping and point location
    _, kind, rough, wo = lobe
    tech = RegionTechnique(plan_for("sun", regions, kind, rough), horizon_split=split,
                           narrow_lobe_ratio=0.0)
    triangle_chi2(tech, one_point(kind, rough, NORMAL, wo)).check(1e-3, out_dir=tmp_path)
    if kind == GLOSSY and regions <= 8:
        # by default a lobe far narrower than an octant is left to BSDF sampling
        default = RegionTechnique(plan_for("sun", regions, kind, rough), horizon_split=split)
        assert not default.active(one_point(kind, rough, NORMAL, wo))[0]


@pytest.mark.parametrize("regions", [1, 8, 256])
@pytest.mark.parametrize("split", [True, False], ids=["split", "whole"])
def test_pdf_integrates_to_one(regions, split):
    tech = RegionTechnique(plan_for("sky", regions, GLOSSY, 0.5), horizon_split=split)
    points = one_point(GLOSSY, 0.5, NORMAL, (-0.5, 0.2, 0.84))
    tech.prepare(points)
    prob = tech.triangle_probabilities(points)[0]
    assert abs(prob.sum() - 1.0) < 1e-12
    # exact: the density is constant on each triangle's visible part, and pdf() at a
    # point inside that part times its exact area gives back the triangle's probability
    t = tech.tess.triangles
    if split:
        pieces, areas, upper = sph.clip_to_hemisphere(t[:, 0], t[:, 1], t[:, 2], NORMAL)
        inside = sph.sample_uniform(*(pieces[:, 0, i] for i in range(3)), np.array([0.4, 0.5]))
        area = upper
    else:
        inside = sph.sample_uniform(t[:, 0], t[:, 1], t[:, 2], np.array([0.4, 0.5]))
        area = tech.tess.solid_angles
    mass = tech.pdf(points, inside[None])[0] * area
    np.testing.assert_allclose(mass[prob > 0], prob[prob > 0], rtol=1e-9)
    assert abs(mass.sum() - 1.0) < 1e-9
    # and as an integral over the sphere of pdf() at uniform random directions
    d = np.random.default_rng(3).normal(size=(400_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    values = tech.pdf(points, d[None])[0] * 4 * np.pi
    assert abs(values.mean() - 1.0) < 5 * values.std() / np.sqrt(d.shape[0])


def test_horizon_split_keeps_every_sample_above_and_whole_triangles_do_not():
    tilted = np.array([0.9, 0.0, 0.44]) / np.linalg.norm([0.9, 0.0, 0.44])
    u = np.random.default_rng(2).random((1, 50_000, 2))
    below = {}
    for split in (True, False):
        tech = RegionTechnique(plan_for("sky", 64, DIFFUSE, 1.0), horizon_split=split)
        points = one_point(DIFFUSE, 1.0, tilted, (0.2, 0.1, 0.97))
        tech.prepare(points)
        s = tech.sample(points, u)
        below[split] = np.mean(s.wi[0] @ tilted < 0)
        # the pdf that sample() reports is the pdf() of the same direction
        np.testing.assert_allclose(s.pdf, tech.pdf(points, s.wi), rtol=1e-9)
    assert below[True] == 0.0
    assert below[False] > 0.01


def test_regions_send_samples_toward_the_sun_product():
    # a diffuse lobe under a sun: far more samples go toward the sun than with the cosine
    env = environment("sun")
    tech = RegionTechnique(plan_for("sun", 256, DIFFUSE, 1.0))
    points = one_point(DIFFUSE, 1.0, (0, 0, 1), (0.3, 0.1, 0.95))
    tech.prepare(points)
    u = np.random.default_rng(0).random((1, 20_000, 2))
    near_regions = np.mean(tech.sample(points, u).wi[0] @ SUN > 0.99)
    bsdf = brdf.sample_prepared(points.bsdf, np.random.default_rng(0).random((1, 20_000, 3)))
    near_bsdf = np.mean(bsdf.wi[0] @ SUN > 0.99)
    # the sun holds most of the diffuse product's energy here
    assert near_regions > 0.3 and near_regions > 10 * near_bsdf, (near_regions, near_bsdf)
    assert env is environment("sun")


def test_lobes_sharper_than_the_maps_are_left_to_bsdf_and_environment_sampling():
    plan = plan_for("sky", 64, GLOSSY, 0.02)
    assert plan.glossy == [] and plan.diffuse is None       # nothing to build for it
    tech = RegionTechnique(plan)
    points = one_point(GLOSSY, 0.02, (0, 0, 1), (0.3, 0, 0.95))
    tech.prepare(points)
    assert not tech.active(points)[0]
    s = tech.sample(points, np.random.default_rng(0).random((1, 100, 2)))
    assert np.all(s.pdf == 0)
    assert np.all(tech.pdf(points, np.array([[[0.0, 0.0, 1.0]]])) == 0)
    # and the strategy keeps BSDF and environment sampling next to the regions
    from tessera.core.strategies import make_strategy
    from tessera.core.settings import RenderSettings
    env = environment("sky")
    s = make_strategy("regions", env, RenderSettings(), region_plan=plan)
    assert [t.name for t in s.techniques] == ["regions", "brdf", "env"]


def test_only_the_lobes_in_use_are_built():
    mats = Materials.from_list([
        dict(kind=GLOSSY, roughness=0.5), dict(kind=GLOSSY, roughness=0.51),  # merged
        dict(kind=GLOSSY, roughness=0.0),                                       # mirror
        dict(kind=PRINCIPLED, roughness=0.3, metallic=1.0),                     # no diffuse
        dict(kind=DIFFUSE)])                                                    # unused
    diffuse, levels = lobes_in_use(mats, np.array([0, 1, 2, 3]), alpha_min=0.01)
    assert not diffuse
    np.testing.assert_allclose(levels, [0.09, 0.25], rtol=1e-6)
    diffuse, levels = lobes_in_use(mats, np.array([4]), alpha_min=0.01)
    assert diffuse and levels.size == 0


@pytest.mark.parametrize("env_name", ["black", "one-pixel", "tiny"])
@pytest.mark.parametrize("regions", [1, 512])
def test_extreme_environments_give_valid_densities(env_name, regions, tmp_path):
    tech = RegionTechnique(plan_for(env_name, regions, DIFFUSE, 1.0))
    points = one_point(DIFFUSE, 1.0, NORMAL, (0.3, 0.2, 0.93))
    sample, pdf = as_sampler(tech, points)
    u = np.random.default_rng(1).random((20_000, 2))
    wi = sample(u)
    assert np.isfinite(wi).all()
    assert np.all(wi @ NORMAL >= -1e-12)
    triangle_chi2(tech, points, n_samples=100_000).check(1e-3, out_dir=tmp_path)


def test_plan_maps_are_finite_and_nonnegative():
    plan = plan_for("one-pixel", 512, GLOSSY, 0.3)
    for m in [plan.diffuse] + plan.glossy:
        if m is not None:
            assert np.isfinite(m.values).all() and (m.values >= 0).all()
    assert abs(plan.tessellation.solid_angles.sum() - 4 * np.pi) < 1e-9


def test_sub_triangles_of_a_clipped_region_share_its_density():
    # the density is P_t / (visible solid angle of t), the same on both clipped pieces
    tech = RegionTechnique(plan_for("sky", 8, DIFFUSE, 1.0))
    n = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    points = one_point(DIFFUSE, 1.0, n, (0.0, 0.0, 1.0))
    tech.prepare(points)
    t = tech.tess.triangles
    pieces, areas, upper = sph.clip_to_hemisphere(t[:, 0], t[:, 1], t[:, 2], n)
    cut = (areas[:, 1] > 0)
    assert cut.any()
    i = np.nonzero(cut)[0][0]
    centres = [sph.sample_uniform(*pieces[i, k], np.array([0.3, 0.4])) for k in range(2)]
    p = tech.pdf(points, np.array(centres)[None])[0]
    assert p[0] == pytest.approx(p[1], rel=1e-12)
    assert p[0] == pytest.approx(tech.triangle_probabilities(points)[0, i] / upper[i], rel=1e-12)


def test_plan_cache_hits_and_rebuilds_bad_entries(tmp_path):
    from tessera.core.precompute_cache import PrecomputeCacheWarning
    env = environment("sun")
    mats = Materials.from_list([dict(kind=GLOSSY, roughness=0.4), dict(kind=DIFFUSE)])
    ids = np.array([0, 1])

    def build():
        cache = PrecomputeCache(tmp_path)
        plan = build_region_plan(env, mats, ids, 100, 16, cache)
        return plan, {"cache": cache.calls}

    first, r1 = build()
    assert [c["hit"] for c in r1["cache"]] == [False, False, False]   # tessellation, 2 maps
    second, r2 = build()
    assert all(c["hit"] for c in r2["cache"])
    np.testing.assert_array_equal(first.glossy[0].values, second.glossy[0].values)
    entries = sorted(tmp_path.glob("tessellation-*.npz"))
    assert len(entries) == 1
    # garbage bytes: the cache itself refuses the file
    entries[0].write_bytes(b"not an npz at all")
    with pytest.warns(PrecomputeCacheWarning):
        third, r3 = build()
    assert not r3["cache"][0]["hit"]
    np.testing.assert_array_equal(third.tessellation.triangles, first.tessellation.triangles)
    # a valid file under the right key whose layout is from another version: rebuilt too
    from tessera.core import tessellation
    from tessera.core.precompute_cache import content_key, environment_fingerprint
    arrays = first.tessellation.to_arrays()
    arrays["format_version"] = np.array(999, np.int64)
    cache = PrecomputeCache(tmp_path)
    tkey = content_key("tessellation", environment=environment_fingerprint(env), regions=100,
                       format=tessellation.FORMAT_VERSION)
    cache.store("tessellation", tkey, arrays)
    with pytest.warns(PrecomputeCacheWarning, match="unusable"):
        fourth, r4 = build()
    np.testing.assert_array_equal(fourth.tessellation.triangles, first.tessellation.triangles)
    assert not r4["cache"][0]["hit"] and "unusable" in r4["cache"][0]["rebuilt"]


@pytest.mark.parametrize("T", [1, 5, 31, 32, 33, 47, 250, 256, 1024])
def test_triangle_choice_counts_exactly_what_a_full_comparison_counts(T):
    # the blocked search behind sample()'s choice (claim 8) against comparing u with every
    # cumulative value: runs of zero-probability triangles (repeated values), u exactly
    # on a value, u = 0, and rows whose mass sits in the last, partial block
    rng_ = np.random.default_rng(T)
    w = rng_.random((300, T)) * (rng_.random((300, T)) < 0.6)
    w[:, : min(3, T)] = 0.0
    w[:10, : max(T - 2, 0)] = 0.0
    cdf = np.cumsum(w, axis=1)
    cdf /= np.where(cdf[:, -1:] > 0, cdf[:, -1:], 1.0)
    cdf[:, -1] = 1.0
    u = rng_.random((300, 9))
    u[:, 0] = 0.0
    u[:, 1] = cdf[:, T // 2]
    u[:, 2] = np.nextafter(1.0, 0.0)
    u[:, 3] = 1.0                      # at the last value: every value counts
    full = (cdf[:, None, :] <= u[..., None]).sum(axis=-1)
    np.testing.assert_array_equal(_count_at_or_below(cdf, u, np.arange(300)), full)
    # points that share rows (a pixel's samples reading one table)
    rows = rng_.integers(0, 300, 500)
    u2 = rng_.random((500, 4))
    full2 = (cdf[rows][:, None, :] <= u2[..., None]).sum(axis=-1)
    np.testing.assert_array_equal(_count_at_or_below(cdf, u2, rows), full2)


@pytest.mark.parametrize("lobe", LOBES, ids=[c[0] for c in LOBES])
def test_a_point_sampling_with_another_points_table_keeps_an_exact_density(lobe, tmp_path):
    # a pixel's samples share its first sample's table (core/camera_samples.py): point B,
    # its normal 40 degrees from A's, samples with A's triangle probabilities. It lands in
    # each triangle with a visible part above B's horizon with exactly A's probability
    # (the rest of the samples fail, pdf 0: left to the other techniques in MIS), and its
    # pdf() agrees with sample()
    _, kind, rough, wo = lobe
    tech = RegionTechnique(plan_for("sun", 256, kind, rough), narrow_lobe_ratio=0.0)
    tilt = np.radians(40)
    normal_b = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    a, b = one_point(kind, rough, (0, 0, 1), wo), one_point(kind, rough, normal_b, wo)
    pair = ShadingPoints(np.zeros((2, 3)), np.concatenate([a.ng, b.ng]),
                         np.concatenate([a.ns, b.ns]), np.concatenate([a.wo, b.wo]),
                         brdf.SurfaceParams(*(np.concatenate([x, y]) for x, y in zip(
                             dataclasses.astuple(a.params), dataclasses.astuple(b.params)))),
                         np.zeros(2, int), table_of=np.array([0, 0]))
    tech.prepare(pair)
    prob_a = tech.triangle_probabilities(pair)
    np.testing.assert_array_equal(prob_a[0], prob_a[1])
    T = tech.tess.triangles.shape[0]
    seen_by_b = tech.visible_area(np.arange(T), np.broadcast_to(normal_b, (T, 3))) > 0
    assert prob_a[0][~seen_by_b].sum() > 1e-4           # some of A's mass is below B

    def sample_b(u):
        s = tech.sample(pair, np.stack([u, u]))
        ok = s.pdf[1] > 0
        np.testing.assert_allclose(tech.pdf(pair, s.wi)[1][ok], s.pdf[1][ok], rtol=1e-9)
        return np.where(ok[:, None], s.wi[1], np.nan)
    bins = DiscreteBins(prob_a[1] * seen_by_b, locate=tech.tess.locate)
    ChiSquareTest(bins, sample_b, n_samples=200_000, seed=5).check(1e-3, out_dir=tmp_path)
