"""`tessera render` with farm habits: frames and ranges, '#' and '//' paths, and PNGs
through the scene's colour management (against what Blender itself writes)."""
import math
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.core.image_io import read_image  # noqa: E402


def tessera(*args):
    return subprocess.run([sys.executable, "-m", "tessera.addon.cli", *args],
                          capture_output=True, text=True, timeout=300)


def animated_blend(path):
    """A sphere under a constant world, the camera moving over frames 1..5."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.rotation_euler = (math.radians(90), 0, 0)
    for frame, x in ((1, -1.5), (5, 1.5)):
        cam.location = (x, -6.0, 0.0)
        cam.keyframe_insert("location", frame=frame)
    scene.frame_start, scene.frame_end, scene.frame_current = 1, 5, 1
    scene.render.resolution_x, scene.render.resolution_y = 32, 24
    world = bpy.data.worlds.new("w")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.6, 0.7, 0.9, 1)
    scene.world = world
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return str(path)


def test_a_range_with_a_step_writes_each_frame_under_its_number(tmp_path):
    blend = animated_blend(tmp_path / "anim.blend")
    r = tessera("render", blend, "-o", str(tmp_path / "out_##.exr"), "-a", "-s", "2", "-e", "4",
                "-j", "2", "--samples", "2", "--quiet", "--stats-json", str(tmp_path / "s_##.json"))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.glob("out_*.exr")) == ["out_02.exr", "out_04.exr"]
    assert sorted(p.name for p in tmp_path.glob("s_*.json")) == ["s_02.json", "s_04.json"]
    a, b = read_image(str(tmp_path / "out_02.exr")), read_image(str(tmp_path / "out_04.exr"))
    assert not np.allclose(a, b)             # the camera moved
    # each file is that frame: the same as an in-process render of it
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    bpy.ops.wm.open_mainfile(filepath=blend)
    bpy.context.scene.frame_set(4)
    ours = render_scene(export.export_open_file(), RenderSettings(samples=2)).rgba
    np.testing.assert_allclose(b, ours, atol=1e-6)


def test_one_frame_relative_path_and_the_scene_range(tmp_path):
    blend = animated_blend(tmp_path / "anim.blend")
    r = tessera("render", blend, "-o", "//f_###.png", "-f", "3", "--samples", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "f_003.png").is_file()
    # -a alone: the scene's range; a path without '#' gets four digits before its extension
    r = tessera("render", blend, "-o", str(tmp_path / "all.exr"), "-a", "--samples", "1",
                "--quiet", "--resolution", "8x6")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in tmp_path.glob("all*.exr")) == [f"all{f:04d}.exr" for f in range(1, 6)]


@pytest.mark.parametrize("args, words", [(["-s", "2"], "add -a"), (["-a", "-f", "2"], "exclusive"),
                                         (["-a", "-j", "0"], "step"),
                                         (["-a", "-s", "5", "-e", "2"], "empty")])
def test_bad_frame_options_are_one_line_errors(tmp_path, args, words):
    blend = animated_blend(tmp_path / "anim.blend")
    r = tessera("render", blend, "-o", str(tmp_path / "x.exr"), *args)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("view", [("Standard", "None", 0.0, 1.0), ("AgX", "AgX - Punchy", 0.7, 1.2),
                                  ("Filmic", "None", -0.5, 1.0)], ids=["standard", "agx", "filmic"])
def test_png_goes_through_the_scenes_view_transform_as_blender_writes_it(tmp_path, view):
    # a camera that sees only a constant world: every pixel is known exactly, so Cycles'
    # PNG (Blender's own colour management) and ours must agree to the 8-bit step
    blend = animated_blend(tmp_path / "anim.blend")
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    scene.camera.rotation_euler = (0, 0, 0)          # straight up, away from the sphere
    vs = scene.view_settings
    vs.view_transform, vs.look, vs.exposure, vs.gamma = view
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    from support.cycles_reference import configure_cycles
    configure_cycles(scene, samples=1)
    vs.view_transform, vs.look, vs.exposure, vs.gamma = view     # configure sets Standard
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.filepath = str(tmp_path / "cycles.png")
    bpy.ops.render.render(write_still=True)
    r = tessera("render", blend, "-o", str(tmp_path / "ours.png"), "--samples", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    ours, theirs = read_image(str(tmp_path / "ours.png")), read_image(str(tmp_path / "cycles.png"))
    np.testing.assert_allclose(ours, theirs, atol=1.5 / 255)
    if view[0] != "Standard":       # and it is not the Standard curve
        from tessera.core.color import linear_to_srgb
        assert np.abs(ours[..., :3] - linear_to_srgb(np.array([0.6, 0.7, 0.9]))).max() > 4 / 255


@pytest.mark.parametrize("file_format,depth,ext", [("TIFF", "16", ".tif"), ("JPEG", "8", ".jpg")])
def test_without_an_output_the_scenes_path_and_format_are_used_as_blender_does(
        tmp_path, file_format, depth, ext):
    # `blender -b scene.blend -f 2` writes render.frame_path(2) in the Output format,
    # through the colour management: tessera render without -o does the same
    blend = animated_blend(tmp_path / "anim.blend")
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    scene.camera.rotation_euler = (0, 0, 0)          # a constant world: known pixels
    scene.view_settings.view_transform = "AgX"
    settings = scene.render.image_settings
    settings.file_format, settings.color_depth = file_format, depth
    scene.render.filepath = "//frames/shot_"
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    from support.cycles_reference import configure_cycles
    configure_cycles(scene, samples=1)
    scene.view_settings.view_transform = "AgX"       # configure sets Standard
    scene.render.filepath = str(tmp_path / "cycles" / "shot_")
    scene.frame_set(2)
    bpy.ops.render.render(write_still=True)
    r = tessera("render", blend, "-f", "2", "--samples", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    ours_path = tmp_path / "frames" / f"shot_0002{ext}"
    assert ours_path.is_file(), sorted(p.name for p in tmp_path.rglob("*"))
    ours = read_image(str(ours_path))
    theirs = read_image(str(tmp_path / "cycles" / f"shot_{ext}"))    # a still: no number
    assert ours.shape == theirs.shape
    np.testing.assert_allclose(ours, theirs, atol=(1.5 if ext == ".tif" else 4.0) / 255)


def test_a_multilayer_exr_scene_format_holds_the_passes(tmp_path):
    blend = animated_blend(tmp_path / "anim.blend")
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    settings = scene.render.image_settings
    settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    scene.view_layers[0].use_pass_z = True
    scene.render.filepath = "//layers_"
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    r = tessera("render", blend, "--samples", "1", "--quiet")
    assert r.returncode == 0, r.stderr
    import OpenImageIO as oiio
    spec = oiio.ImageInput.open(str(tmp_path / "layers_0001.exr")).spec()
    assert {"ViewLayer.Combined.R", "ViewLayer.Depth.Z"} <= set(spec.channelnames)


def test_a_frame_range_equals_blenders_own_animation_render(tmp_path, tessera_registered):
    # `blender -b scene.blend -a` with Tessera as the engine (bpy.ops.render.render with
    # animation) and `tessera render -a`: the same files under the same names, equal
    blend = animated_blend(tmp_path / "anim.blend")
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    scene.render.engine = "TESSERA"
    scene.tessera.samples = 2
    scene.frame_start, scene.frame_end, scene.frame_step = 2, 4, 2
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = "//blender/f_##"
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    bpy.ops.render.render(animation=True)
    r = tessera("render", blend, "-a", "-o", "//ours/f_##.exr", "--quiet")
    assert r.returncode == 0, r.stderr
    blender_files = sorted(p.name for p in (tmp_path / "blender").glob("*.exr"))
    assert blender_files == sorted(p.name for p in (tmp_path / "ours").glob("*.exr")) == [
        "f_02.exr", "f_04.exr"]
    for name in blender_files:
        np.testing.assert_array_equal(read_image(str(tmp_path / "blender" / name)),
                                      read_image(str(tmp_path / "ours" / name)))
