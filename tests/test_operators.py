"""The extension's operators, run through this process's bpy: Render to Image, Clear
Precompute Cache and Show Tessellation, and the functions behind them. Show
Tessellation's weights and picture are core's, tested without bpy in
test_region_weights.py and test_tessellation_picture.py."""
import os
import warnings

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.addon.export import ExportWarning  # noqa: E402
from tessera.addon.engine import captured_results  # noqa: E402
from tessera.addon.export import export_file  # noqa: E402
from tessera.addon.pipeline import render_depsgraph, render_scene  # noqa: E402
from tessera.addon.properties import render_settings  # noqa: E402
from tessera.operators.clear_precompute_cache import clear_cache  # noqa: E402
from tessera.addon.reporting import warnings_reported  # noqa: E402
from tessera.operators.show_tessellation import tessellation_view  # noqa: E402

SAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "sample_blends")
RES = (32, 24)


def open_sample(name: str = "occlusion", res=RES):
    """A sample scene set up for a quick render: tiny, 2 samples, a coarse plan."""
    path = os.path.join(SAMPLES, name + ".blend")
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    r = scene.render
    r.resolution_x, r.resolution_y = res
    r.resolution_percentage = 100
    p = scene.tessera
    p.samples, p.regions, p.map_res = 2, 32, 16
    return scene, path


def image_pixels(image) -> np.ndarray:
    """(H, W, C) float32, row 0 at the top."""
    buf = np.empty(len(image.pixels), np.float32)
    image.pixels.foreach_get(buf)
    w, h = image.size
    return buf.reshape(h, w, -1)[::-1]


def run(op, **kwargs):
    """An operator's result; an ERROR report (which bpy.ops raises) comes back as CANCELLED
    with its message."""
    try:
        return op(**kwargs), ""
    except RuntimeError as e:
        return {"CANCELLED"}, str(e)


# -- Render to Image ---------------------------------------------------------------

def test_render_to_image_matches_the_pipeline_and_reuses_its_image(tessera_registered):
    scene, path = open_sample()
    settings = render_settings(scene)
    assert bpy.ops.tessera.render_to_image() == {"FINISHED"}
    image = bpy.data.images["Tessera Render"]
    assert image.is_float and tuple(image.size) == RES
    assert image.colorspace_settings.name in ("Linear Rec.709", "scene_linear")
    got = image_pixels(image)

    # a smaller frame into the same image: reused and resized, not a second image
    scene.render.resolution_percentage = 50
    assert bpy.ops.tessera.render_to_image() == {"FINISHED"}
    assert tuple(bpy.data.images["Tessera Render"].size) == (RES[0] // 2, RES[1] // 2)
    assert [i.name for i in bpy.data.images if i.name.startswith("Tessera Render")] \
        == ["Tessera Render"]

    # the seeded sampler makes the same image through the command line's path
    expected = render_scene(export_file(path), settings, camera_overrides=dict(
        resolution_x=RES[0], resolution_y=RES[1], resolution_percentage=100)).rgba
    assert got.shape == expected.shape
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-7)
    assert expected[..., :3].max() > 0


def test_render_to_image_is_the_engines_render_not_the_viewports(tessera_registered):
    # hidden in the viewport, shown in renders: the image is F12's, with the object in it
    scene, _ = open_sample()
    scene.render.engine = "CYCLES"
    hidden = next(o for o in scene.objects if o.type == "MESH")
    hidden.hide_viewport = True
    viewport = render_depsgraph(bpy.context.evaluated_depsgraph_get(), render_settings(scene))
    assert bpy.ops.tessera.render_to_image() == {"FINISHED"}
    assert scene.render.engine == "CYCLES"                   # the user's engine is back
    got = image_pixels(bpy.data.images["Tessera Render"])
    hidden.hide_viewport = False
    shown = render_depsgraph(bpy.context.evaluated_depsgraph_get(), render_settings(scene))
    np.testing.assert_allclose(got, shown.rgba, rtol=1e-6, atol=1e-7)
    assert np.abs(got - viewport.rgba).max() > 0.01


def test_render_to_image_renders_the_active_view_layer_only(tessera_registered):
    scene, _ = open_sample("diffuse")
    first = bpy.context.view_layer
    second = scene.view_layers.new("Without the sphere")
    sphere = next(o for o in scene.objects if o.type == "MESH" and "phere" in o.name)
    hidden = bpy.data.collections.new("hidden")
    scene.collection.children.link(hidden)
    for c in list(sphere.users_collection):
        c.objects.unlink(sphere)
    hidden.objects.link(sphere)
    second.layer_collection.children["hidden"].exclude = True
    scene.render.engine = "TESSERA"
    with captured_results() as results:       # F12: both layers
        bpy.ops.render.render()
    want = {name: result.rgba for name, result in results}
    assert set(want) == {first.name, second.name}
    assert np.abs(want[first.name] - want[second.name]).max() > 0.05
    assert bpy.ops.tessera.render_to_image() == {"FINISHED"}
    got = image_pixels(bpy.data.images["Tessera Render"])
    np.testing.assert_allclose(got, want[first.name], rtol=1e-6, atol=1e-7)
    assert second.use                                   # the other layer is back on


def test_render_to_image_reports_errors_instead_of_raising(tessera_registered):
    scene, _ = open_sample()
    scene.camera = None
    result, message = run(bpy.ops.tessera.render_to_image)
    assert result == {"CANCELLED"}
    assert "camera" in message and message.count("Tessera:") <= 1
    assert "Tessera Render" not in bpy.data.images

    scene, _ = open_sample()
    scene.tessera.samples, scene.tessera.time_limit = 0, 0.0   # nothing would end it
    result, message = run(bpy.ops.tessera.render_to_image)
    assert result == {"CANCELLED"}


def test_user_warnings_become_reports_and_others_pass_through():
    class Operator:
        def __init__(self):
            self.reports = []

        def report(self, kind, message):
            self.reports.append((kind, message))

    op = Operator()
    with pytest.warns(UserWarning, match="not for the artist"):
        with warnings_reported(op) as notes:
            warnings.warn("world 'w': texture ignored", ExportWarning)
            warnings.warn("not for the artist", UserWarning)
            notes.append("world 'w': texture ignored")        # reported once
            notes.append("4 NaN pixels set to 0")
    assert op.reports == [({"WARNING"}, "Tessera: world 'w': texture ignored"),
                          ({"WARNING"}, "Tessera: 4 NaN pixels set to 0")]


# -- Clear Precompute Cache -----------------------------------------------------------

def test_clear_precompute_cache_removes_the_entries_of_the_scene_folder(
        tessera_registered, tmp_path):
    scene, _ = open_sample()
    scene.tessera.precompute_cache_dir = str(tmp_path)
    assert bpy.ops.tessera.render_to_image() == {"FINISHED"}
    entries = list(tmp_path.glob("*.npz"))
    assert entries                     # tessellation, convolution map, visibility cache
    (tmp_path / "notes.txt").write_text("not the cache's")
    assert bpy.ops.tessera.clear_precompute_cache() == {"FINISHED"}
    assert not list(tmp_path.glob("*.npz"))
    assert (tmp_path / "notes.txt").exists()
    assert clear_cache(scene) == (0, tmp_path)


# -- Show Tessellation ------------------------------------------------------------------

def test_show_tessellation_draws_the_scene_regions(tessera_registered):
    scene, _ = open_sample()
    assert bpy.ops.tessera.show_tessellation(width=128) == {"FINISHED"}
    image = bpy.data.images["Tessera Tessellation"]
    assert image.is_float and tuple(image.size) == (128, 64)
    view = tessellation_view(bpy.context, width=128)
    np.testing.assert_allclose(image_pixels(image), view.picture.rgba, atol=1e-6)
    assert view.regions == 32 and view.probabilities.shape == (32,)
    assert view.picture.edges.any() and not view.picture.edges.all()

    counts = {}
    for m in (8, 64):
        scene.tessera.regions = m
        counts[m] = np.unique(tessellation_view(bpy.context, width=256).picture.triangle).size
    assert counts[8] == 8 and counts[64] > counts[8]


def test_constant_world_gets_a_trivial_tessellation(tessera_registered):
    scene, _ = open_sample()
    scene.world = None
    assert bpy.ops.tessera.show_tessellation(width=64) == {"FINISHED"}
    view = tessellation_view(bpy.context, width=64)
    assert view.constant_world
    assert abs(view.probabilities.sum() - 1.0) < 1e-9
