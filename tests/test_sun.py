"""Sun lamps: the cone sampler against its density, the radiance the sky adds, and renders
of a sun over an HDRI against Cycles (disk sun, delta sun, a sun seen by the camera)."""
import math

import numpy as np
import pytest

from support.chi2 import ChiSquareTest, SphericalBins
from support.points import as_sampler, one_point
from tessera.core.environment import Environment
from tessera.core.scene import DIFFUSE, World
from tessera.core.strategies import SunTechnique
from tessera.core.sun import Sky, Sun, clean_suns


def sun(direction, angle_deg, strength=3.0, **kw):
    d = np.asarray(direction, float)
    return Sun(direction=d / np.linalg.norm(d), strength=np.full(3, strength),
               angle=math.radians(angle_deg), **kw)


@pytest.mark.parametrize("angle", [30.0, 2.0, 0.53])
def test_sun_cone_sampling_chi2(angle, tmp_path):
    s = sun((0.3, -0.4, 0.8), angle)
    half = math.radians(angle) / 2
    # bins about the sun's axis, warped toward it so the cone covers many, broken at the
    # cone's edge (the midpoint rule then only errs on the warp's Jacobian)
    bins = SphericalBins(s.direction, 24, 32, warp=half, sub=8, z_breaks=[math.cos(half)])
    sample, pdf = as_sampler(SunTechnique([s]), one_point(DIFFUSE, 1.0, (0, 0, 1), (0, 0, 1)))
    res = ChiSquareTest(bins, sample, pdf, n_samples=100_000, u_dim=4).check(0.01, out_dir=tmp_path)
    assert abs(res.pdf_integral - 1.0) < 1e-3, str(res)


def test_two_suns_are_picked_by_power_and_the_density_integrates_to_one():
    big, small = sun((0, 0, 1), 20.0, strength=1.0), sun((1, 0, 0.2), 4.0, strength=3.0)
    tech = SunTechnique([big, small])
    np.testing.assert_allclose(tech.choice, [0.25, 0.75], rtol=1e-6)   # irradiance S each
    points = one_point(DIFFUSE, 1.0, (0, 0, 1), (0, 0, 1))
    u = np.random.default_rng(3).random((1, 200_000, 4))
    s = tech.sample(points, u)
    in_small = 0.5 * ((s.wi[0] - small.direction) ** 2).sum(-1) <= small.one_minus_cos
    assert abs(in_small.mean() - 0.75) < 0.005
    # E[1 / pdf] over uniform sphere directions = the integral of the density
    d = np.random.default_rng(4).normal(size=(2_000_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    integral = tech.pdf(points, d[None])[0].mean() * 4 * np.pi
    assert abs(integral - 1.0) < 0.03, integral


def test_sky_adds_the_normalised_cone_and_hides_suns_from_the_camera_by_default():
    env = Environment(World(color=np.array([0.1, 0.2, 0.3], np.float32)))
    s = sun((0, 0, 1), 10.0, strength=2.0)
    delta = sun((1, 0, 0), 0.0, strength=5.0)
    sky = Sky(env, [s, delta])
    assert sky.delta_suns == [delta] and sky.suns == [s]
    inside = np.array([[0.0, math.sin(math.radians(4.9)), math.cos(math.radians(4.9))]])
    outside = np.array([[0.0, math.sin(math.radians(5.1)), math.cos(math.radians(5.1))]])
    expected = 2.0 / (math.pi * math.sin(math.radians(5.0)) ** 2)
    np.testing.assert_allclose(sky.radiance(inside)[0], [0.1 + expected, 0.2 + expected,
                                                         0.3 + expected], rtol=1e-5)
    np.testing.assert_allclose(sky.radiance(outside)[0], [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(sky.radiance(np.array([[1.0, 0, 0]]))[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(sky.camera_radiance(inside)[0], [0.1, 0.2, 0.3], rtol=1e-6)
    seen = Sky(env, [sun((0, 0, 1), 10.0, strength=2.0, visible_to_camera=True)])
    assert seen.camera_radiance(inside)[0, 0] > expected
    # not normalised: the radiance is the strength itself
    raw = Sky(env, [sun((0, 0, 1), 10.0, strength=2.0, normalized=False)])
    np.testing.assert_allclose(raw.radiance(inside)[0, 0], 2.1, rtol=1e-6)


def test_bad_suns_are_dropped_with_a_warning_and_angles_clamped():
    said = []
    good = sun((0, 0, 2), 400.0)
    bad = [Sun(direction=np.zeros(3), strength=np.ones(3), name="zero"),
           Sun(direction=np.array([0, 0, 1.0]), strength=np.array([1, np.nan, 1]), name="nan"),
           Sun(direction=np.array([0, 0, 1.0]), strength=np.array([1, -1, 1]), name="negative"),
           Sun(direction=np.array([0, 0, 1.0]), strength=np.ones(3), angle=np.inf, name="inf")]
    out = clean_suns([good] + bad, said.append)
    assert len(out) == 1 and out[0].angle == pytest.approx(math.pi)
    np.testing.assert_allclose(out[0].direction, [0, 0, 1])
    assert len(said) == 4 and all(f"'{b.name}'" in m for b, m in zip(bad, said))


# --------------------------------------------------------------------------- against Cycles

bpy = pytest.importorskip("bpy")


def sun_blend(tmp_path, angle_deg, visible=False, elevation_deg=40.0, azimuth_deg=35.0):
    """A Principled sphere on a diffuse plane under forest.exr (strength 0.4) and a sun."""
    import os
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location = (0.0, -5.0, 2.2)
    cam.rotation_euler = (math.radians(72), 0.0, 0.0)
    cam.data.lens = 35
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 96, 72
    bpy.ops.mesh.primitive_plane_add(size=12)
    plane = bpy.context.active_object
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=(0, 0, 0.8), segments=48,
                                         ring_count=24)
    ball = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    for obj, color, rough in ((plane, (0.7, 0.7, 0.7, 1), 1.0), (ball, (0.8, 0.3, 0.2, 1), 0.35)):
        mat = bpy.data.materials.new(obj.name)
        bsdf = mat.node_tree.nodes["Principled BSDF"]
        bsdf.inputs["Base Color"].default_value = color
        bsdf.inputs["Roughness"].default_value = rough
        bsdf.distribution = "GGX"           # Tessera has no multiple-scattering GGX
        obj.data.materials.append(mat)
    world = bpy.data.worlds.new("w")
    scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    bg = nodes["Background"]
    bg.inputs["Strength"].default_value = 0.4
    tex = nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    tex.image = bpy.data.images.load(os.path.join(folder, "forest.exr"))
    links.new(tex.outputs["Color"], bg.inputs["Color"])
    light = bpy.data.lights.new("sun", "SUN")
    light.energy = 3.0
    light.angle = math.radians(angle_deg)
    light.color = (1.0, 0.9, 0.75)
    obj = bpy.data.objects.new("sun", light)
    scene.collection.objects.link(obj)
    obj.rotation_euler = (math.radians(90 - elevation_deg), 0.0, math.radians(azimuth_deg))
    obj.visible_camera = visible
    path = str(tmp_path / "sun.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def tessera_and_cycles(path, strategy, samples=256):
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    scene = export.export_file(path)
    assert len(scene.suns) == 1
    ours = render_scene(scene, RenderSettings(samples=samples, strategy=strategy, seed=3,
                                                        light_samples=2)).rgba
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles, _ = render_cycles(samples=512)
    return ours, cycles


@pytest.mark.parametrize("angle, strategy", [
    pytest.param(3.0, "mis", id="disk-mis"),
    pytest.param(0.0, "regions", id="delta-regions"),
    # the other two pairings repeat what these test: with --runslow (the run's time budget)
    pytest.param(3.0, "regions", id="disk-regions", marks=pytest.mark.slow),
    pytest.param(0.0, "mis", id="delta-mis", marks=pytest.mark.slow)])
def test_sun_over_an_hdri_agrees_with_cycles(tmp_path, angle, strategy):
    from tessera.core.metrics import block_means
    ours, cycles = tessera_and_cycles(sun_blend(tmp_path, angle), strategy)
    assert np.isfinite(ours).all()
    a, b = block_means(ours[..., :3]), block_means(cycles[..., :3])
    assert abs(a.mean() / b.mean() - 1) < 0.01, (a.mean(), b.mean())
    rel = np.abs(a - b) / np.maximum(b, 0.02)
    assert rel.mean() < 0.02, rel.mean()


def test_a_sun_visible_to_the_camera_is_its_disk_in_the_background(tmp_path):
    # a 40-degree sun in front of the camera, low enough to fill the top of the frame
    path = sun_blend(tmp_path, 40.0, visible=True, elevation_deg=10.0, azimuth_deg=180.0)
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    scene = export.export_file(path)
    s = scene.suns[0]
    assert s.visible_to_camera
    ours = render_scene(scene, RenderSettings(samples=16, strategy="mis", seed=1)).rgba
    bpy.ops.wm.open_mainfile(filepath=path)
    from support.cycles_reference import render_cycles
    cycles, _ = render_cycles(samples=64)
    sky_rows = slice(0, 12)          # the top of the frame: sky and the sun's disk
    a, b = ours[sky_rows, :, :3].mean(axis=(0, 1)), cycles[sky_rows, :, :3].mean(axis=(0, 1))
    np.testing.assert_allclose(a, b, rtol=0.01)
