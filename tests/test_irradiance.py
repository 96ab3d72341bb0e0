"""The sky's irradiance (core/irradiance.py) and the control variate it gives Lambert
points (core/camera_samples.py, decided per pixel by core/integrator.py)."""
from __future__ import annotations


import numpy as np
import pytest

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core import jit
from tessera.core.integrator import Renderer
from tessera.core.irradiance import Irradiance
from tessera.core.plan import plan_render
from tessera.core.scene import DIFFUSE, GLOSSY, World
from tessera.core.settings import RenderSettings
from tessera.core.sun import Sun

from test_environment import ROT, blender_hdri, env_of, sun_map


def texel_sum(env, normals) -> np.ndarray:
    """E(n) as the sum over every texel of radiance x solid angle x max(0, n·ω): the
    texels taken as constant, as core/irradiance.py defines it."""
    d = env.pixel_directions("world").reshape(-1, 3)
    power = (env.image.reshape(-1, 3).astype(np.float64)
             * env.pixel_solid_angles().reshape(-1, 1) * env.strength)
    return np.maximum(normals @ d.T, 0.0) @ power


def random_normals(n=300, seed=1) -> np.ndarray:
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return np.concatenate([v / np.linalg.norm(v, axis=1, keepdims=True),
                           np.eye(3), -np.eye(3)])


@pytest.mark.parametrize("world", ["sun map", "sun map turned", "forest", "courtyard"])
def test_irradiance_matches_the_sum_over_every_texel(world):
    if world.startswith("sun map"):
        env = env_of(sun_map(H=128, W=256), rotation=ROT if "turned" in world else None,
                     strength=1.7)
    else:
        env = env_of(blender_hdri(f"{world}.exr"))
    n = random_normals()
    ref = texel_sum(env, n)
    got = Irradiance(env)(n)
    rel = np.abs(got - ref).sum(axis=1) / ref.sum(axis=1)
    # measured (2026-12-22, bicubic grid): median 1.3-1.7e-4, 95th percentile 0.8-1.2e-3,
    # worst 3-10e-3 (normals whose horizon cuts a sun's glow); bilinear had 3.5e-4 to
    # 7.5e-4 and 2.7-3.0e-3
    p95 = np.quantile(rel, 0.95)
    assert np.median(rel) < 4e-4 and p95 < 2e-3 and rel.max() < 1.5e-2, (np.median(rel), p95,
                                                                         rel.max())


def test_a_constant_world_and_a_sun_cone():
    n = random_normals(50)
    env = env_of(color=(0.2, 0.5, 1.0), strength=2.0)
    np.testing.assert_allclose(Irradiance(env)(n), np.tile(np.pi * np.array([0.4, 1.0, 2.0]),
                                                           (n.shape[0], 1)), rtol=1e-6)
    # a normalised sun gives S to a surface facing it, whatever its angle, and
    # S cos to a tilted one; nothing from behind
    d = np.array([0.3, -0.4, 0.866])
    d /= np.linalg.norm(d)
    sun = Sun(direction=d, strength=np.array([3.0, 2.0, 1.0]), angle=np.radians(2.0))
    tilt = np.cross(d, [1.0, 0.0, 0.0])
    tilt /= np.linalg.norm(tilt)
    facing, tilted, behind = d, np.cos(1.0) * d + np.sin(1.0) * tilt, -d
    got = Irradiance(env_of(color=(0, 0, 0)), [sun])(np.stack([facing, tilted, behind]))
    np.testing.assert_allclose(got[0], sun.strength, rtol=1e-9)
    np.testing.assert_allclose(got[1], sun.strength * np.cos(1.0), rtol=1e-9)
    assert (got[2] == 0).all()


def test_the_world_tables_come_from_the_precompute_cache(tmp_path):
    # a second render reads the tables (map space: a turned World and added suns share
    # them) and gets the same E; another image builds its own
    from tessera.core.precompute_cache import PrecomputeCache
    disk = PrecomputeCache(tmp_path)
    image = sun_map(H=64, W=128)
    sun = Sun(direction=np.array([0.0, 0.6, 0.8]), strength=np.array([2.0, 2.0, 2.0]),
              angle=np.radians(3.0))
    n = random_normals(60)
    first = Irradiance(env_of(image), disk=disk)(n)
    assert [c["hit"] for c in disk.calls] == [False]
    turned = Irradiance(env_of(image, rotation=ROT), [sun], disk=disk)(n)
    assert [c["hit"] for c in disk.calls] == [False, True]
    np.testing.assert_array_equal(Irradiance(env_of(image), disk=disk)(n), first)
    np.testing.assert_allclose(turned, Irradiance(env_of(image, rotation=ROT), [sun])(n),
                               rtol=1e-12)
    Irradiance(env_of(image * 0.5), disk=disk)
    assert [c["hit"] for c in disk.calls] == [False, True, True, False]


def test_compiled_lookup_matches_numpy(monkeypatch):
    env = env_of(sun_map(H=64, W=128), rotation=ROT)
    sun = Sun(direction=np.array([0.0, 0.6, 0.8]), strength=np.ones(3), angle=0.05)
    irradiance = Irradiance(env, [sun])
    n = random_normals(500, seed=4)
    monkeypatch.setattr(jit, "enabled", True)
    on = irradiance(n)
    monkeypatch.setattr(jit, "enabled", False)
    np.testing.assert_allclose(on, irradiance(n), rtol=1e-12, atol=1e-14)


def _sphere_on_ground(world, res=(48, 32), materials=None):
    return make_scene([(*uv_sphere(center=(0, 0, 1), radius=1.0, rings=24, segments=48), 0),
                       (*plane(size=12), 1)],
                      materials or [dict(name="ball", kind=DIFFUSE, base_color=(0.8, 0.8, 0.8)),
                                    dict(name="ground", kind=DIFFUSE, base_color=(0.5, 0.5, 0.5))],
                      world, eye=(0, -7, 3), target=(0, 0, 0.7), res=res)


def test_an_unshadowed_lambert_point_has_no_noise_left():
    # a convex white sphere alone in a uniform world: with the control variate a camera
    # sample on it is rho L exactly (but where a light sample dips under its facet: the
    # shading normals are smooth); without, the light samples make it noisy
    scene = make_scene([(*uv_sphere(center=(0, 0, 0), radius=1.0, rings=48, segments=96), 0)],
                       [dict(name="white", kind=DIFFUSE, base_color=(0.8, 0.8, 0.8))],
                       World(color=np.array([0.5, 0.5, 0.5], np.float32)), eye=(0, -4, 0),
                       target=(0, 0, 0), res=(32, 32))
    plan = plan_render(scene, RenderSettings(samples=4, strategy="mis", light_samples=2,
                                             use_precompute_cache=False))
    renderer = Renderer(plan)
    centre = np.array([16 * 32 + 16, 15 * 32 + 15, 17 * 32 + 14])
    pids, sidx = np.repeat(centre, 16), np.tile(np.arange(16), centre.size)
    on = renderer.shade(pids, sidx, controlled=np.ones(pids.size, bool))[0]
    off = renderer.shade(pids, sidx)[0]
    exact = np.abs(on - 0.8 * 0.5).max(axis=1) < 1e-6
    assert exact.mean() > 0.8
    assert on.std(axis=0).max() < 0.25 * off.std(axis=0).min()


@pytest.mark.parametrize("strategy", ["mis", "regions"])
def test_the_control_variate_adds_no_bias(strategy):
    # the same seeds with and without: the two estimates share their light samples, so
    # their difference is E minus its estimate on the controlled points, and its mean is
    # the table's error; a 1 % error in E fails this
    image = sun_sky_image(width=256, height=128)
    world = World(color=np.zeros(3, np.float32), image=image)
    scene = _sphere_on_ground(world)
    base = dict(samples=24, strategy=strategy, light_samples=2, use_precompute_cache=False,
                use_adaptive_sampling=False)
    off = Renderer(plan_render(scene, RenderSettings(use_irradiance_control=False, **base))).render()
    renderer = Renderer(plan_render(scene, RenderSettings(**base)))
    on = renderer.render()
    a, b = off.rgba[..., :3].astype(np.float64), on.rgba[..., :3].astype(np.float64)
    assert 0.2 < on.stats.irradiance_control["pixels"] < 1.0     # and not everywhere
    assert abs(b.mean() / a.mean() - 1) < 3e-3, b.mean() / a.mean()
    blocks = lambda x: x.reshape(4, 8, 6, 8, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(blocks(b), blocks(a), rtol=0.03, atol=2e-3)
    # and it is less noisy where it is used: the ground in the open
    assert on.variance[renderer.controlled].mean() < 0.7 * off.variance[renderer.controlled].mean()


def test_a_pixel_mostly_in_shadow_keeps_the_plain_estimate():
    # a ground under a roof that hides the sun overhead: in its shadow the light samples
    # find more than half of the light blocked, so no control variate there; the open
    # ground around it takes it, and the sky's pixels have no Lambert point
    image = sun_sky_image(width=256, height=128, sun_dir=(0.0, 0.0, 1.0))
    roof = plane(size=3.0, z=1.0)
    scene = make_scene([(*roof, 0), (*plane(size=30), 0)],
                       [dict(name="grey", kind=DIFFUSE, base_color=(0.5, 0.5, 0.5))],
                       World(color=np.zeros(3, np.float32), image=image),
                       eye=(0, -9, 0.6), target=(0, 0, 0.0), res=(48, 32))
    renderer = Renderer(plan_render(scene, RenderSettings(samples=8, strategy="mis",
                                                          light_samples=4,
                                                          use_precompute_cache=False)))
    image = renderer.render().rgba[..., 0]
    shadow = image[15:17, 16:30]            # the roof's shadow, seen from the side
    assert shadow.max() < 0.6 * image[20:].min()
    assert not renderer.controlled[15:17, 16:30].any()
    assert renderer.controlled[20:].all() and not renderer.controlled[:8].any()


def test_glossy_points_and_turned_off_take_none():
    image = sun_sky_image(width=128, height=64)
    world = World(color=np.zeros(3, np.float32), image=image)
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.8, 0.8, 0.8), roughness=0.3)
    ground = dict(name="ground", kind=DIFFUSE, base_color=(0.5, 0.5, 0.5))
    for materials, settings in (([glossy, ground], {}), ([glossy] * 2, {}),
                                (None, {"use_irradiance_control": False})):
        scene = _sphere_on_ground(world, materials=materials)
        renderer = Renderer(plan_render(scene, RenderSettings(
            samples=4, strategy="mis", use_precompute_cache=False, **settings)))
        stats = renderer.render().stats
        if materials is None:
            assert stats.irradiance_control is None
            assert "turned off" in " ".join(stats.skipped)
        elif materials[1] is glossy:        # nothing to serve: not even built
            assert stats.irradiance_control is None
            assert "no material has a diffuse lobe" in " ".join(stats.skipped)
        else:                               # the glossy ball's pixels take none
            assert not renderer.controlled[12:18, 20:28].any()
            assert stats.irradiance_control["pixels"] > 0.2
