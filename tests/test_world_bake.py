"""Worlds that are not a plain Environment Texture, baked by Cycles into a map: its layout
against the texture it bakes, a Sky Texture world against Cycles, its horizon's fine band,
and the cache."""
import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.addon import export, world_bake  # noqa: E402
from tessera.core.metrics import block_means  # noqa: E402


@pytest.fixture(autouse=True)
def clean_blender():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


def camera(location=(0, -6, 1.6), rotation=(math.radians(80), 0, 0)):
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = location, rotation
    bpy.context.scene.camera = cam
    bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 64, 48
    return cam


def forest_world(mixed: bool):
    """Background <- Environment Texture (forest); `mixed` puts a Mix with black at factor
    0 between them, which changes nothing but makes the tree one Tessera must bake."""
    world = bpy.data.worlds.new("Forest")
    bpy.context.scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    tex = nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    tex.image = bpy.data.images.load(os.path.join(folder, "forest.exr"))
    if mixed:
        mix = nodes.new("ShaderNodeMix")
        mix.data_type = "RGBA"
        mix.inputs["Factor"].default_value = 0.0
        links.new(tex.outputs["Color"], next(s for s in mix.inputs if s.identifier == "A_Color"))
        links.new(next(s for s in mix.outputs if s.identifier == "Result_Color"),
                  nodes["Background"].inputs["Color"])
    else:
        links.new(tex.outputs["Color"], nodes["Background"].inputs["Color"])
    return world


def test_which_worlds_are_baked():
    camera()
    assert not world_bake.needs_bake(forest_world(False).node_tree)
    assert world_bake.needs_bake(forest_world(True).node_tree)
    sky = bpy.data.worlds.new("Sky")
    sky.node_tree.links.new(sky.node_tree.nodes.new("ShaderNodeTexSky").outputs["Color"],
                            sky.node_tree.nodes["Background"].inputs["Color"])
    assert world_bake.needs_bake(sky.node_tree)
    plain = bpy.data.worlds.new("Plain")
    assert not world_bake.needs_bake(plain.node_tree)


def test_a_baked_environment_texture_is_the_texture_in_the_same_layout():
    camera()
    forest_world(False)
    direct = export.export_scene(bpy.context.evaluated_depsgraph_get()).world.image
    forest_world(True)
    baked = export.export_scene(bpy.context.evaluated_depsgraph_get()).world
    assert baked.image.shape == direct.shape and baked.strength == 1.0
    a, b = block_means(baked.image), block_means(direct)
    rel = np.abs(a - b) / np.maximum(b, 1e-3)
    # pixel averages of the bilinear texture against its texels: 8x8 blocks agree
    assert np.median(rel) < 0.01 and rel.mean() < 0.03, (np.median(rel), rel.mean())
    # and a layout error (a flip, a turn, a one-texel shift) would not
    assert np.abs(block_means(np.roll(baked.image, 8, axis=1)) - b).mean() > 3 * np.abs(a - b).mean()


def test_the_bake_is_cached(monkeypatch):
    camera()
    forest_world(True)
    first = export.export_scene(bpy.context.evaluated_depsgraph_get()).world.image

    def no_render(*args):
        raise AssertionError("baked again")
    monkeypatch.setattr(world_bake, "_render", no_render)
    again = export.export_scene(bpy.context.evaluated_depsgraph_get()).world.image
    np.testing.assert_array_equal(first, again)
    # a changed tree is baked anew
    bpy.context.scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 2.0
    with pytest.raises(AssertionError, match="baked again"):
        export.export_scene(bpy.context.evaluated_depsgraph_get())


def test_the_bake_is_kept_where_the_settings_say_and_an_unwritable_cache_warns_once(
        tmp_path, monkeypatch):
    """The bake uses the render's precompute cache (its folder, its switch), not the
    default one; a folder that cannot be written gives one warning for the bake and all
    the plan's stages together, and the render goes on."""
    import warnings
    from tessera.addon.pipeline import render_depsgraph
    from tessera.core.precompute_cache import PrecomputeCacheWarning
    from tessera.core.settings import RenderSettings
    camera()
    bpy.ops.mesh.primitive_plane_add(size=20)
    forest_world(True)
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def render(folder, **kw):
        settings = RenderSettings(samples=1, threads=1, precompute_cache_dir=str(folder), **kw)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = render_depsgraph(depsgraph, settings)
        assert np.isfinite(result.rgba).all() and result.rgba[..., :3].max() > 0
        return [w for w in caught if issubclass(w.category, PrecomputeCacheWarning)]

    blocker = tmp_path / "blocker"
    blocker.write_bytes(b"not a folder")
    assert len(render(blocker / "cache")) == 1
    assert blocker.read_bytes() == b"not a folder"
    folder = tmp_path / "cache"
    assert render(folder, use_precompute_cache=False) == [] and not folder.exists()
    assert render(folder) == []
    assert [p.name.split("-")[0] for p in folder.glob("world_bake-*.npz")] == ["world_bake"]

    def no_render(*args):
        raise AssertionError("baked again")
    monkeypatch.setattr(world_bake, "_render", no_render)
    assert render(folder) == []          # read back from that folder


def grey_set():
    """A grey Principled sphere on a large plane, and the camera."""
    camera()
    bpy.ops.mesh.primitive_plane_add(size=20)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, location=(0, 0, 1.0))
    bpy.ops.object.shade_smooth()
    mat = bpy.data.materials.new("Grey")
    mat.node_tree.nodes["Principled BSDF"].distribution = "GGX"
    for obj in bpy.data.objects:
        if obj.type == "MESH":
            obj.data.materials.append(mat)


def rendered_and_cycles(tmp_path, name: str, **save):
    """The open file saved as NAME.blend (`save`: save_as_mainfile's options), exported
    (its Scene), rendered by Tessera (`mis`, 64 spp, with the Environment pass) and by
    Cycles (256 spp, RGB)."""
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    path = str(tmp_path / f"{name}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, **save)
    scene = export.export_file(path)
    ours = render_scene(scene, RenderSettings(samples=64, strategy="mis", seed=1,
                                              light_samples=2), passes=["Environment"])
    bpy.ops.wm.open_mainfile(filepath=path)
    return scene, ours, render_cycles(samples=256)[0][..., :3]


def lighting_errors(result, cycles):
    """(the image's mean ÷ Cycles' - 1, the 8x8 block means' relative errors)."""
    a, b = block_means(result.rgba[..., :3]), block_means(cycles)
    return a.mean() / b.mean() - 1, np.abs(a - b) / np.maximum(b, 0.02)


def background_row_ratios(result, cycles) -> np.ndarray:
    """Per pixel row, the mean of the camera's pixels where every sample saw the world
    (the image is its Environment pass there) ÷ Cycles' mean of the same pixels."""
    env = result.passes["Environment"]
    sky = np.all(np.abs(result.rgba[..., :3] - env) <= 1e-6, axis=-1) & (env.sum(axis=-1) > 0)
    rows = np.flatnonzero(sky.sum(axis=1) >= 8)
    assert rows.size >= 4, sky.sum(axis=1)
    return np.array([env[r][sky[r]].mean() / cycles[r][sky[r]].mean() for r in rows])


def test_a_sky_texture_world_lights_and_shows_as_in_cycles(tmp_path):
    grey_set()
    world = bpy.data.worlds.new("Sky")
    bpy.context.scene.world = world
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    sky.sun_elevation, sky.sun_rotation = math.radians(25), math.radians(200)
    sky.sun_disc = False                     # a 0.5-degree disc is left to a later issue
    world.node_tree.links.new(sky.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.3
    scene, result, cycles = rendered_and_cycles(tmp_path, "sky")
    assert scene.world.image is not None and not [w for w in scene.warnings if "Sky" in w]
    mean, rel = lighting_errors(result, cycles)
    assert abs(mean) < 0.01, mean
    assert rel.mean() < 0.02, rel.mean()
    # the camera's view of the sky within 0.5 % of Cycles' in every pixel row, the rows
    # across the horizon too (without its fine band they were 0.7-10 % off)
    ratios = background_row_ratios(result, cycles)
    assert np.abs(ratios - 1).max() < 5e-3, ratios


def test_a_sky_horizon_is_baked_again_in_a_fine_band_in_the_map_s_layout():
    camera()
    bpy.ops.mesh.primitive_plane_add()
    world = bpy.data.worlds.new("Sky")
    bpy.context.scene.world = world
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    sky.sun_disc = False
    world.node_tree.links.new(sky.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    world = export.export_scene(bpy.context.evaluated_depsgraph_get()).world
    (band, *more), image = world.camera_bands, world.image
    assert not more
    height = image.shape[0]
    r0, r1 = round((1 - band.v_max) * height), round((1 - band.v_min) * height)
    # a few map rows around the horizon (which a sky at an altitude sees a little below 0)
    assert r0 < height // 2 < r1 and r1 - r0 <= world_bake.MAX_FINE_ROWS + 2, (r0, r1)
    assert band.image.shape == ((r1 - r0) * world_bake.FINE_ROWS,) + image.shape[1:]
    # the band's rows, averaged in groups of FINE_ROWS, are the map's rows (the bakes'
    # own sampling apart); the map's rows one further down would not be
    means = band.image.reshape(r1 - r0, -1, 3).mean(axis=(1, 2))
    rel = np.abs(means / image[r0:r1].mean(axis=(1, 2)) - 1)
    shifted = np.abs(means / image[r0 + 1:r1 + 1].mean(axis=(1, 2)) - 1)
    assert np.median(rel) < 2e-3 and rel.max() < 0.02, rel
    assert shifted.max() > 5 * rel.max(), (shifted, rel)


def test_fine_rows_are_found_at_a_step_and_at_no_smooth_change():
    rows = np.arange(512)[:, None, None] * np.ones((1, 8, 3))
    step = np.where(rows < 300, 4.0, 1.0)
    assert world_bake.fine_rows(step, 0.005, 32) == [(298, 302)]
    gradient = 2.0 + np.cos(rows / 511 * np.pi)
    assert world_bake.fine_rows(gradient, 0.005, 32) == []
    # black rows beside bright ones count as a step; a black map has none
    assert world_bake.fine_rows(step * (rows < 300), 0.005, 32) == [(298, 302)]
    assert world_bake.fine_rows(0 * step, 0.005, 32) == []
    # at most `most` rows depart (each widened by one row each side): the largest steps
    stairs = np.floor(rows / 64) * 0.5 + 1 + 8.0 * (rows >= 448)
    assert world_bake.fine_rows(stairs, 0.005, 2) == [(446, 450)]


def test_a_light_path_world_shows_one_map_and_lights_with_the_other_as_in_cycles(tmp_path):
    # a Mix Shader on Is Camera Ray: the camera sees a plain blue-grey, the scene is lit
    # by the forest HDRI (the product-shot backdrop trick)
    grey_set()
    world = forest_world(False)
    nodes, links = world.node_tree.nodes, world.node_tree.links
    backdrop = nodes.new("ShaderNodeBackground")
    backdrop.inputs["Color"].default_value = (0.3, 0.35, 0.45, 1.0)
    mix, path_node = nodes.new("ShaderNodeMixShader"), nodes.new("ShaderNodeLightPath")
    links.new(path_node.outputs["Is Camera Ray"], mix.inputs["Fac"])
    links.new(nodes["Background"].outputs["Background"], mix.inputs[1])
    links.new(backdrop.outputs["Background"], mix.inputs[2])
    links.new(mix.outputs["Shader"], nodes["World Output"].inputs["Surface"])
    # the HDRI beside the .blend, which saves its path relative ("//tex/forest.exr"): the
    # bake, in a folder of its own, must still find it
    import shutil
    image = nodes["Environment Texture"].image
    (tmp_path / "tex").mkdir()
    shutil.copy(bpy.path.abspath(image.filepath), tmp_path / "tex" / "forest.exr")
    image.filepath = str(tmp_path / "tex" / "forest.exr")
    scene, ours, cycles = rendered_and_cycles(tmp_path, "backdrop", relative_remap=True)
    assert scene.world.camera_image is not None and not [w for w in scene.warnings
                                                         if "Light Path" in w], scene.warnings
    mean, rel = lighting_errors(ours, cycles)
    assert abs(mean) < 0.01, mean
    assert rel.max() < 0.03, rel.max()
    # the camera sees the backdrop (as Cycles' bake of it), not the forest: the pixels
    # where every sample saw the world
    env = ours.passes["Environment"]
    sky = env.sum(axis=-1) >= 0.999 * env.sum(axis=-1).max()
    assert sky.sum() > 50
    np.testing.assert_allclose(env[sky].mean(axis=0), (0.3, 0.35, 0.45), rtol=0.01)
    np.testing.assert_allclose(env[sky].mean(axis=0), cycles[sky].mean(axis=0), rtol=2e-3)


def test_a_mixed_gradient_world_shows_and_lights_as_in_cycles(tmp_path):
    # a Gradient Texture on the world's direction mixes two colours: the camera's view of
    # it within 0.5 % of Cycles' background, its light on the set within 1 %
    grey_set()
    world = bpy.data.worlds.new("Gradient")
    bpy.context.scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    coords, gradient = nodes.new("ShaderNodeTexCoord"), nodes.new("ShaderNodeTexGradient")
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs[6].default_value = (0.9, 0.6, 0.3, 1.0)      # A
    mix.inputs[7].default_value = (0.2, 0.4, 0.8, 1.0)      # B
    links.new(coords.outputs["Generated"], gradient.inputs["Vector"])
    links.new(gradient.outputs["Fac"], mix.inputs["Factor"])
    links.new(next(s for s in mix.outputs if s.identifier == "Result_Color"),
              nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = 0.8
    scene, ours, cycles = rendered_and_cycles(tmp_path, "gradient")
    assert scene.world.image is not None and not [w for w in scene.warnings
                                                  if "Gradient" in w], scene.warnings
    mean, rel = lighting_errors(ours, cycles)
    assert abs(mean) < 0.01, mean
    assert rel.mean() < 0.02, rel.mean()
    ratios = background_row_ratios(ours, cycles)
    assert np.abs(ratios - 1).max() < 5e-3, ratios
    env = ours.passes["Environment"]
    assert np.ptp(env[..., 0][env.sum(axis=-1) > 0]) > 0.05          # a gradient, in view
