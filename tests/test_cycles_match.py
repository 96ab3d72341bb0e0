"""Tessera against Cycles (rendered in the test through bpy): the same integral, the same image.

Cycles runs direct lighting only (support/cycles_reference.py). Block means of 8x8 pixels
remove most sampling noise, so what is left is a difference of conventions or of the
estimate.
"""
import functools
import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.addon import export
from tessera.addon.pipeline import render_scene
from tessera.core.settings import RenderSettings
from tessera.core.metrics import block_means, block_relative_difference
from support.cycles_reference import render_cycles

SAMPLES_DIR = os.path.join(os.path.dirname(os.path.dirname(__file__)), "sample_blends")


def background_blend(tmp_path, rotation):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location = (0.3, -0.2, 0.5)
    cam.rotation_euler = (math.radians(70), 0.2, math.radians(30))
    cam.data.lens = 18
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 128, 96
    world = bpy.data.worlds.new("w")
    scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputWorld")
    bg = nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = 1.7
    tex = nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    tex.image = bpy.data.images.load(os.path.join(folder, "forest.exr"))
    links.new(tex.outputs["Color"], bg.inputs["Color"])
    links.new(bg.outputs["Background"], out.inputs["Surface"])
    if rotation is not None:
        coord = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.inputs["Rotation"].default_value = rotation
        links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    path = str(tmp_path / "bg.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


@pytest.mark.parametrize("rotation", [None, (0.4, -0.7, 1.3)], ids=["plain", "rotated"])
def test_directly_visible_background_equals_cycles(tmp_path, rotation):
    path = background_blend(tmp_path, rotation)
    scene = export.export_file(path)
    ours = render_scene(scene, RenderSettings(samples=256, seed=1, light_samples=2)).rgba
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles, _ = render_cycles(samples=256)
    a, b = block_means(ours), block_means(cycles)
    rel = np.abs(a - b) / np.maximum(b, 1e-3)
    assert rel.mean() < 0.005, rel.mean()
    assert np.percentile(rel, 99) < 0.03


@functools.lru_cache(maxsize=None)
def cycles_reference(name, samples, resolution):
    bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES_DIR, name))
    return render_cycles(samples=samples, resolution=resolution)[0]


def converged_pair(name, tessera_samples, cycles_samples, resolution=(160, 120), **settings):
    """Tessera (regions at 2 light samples, the count these tolerances were set at, unless
    `settings` say otherwise) and Cycles, both converged, on a sample scene."""
    path = os.path.join(SAMPLES_DIR, name)
    scene = export.export_file(path)
    settings = dict(dict(strategy="regions", light_samples=2), **settings)
    ours = render_scene(scene, RenderSettings(samples=tessera_samples, seed=2, **settings),
                        camera_overrides=dict(resolution_x=resolution[0], resolution_y=resolution[1],
                                              resolution_percentage=100)).rgba
    return ours, cycles_reference(name, cycles_samples, resolution)


@pytest.mark.parametrize("strategy", ["regions", "mis"])
@pytest.mark.parametrize("name", ["diffuse.blend", "glossy.blend"])
def test_converged_sample_scene_agrees_with_cycles(name, strategy):
    ours, cycles = converged_pair(name, 128, 256, strategy=strategy)
    assert np.isfinite(ours).all()
    diff = block_relative_difference(ours, cycles)
    assert diff < 0.02, diff


@pytest.mark.slow
def test_the_procedural_sample_agrees_with_cycles():
    # Noise Textures on colour, roughness (its levels in the region plan) and a bump; the
    # default run's longest test (30-54 s), under --runslow since tests/test_procedural.py
    # holds every texture's wirings (colour, roughness, metallic) and a bump over Noise
    # against Cycles on smaller scenes
    ours, cycles = converged_pair("procedural.blend", 128, 256)
    assert np.isfinite(ours).all()
    diff = block_relative_difference(ours, cycles)
    assert diff < 0.01, diff


def test_the_default_settings_converge_to_cycles():
    # `auto` and automatic light samples: whatever the pilots choose, the image is Cycles'
    # (16 camera samples at the 8-16 light samples they pick here: as many directions as
    # 128 at 2)
    ours, cycles = converged_pair("glossy.blend", 16, 256, strategy="auto", light_samples=0)
    assert np.isfinite(ours).all()
    diff = block_relative_difference(ours, cycles)
    assert diff < 0.02, diff


def test_occlusion_scene_with_the_visibility_cache_agrees_with_cycles():
    # the room lit through its opening: the cache is built (most of the light is blocked)
    # and scales the region weights; the converged image must still be Cycles'
    scene = export.export_file(os.path.join(SAMPLES_DIR, "occlusion.blend"))
    result = render_scene(scene, RenderSettings(samples=128, seed=2, light_samples=2),
                          camera_overrides=dict(resolution_x=160, resolution_y=120,
                                                resolution_percentage=100))
    v = result.stats.precompute["visibility"]
    assert v["dropped"] is None and v["points"] > 0, v
    ours = result.rgba
    assert np.isfinite(ours).all()
    diff = block_relative_difference(ours, cycles_reference("occlusion.blend", 256, (160, 120)))
    assert diff < 0.02, diff
