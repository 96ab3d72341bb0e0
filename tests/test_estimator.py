"""The estimator's mean equals a brute-force quadrature of the reflected radiance integral,
for every strategy, at single shading points (no occlusion), including a sun 10^5 x the sky."""
import numpy as np
import pytest

from support.scenes import sun_sky_image
from tessera.core import brdf, rng
from tessera.core.environment import Environment
from tessera.core.settings import RenderSettings
from tessera.core.precompute_cache import PrecomputeCache
from tessera.core.region_plan import build_region_plan
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, Materials, World
from tessera.core.strategies import DIMS_PER_TECHNIQUE, ShadingPoints, estimate, make_strategy


def quadrature(params, n, wo, env, axis, k=1500, m=1500):
    """∫ f(wi) L(wi) dω over the sphere on a polar grid about `axis` whose rings crowd
    near the axis (theta ~ s^2): resolves narrow lobes centred there."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    a = np.array([1.0, 0, 0]) if abs(axis[0]) < 0.9 else np.array([0, 1.0, 0])
    t = np.cross(a, axis); t /= np.linalg.norm(t)
    b = np.cross(axis, t)
    s = (np.arange(k) + 0.5) / k
    theta = s * s * np.pi
    dtheta = 2 * s * np.pi / k
    phi = (np.arange(m) + 0.5) / m * 2 * np.pi
    total = np.zeros(3)
    for i in range(0, k, 100):
        th = theta[i:i + 100, None]
        d = (np.sin(th)[..., None] * (np.cos(phi)[None, :, None] * t + np.sin(phi)[None, :, None] * b)
             + np.cos(th)[..., None] * axis)
        f = brdf.bsdf_eval(params, n, wo, d)
        L = env.radiance(d)
        w = (np.sin(th) * dtheta[i:i + 100, None] * (2 * np.pi / m))[..., None]
        total += (f * L * w).sum(axis=(0, 1))
    return total


def region_plan(env, params, regions=256, map_res=64):
    mats = Materials.from_list([dict(kind=int(params.kind), roughness=float(params.roughness),
                                     metallic=float(params.metallic))])
    plan = build_region_plan(env, mats, np.zeros(1, np.int64), regions, map_res,
                                PrecomputeCache(enabled=False))
    return plan


def mean_estimate(strategy_name, params, n, wo, env, count=200_000, seed=3, light_samples=1,
                  shares=None, **plan_args):
    settings = RenderSettings(strategy=strategy_name, pixel_map_width=32)
    plan = region_plan(env, params, **plan_args) if strategy_name == "regions" else None
    strategy = make_strategy(strategy_name, env, settings, region_plan=plan)
    strategy.light_samples, strategy.shares = light_samples, shares
    k = light_samples
    nvec = np.broadcast_to(n, (count, 3)).copy()
    wov = np.broadcast_to(wo, (count, 3)).copy()
    p = brdf.SurfaceParams(kind=np.full((count, 1), params.kind), base_color=np.broadcast_to(
        params.base_color, (count, 1, 3)), roughness=np.full((count, 1), params.roughness),
        metallic=np.full((count, 1), params.metallic), ior=np.full((count, 1), params.ior))
    points = ShadingPoints(np.zeros((count, 3)), nvec, nvec, wov, p, np.arange(count))
    keys = rng.stream_keys(seed, np.arange(count), 0)
    dims = DIMS_PER_TECHNIQUE * len(strategy.techniques)
    u = rng.uniforms(keys, 0, dims * k).reshape(count, k, dims)
    # each technique's directions averaged: the light samples' estimate of one point
    total = sum(c.mean(axis=1) for _, c in estimate(strategy, points, env, u))
    return total.mean(axis=0), total.std(axis=0) / np.sqrt(count)


def world_sun():
    return World(image=sun_sky_image(256, 128, sun_dir=(0.4, -0.3, 0.6), sun_ratio=1e5), strength=1.0)


def world_one_pixel():
    img = np.zeros((64, 128, 3), np.float32)
    img[20, 70] = 2e4
    return World(image=img)


def world_sky():
    rng_ = np.random.default_rng(5)
    img = (0.3 + rng_.random((64, 128, 3)) * 2).astype(np.float32)
    return World(image=img, strength=1.5, rotation=np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]]))


CASES = [
    ("diffuse-sun", DIFFUSE, 1.0, (0, 0, 1), (0.3, -0.2, 0.93), world_sun),
    ("diffuse-tilted", DIFFUSE, 1.0, (0.6, 0, 0.8), (0, 0.6, 0.8), world_sky),
    ("glossy-0.2-sun", GLOSSY, 0.2, (0, 0, 1), (-0.4, 0.3, 0.6), world_sun),
    ("glossy-0.5-grazing", GLOSSY, 0.5, (0, 0, 1), (0.99, 0.0, 0.14), world_sky),
    ("glossy-0.05", GLOSSY, 0.05, (0, 0, 1), (0.5, 0.1, 0.86), world_sky),
    ("principled-0.3-sun", PRINCIPLED, 0.3, (0, 0, 1), (-0.4, 0.3, 0.6), world_sun),
    ("principled-1.0", PRINCIPLED, 1.0, (0, 0.6, 0.8), (0.2, 0.3, 0.93), world_sky),
    ("glossy-0.02-sun", GLOSSY, 0.02, (0, 0, 1), (-0.4, 0.3, 0.6), world_sun),
    ("glossy-0.8-sun", GLOSSY, 0.8, (0, 0, 1), (-0.4, 0.3, 0.6), world_sun),
    ("glossy-0.2-grazing-sun", GLOSSY, 0.2, (0, 0, 1), (0.98, -0.1, 0.17), world_sun),
    ("glossy-1.0", GLOSSY, 1.0, (0, 0, 1), (0.5, 0.1, 0.86), world_sky),
    ("diffuse-one-pixel", DIFFUSE, 1.0, (0.2, 0, 0.98), (0, 0, 1), world_one_pixel),
]


def _shading_point(case):
    """(n, wo, environment, SurfaceParams, the quadrature's reflected radiance) of a case."""
    name, kind, rough, n, wo, make_world = case
    n = np.asarray(n, float) / np.linalg.norm(n)
    wo = np.asarray(wo, float) / np.linalg.norm(wo)
    env = Environment(make_world())
    params = brdf.SurfaceParams(kind=np.array(kind), base_color=np.array([0.8, 0.6, 0.4]),
                                roughness=np.array(rough), metallic=np.array(0.0),
                                ior=np.array(1.5))
    ref = quadrature(params, n, wo, env, n if kind == DIFFUSE else brdf.reflect(wo, n))
    return n, wo, env, params, ref


@pytest.mark.parametrize("strategy", ["regions", "env", "brdf", "mis", "pixel"])
@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_estimator_mean_matches_quadrature(strategy, case):
    name = case[0]
    if strategy != "regions" and case not in CASES[:7]:
        pytest.skip("the extra cases are for the region sampler")
    if strategy == "brdf" and "sun" in name:
        # BSDF sampling alone meets a 10^5 sun in a few samples out of 10^5: its mean is
        # right but the sample standard error is no measure of its error (heavy tail)
        pytest.skip("pure BSDF sampling is checked on smooth maps")
    n, wo, env, params, ref = _shading_point(case)
    # the pixel strategy evaluates the BSDF at every grid cell per point: fewer points
    mean, se = mean_estimate(strategy, params, n, wo, env, count=40_000 if strategy == "pixel" else 200_000)
    # within 4.5 standard errors (plus the quadrature's own 0.3 %)
    tol = 4.5 * se + 3e-3 * np.abs(ref)
    assert np.all(np.abs(mean - ref) <= tol), (strategy, name, mean, ref, se)


@pytest.mark.parametrize("make_world", [world_sky, world_sun], ids=["sky", "sun"])
def test_sharp_lobes_are_as_good_as_mis(make_world):
    # roughness 0.02 is far narrower than any triangle: the regions must not take its
    # tails away from BSDF sampling (variance per camera sample within 25 % of mis's)
    env = Environment(make_world())
    n = np.array([0.0, 0.0, 1.0])
    wo = np.array([0.5, 0.1, 0.86]) / np.linalg.norm([0.5, 0.1, 0.86])
    params = brdf.SurfaceParams(kind=np.array(GLOSSY), base_color=np.array([0.8, 0.6, 0.4]),
                                roughness=np.array(0.02), metallic=np.array(0.0),
                                ior=np.array(1.5))
    _, se_mis = mean_estimate("mis", params, n, wo, env, count=50_000)
    _, se_regions = mean_estimate("regions", params, n, wo, env, count=50_000)
    assert np.all(se_regions <= 1.25 * se_mis + 1e-12), (se_regions, se_mis)


@pytest.mark.parametrize("strategy, shares", [
    ("mis", (1.0, 0.25)), ("mis", (0.25, 1.0)), ("regions", (1.0, 0.25, 0.5)),
    ("regions", (0.5, 1.0, 0.25))])
@pytest.mark.parametrize("case", [CASES[0], CASES[2], CASES[5]], ids=lambda c: c[0])
def test_light_samples_split_between_techniques_keep_the_mean(strategy, shares, case):
    # 4 light samples split 4/1 (or 4/1/2): each technique's directions weighted by the
    # others' counts (n_j p_j), averaged over its own
    name = case[0]
    n, wo, env, params, ref = _shading_point(case)
    mean, se = mean_estimate(strategy, params, n, wo, env, count=60_000, light_samples=4,
                             shares=shares)
    tol = 4.5 * se + 3e-3 * np.abs(ref)
    assert np.all(np.abs(mean - ref) <= tol), (strategy, name, mean, ref, se)
