"""The render passes (core/render_passes.py) against Cycles' passes of the same name on
one scene (a Principled sphere, half metal, on a diffuse ground, an emitting panel far
behind, an HDRI world, pass indices set), F12's and the command line's ways of asking
for them, and the accumulation rules on their own."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from tessera.core.render_passes import PASSES, PassFilm, divide_even_color, requested

SHOWN = [n for n, spec in PASSES.items() if not spec.internal]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# -- the rules, without Blender ----------------------------------------------------------
def test_a_direct_pass_brings_its_colour_pass_and_unknown_names_are_refused():
    assert requested(["Glossy Direct", "Depth"]) == ("Depth", "Glossy Direct", "Glossy Color")
    with pytest.raises(ValueError, match="unknown render pass 'Shadow'"):
        requested(["Shadow"])


def test_data_passes_keep_the_first_sample_and_the_others_average():
    film = PassFilm(1, 2, ["Depth", "Emission", "Debug Sample Count"])
    rows, cols = np.array([0, 0]), np.array([0, 1])
    first = {"Depth": np.array([[[2.0], [5.0]], [[1e10], [3.0]]]),
             "Emission": np.array([[[1.0] * 3, [3.0] * 3], [[0.0] * 3, [0.0] * 3]])}
    film.add(rows, cols, first, np.zeros((2, 1)), first=True)
    later = {"Depth": np.array([[[9.0]], [[9.0]]]), "Emission": np.array([[[5.0] * 3], [[3.0] * 3]])}
    film.add(rows, cols, later, np.full((2, 1), 2.0), first=False)
    images = film.images(np.array([[3, 3]]), 6)
    np.testing.assert_allclose(images["Depth"][0, :, 0], [2.0, 1e10])     # sample 0's
    np.testing.assert_allclose(images["Emission"][0, :, 0], [3.0, 1.0])   # mean of 3
    np.testing.assert_allclose(images["Debug Sample Count"][0, :, 0], [0.5, 0.5])


def test_direct_light_is_divided_by_its_colour_evenly():
    light = np.array([[[0.2, 0.4, 0.6], [0.2, 0.4, 0.6], [0.2, 0.4, 0.6]]])
    color = np.array([[[0.5, 0.5, 0.5], [0.5, 0.0, 0.5], [0.0, 0.0, 0.0]]])
    out = divide_even_color(light, color)
    np.testing.assert_allclose(out[0, 0], [0.4, 0.8, 1.2])
    np.testing.assert_allclose(out[0, 1], [0.4, 0.8, 1.2])    # a 0 channel takes the others' mean
    np.testing.assert_allclose(out[0, 2], [0.0, 0.0, 0.0])


# -- against Cycles ---------------------------------------------------------------------
SIZE = (96, 64)
SWITCHES = ("use_pass_z", "use_pass_position", "use_pass_uv", "use_pass_object_index",
            "use_pass_material_index", "use_pass_diffuse_direct", "use_pass_diffuse_color",
            "use_pass_glossy_direct", "use_pass_glossy_color", "use_pass_emit",
            "use_pass_environment")


def forest_world(scene, world=None):
    """The scene's World lit by Blender's forest HDRI (a new World unless one is given)."""
    import bpy
    if world is None:
        world = scene.world = bpy.data.worlds.new("w")
    env = world.node_tree.nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    env.image = bpy.data.images.load(os.path.join(folder, "forest.exr"))
    world.node_tree.links.new(env.outputs["Color"],
                              world.node_tree.nodes["Background"].inputs["Color"])
    return world


def passes_blend(path: str) -> str:
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    def shader_material(name, kind, **inputs):
        mat = bpy.data.materials.new(name)
        nodes, links = mat.node_tree.nodes, mat.node_tree.links
        nodes.remove(nodes["Principled BSDF"])
        node = nodes.new(kind)
        for key, value in inputs.items():
            node.inputs[key].default_value = value
        if kind == "ShaderNodeBsdfPrincipled":
            node.distribution = "GGX"
        links.new(node.outputs[0], nodes["Material Output"].inputs["Surface"])
        return mat

    ground = shader_material("Ground", "ShaderNodeBsdfDiffuse", Color=(0.6, 0.5, 0.3, 1))
    ball = shader_material("Ball", "ShaderNodeBsdfPrincipled", **{
        "Base Color": (0.8, 0.2, 0.1, 1), "Roughness": 0.3, "Metallic": 0.4})
    ball.pass_index = 5
    panel = shader_material("Panel", "ShaderNodeEmission", Color=(1.0, 0.6, 0.2, 1), Strength=3.0)
    # seen by the camera only: Tessera's emission lights nothing, and so must Cycles'
    panel.cycles.emission_sampling = "NONE"
    bpy.ops.mesh.primitive_plane_add(size=8)
    bpy.context.active_object.data.materials.append(ground)
    bpy.context.active_object.pass_index = 1
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.8, location=(-0.5, 0, 0.8), segments=48,
                                         ring_count=24)
    bpy.ops.object.shade_smooth()
    bpy.context.active_object.data.materials.append(ball)
    bpy.context.active_object.pass_index = 3
    # below the ground's level and far behind it: the set cannot see it
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(1.5, 14.0, -2.4),
                                     rotation=(math.radians(90), 0, 0))
    bpy.context.active_object.data.materials.append(panel)
    bpy.context.active_object.pass_index = 7
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0, -6.0, 3.0), (math.radians(66), 0, 0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = SIZE
    scene.render.resolution_percentage = 100
    forest_world(scene)
    layer = scene.view_layers[0]
    for switch in SWITCHES:
        setattr(layer, switch, True)
    layer.cycles.pass_debug_sample_count = True
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def read_layers(path: str) -> dict:
    """{pass name: (H, W, C)} of a multilayer EXR, one part per pass (Blender 5) or one
    part holding "<layer>.<pass>.<channel>" channels (Tessera's)."""
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(path)
    out, part = {}, 0
    while inp.seek_subimage(part, 0):
        pixels = inp.read_image(oiio.FLOAT)
        for i, channel in enumerate(inp.spec().channelnames):
            _, name, letter = channel.split(".")
            out.setdefault(name, {})[letter] = pixels[..., i]
        part += 1
    inp.close()
    # EXR keeps channels sorted by name: put them back in Blender's order (UVA, not AUV)
    order = "RGBXYZUVAW"
    return {name: np.stack([c[k] for k in sorted(c, key=order.index)], axis=-1)
            for name, c in out.items()}


@pytest.fixture(scope="module")
def cycles_passes(tmp_path_factory):
    bpy = pytest.importorskip("bpy")
    from support.cycles_reference import configure_cycles
    folder = tmp_path_factory.mktemp("passes")
    path = passes_blend(str(folder / "passes.blend"))
    scene = bpy.context.scene
    configure_cycles(scene, 512)
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format, settings.color_depth = "OPEN_EXR_MULTILAYER", "32"
    scene.render.filepath = str(folder / "cycles.exr")
    bpy.ops.render.render(write_still=True)
    return path, read_layers(str(folder / "cycles.exr"))


def _blocks(img: np.ndarray, block: int) -> np.ndarray:
    """(H / block, W / block, C) block means, channel by channel."""
    h, w, c = img.shape
    return img.reshape(h // block, block, w // block, block, c).mean(axis=(1, 3))


def test_every_pass_agrees_with_cycles(cycles_passes):
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    path, cycles = cycles_passes
    result = render_scene(export.export_file(path), RenderSettings(
        samples=128, strategy="mis", light_samples=4, seed=3, use_adaptive_sampling=False),
        passes=[n for n in SHOWN if n != "Shadow Catcher"])
    ours = result.passes
    assert set(ours) == set(SHOWN) - {"Shadow Catcher"}
    for image in ours.values():
        assert np.isfinite(image).all()
    # Combined is the sum of its parts (opaque film, direct light only)
    parts = {n: ours[n] for n in ("Diffuse Direct", "Diffuse Color", "Glossy Direct",
                                  "Glossy Color", "Emission", "Environment")}
    diffuse = parts["Diffuse Direct"] * parts["Diffuse Color"]
    glossy = parts["Glossy Direct"] * parts["Glossy Color"]
    np.testing.assert_allclose(diffuse + glossy + parts["Emission"] + parts["Environment"],
                               result.rgba[..., :3], rtol=1e-4, atol=1e-6)
    # colours, emission and the world: 16 x 16 blocks within 2 % (floored at a tenth of
    # the pass's mean: a block the pass barely reaches)
    for name in ("Diffuse Color", "Glossy Color", "Emission", "Environment", "UV"):
        mine, theirs = _blocks(ours[name], 16), _blocks(cycles[name][..., :3], 16)
        assert theirs.max() > 0, name
        err = np.abs(mine - theirs) / np.maximum(theirs, 0.1 * theirs.mean())
        assert err.max() < 0.02, (name, err.max())
    # the light each lobe reflects (the direct pass times its colour): 8 x 8 blocks within
    # 2 % of the block's light, and the direct passes' means within 1 %
    light = _blocks(diffuse + glossy, 8)
    for direct, color, mine in (("Diffuse Direct", "Diffuse Color", diffuse),
                                ("Glossy Direct", "Glossy Color", glossy)):
        theirs = cycles[direct][..., :3] * cycles[color][..., :3]
        err = np.abs(_blocks(mine, 8) - _blocks(theirs, 8)) / np.maximum(light, 0.1 * light.mean())
        assert err.max() < 0.02, (direct, err.max())
        assert abs(ours[direct].mean() / cycles[direct][..., :3].mean() - 1) < 0.01, direct
    # the first sample's data: the same surfaces, the same distances
    seen, seen_cycles = ours["Depth"][..., 0] < 1e9, cycles["Depth"][..., 0] < 1e9
    assert np.mean(seen == seen_cycles) > 0.98
    both = seen & seen_cycles
    depth_err = np.abs(ours["Depth"][..., 0][both] / cycles["Depth"][..., 0][both] - 1)
    assert np.median(depth_err) < 0.01 and np.quantile(depth_err, 0.9) < 0.02
    # each pixel's first sample lies elsewhere in it: compare 8 x 8 blocks of one surface
    index = cycles["Object Index"]
    one_object = _blocks(index ** 2, 8) == _blocks(index, 8) ** 2     # no spread of index
    full = ((_blocks(both[..., None].astype(float), 8) == 1.0) & one_object)[..., 0]
    for axis in range(3):
        gap = np.abs(_blocks(ours["Position"][..., axis:axis + 1], 8)
                     - _blocks(cycles["Position"][..., axis:axis + 1], 8))[..., 0][full]
        assert full.sum() > 20 and gap.max() < 0.02, (axis, gap.max())
    for name, values in (("Object Index", {0, 1, 3, 7}), ("Material Index", {0, 5})):
        assert set(np.unique(cycles[name])) == values == set(np.unique(ours[name])), name
        assert np.mean(ours[name] == cycles[name]) > 0.98, name
    np.testing.assert_array_equal(ours["Debug Sample Count"], cycles["Debug Sample Count"])


def test_glossy_direct_alone_is_the_same_pass(cycles_passes):
    # asked for without Diffuse Direct, the glossy light is still only the glossy light
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    path, _ = cycles_passes
    scene = export.export_file(path)
    settings = RenderSettings(samples=2, strategy="mis", seed=1)
    alone = render_scene(scene, settings, passes=["Glossy Direct"]).passes
    both = render_scene(scene, settings, passes=["Glossy Direct", "Diffuse Direct"]).passes
    assert set(alone) == {"Glossy Direct", "Glossy Color"}
    np.testing.assert_array_equal(alone["Glossy Direct"], both["Glossy Direct"])


def test_the_environment_pass_is_written_with_a_transparent_film_too(cycles_passes):
    # as Cycles: the film's alpha leaves the world out of Combined, not out of its pass
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    path, cycles = cycles_passes
    scene = export.export_file(path)
    passes = {}
    for transparent in (False, True):
        result = render_scene(scene, RenderSettings(samples=2, strategy="mis", seed=1,
                                                    transparent_background=transparent),
                              passes=["Environment"])
        passes[transparent] = result.passes["Environment"]
    assert passes[False].max() > 0
    np.testing.assert_array_equal(passes[True], passes[False])


def test_f12_and_the_command_line_write_the_same_passes(cycles_passes, tessera_registered,
                                                       tmp_path):
    """F12 hands every pass the view layer asks for to Blender (here into Blender's own
    multilayer EXR); `tessera render` writes the same passes, equal, into its EXR."""
    bpy = pytest.importorskip("bpy")
    path, _ = cycles_passes
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    scene.render.engine = "TESSERA"
    scene.tessera.samples, scene.tessera.seed = 2, 4
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format, settings.color_depth = "OPEN_EXR_MULTILAYER", "32"
    scene.render.filepath = str(tmp_path / "f12.exr")
    bpy.ops.render.render(write_still=True)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    out = tmp_path / "cli.exr"
    done = subprocess.run([sys.executable, "-m", "tessera.addon.cli", "render", str(blend),
                           "-o", str(out), "--quiet"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    f12, cli = read_layers(str(tmp_path / "f12.exr")), read_layers(str(out))
    shown = {n: PASSES[n] for n in SHOWN if n != "Shadow Catcher"}
    assert set(cli) == {"Combined", *shown}
    assert set(shown) <= set(f12)
    for name, spec in shown.items():
        assert cli[name].shape == (SIZE[1], SIZE[0], spec.width), name
        np.testing.assert_array_equal(f12[name], cli[name], err_msg=name)
    np.testing.assert_array_equal(f12["Combined"], cli["Combined"])
    assert (cli["Object Index"] == 3).any() and (cli["Depth"] < 1e9).any()


# -- the shadow catcher --------------------------------------------------------------------
def catcher_blend(path: str) -> str:
    """A grey sphere on a shadow-catcher plane under the forest HDRI, the pass switched on."""
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mat = bpy.data.materials.new("Grey")
    mat.node_tree.nodes["Principled BSDF"].distribution = "GGX"
    bpy.ops.mesh.primitive_plane_add(size=10)
    bpy.context.active_object.data.materials.append(mat)
    bpy.context.active_object.is_shadow_catcher = True
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, location=(0, 0, 1.0), segments=48,
                                         ring_count=24)
    bpy.ops.object.shade_smooth()
    bpy.context.active_object.data.materials.append(mat)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0, -7, 3.0), (math.radians(70), 0, 0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    forest_world(scene)
    scene.view_layers[0].cycles.use_pass_shadow_catcher = True
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


@pytest.mark.parametrize("transparent", [False, True], ids=["film", "transparent film"])
def test_a_shadow_catcher_agrees_with_cycles(tmp_path, transparent):
    # Combined: the catcher is a hole (alpha 0) on either film, the sphere and the world
    # as usual; Shadow Catcher: the catcher's light over its light without the sphere
    bpy = pytest.importorskip("bpy")
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import configure_cycles
    path = catcher_blend(str(tmp_path / "catcher.blend"))
    scene = bpy.context.scene
    configure_cycles(scene, 256, transparent_film=transparent)
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format, settings.color_depth = "OPEN_EXR_MULTILAYER", "32"
    scene.render.filepath = str(tmp_path / "cycles.exr")
    bpy.ops.render.render(write_still=True)
    cycles = read_layers(str(tmp_path / "cycles.exr"))
    ours = render_scene(export.export_file(path), RenderSettings(
        samples=128, strategy="mis", light_samples=4, seed=2,
        transparent_background=transparent), passes=["Shadow Catcher"])
    assert not [w for w in ours.stats.warnings if "catcher" in w]
    a, b = _blocks(ours.rgba, 8), _blocks(cycles["Combined"], 8)
    assert np.abs(a[..., 3] - b[..., 3]).max() < 0.02              # the same holes
    # (floored at 5 % of the brightest block: a sliver of sphere in a block of holes)
    err = np.abs(a[..., :3] - b[..., :3]) / np.maximum(b[..., :3], 0.05 * b[..., :3].max())
    assert err.max() < 0.03, err.max()
    mine, theirs = _blocks(ours.passes["Shadow Catcher"], 8), _blocks(cycles["Shadow Catcher"], 8)
    assert theirs.min() < 0.7                                        # a shadow to catch
    assert np.abs(mine - theirs).max() < 0.03, np.abs(mine - theirs).max()


def test_the_shadow_catcher_pass_is_the_same_without_the_compiled_kernels(tmp_path,
                                                                          monkeypatch):
    # NumPy's shadow rays (the first render on a new machine) against the kernels'
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core import jit
    from tessera.core.settings import RenderSettings
    scene = export.export_file(catcher_blend(str(tmp_path / "catcher.blend")))
    settings = RenderSettings(samples=4, strategy="mis", light_samples=2, seed=3)
    passes = {}
    for on in (True, False):
        monkeypatch.setattr(jit, "enabled", on)
        passes[on] = render_scene(scene, settings, passes=["Shadow Catcher"]).passes
    assert passes[True]["Shadow Catcher"].min() < 0.7
    np.testing.assert_allclose(passes[False]["Shadow Catcher"], passes[True]["Shadow Catcher"],
                               atol=1e-4)
