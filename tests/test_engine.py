"""The TESSERA render engine inside Blender (the bpy module): F12's path, its passes,
settings in the .blend, errors, cancelling, and a clean unregister."""
import dataclasses
import os
import subprocess
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.addon import engine as engine_module, pipeline  # noqa: E402
from tessera.addon.properties import render_settings  # noqa: E402
from tessera.core.image_io import read_image  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(__file__))
SAMPLES = os.path.join(ROOT, "sample_blends")


def _open(name, width=40, height=30, samples=2):
    bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES, name))
    scene = bpy.context.scene
    scene.render.engine = "TESSERA"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.tessera.samples = samples
    return scene


def _render_exr(scene, path, multilayer=False):
    s = scene.render.image_settings
    if hasattr(s, "media_type"):        # Blender 5.0+: multilayer is a media type
        s.media_type = "MULTI_LAYER_IMAGE" if multilayer else "IMAGE"
        s.file_format = "OPEN_EXR_MULTILAYER" if multilayer else "OPEN_EXR"
    else:
        s.file_format = "OPEN_EXR_MULTILAYER" if multilayer else "OPEN_EXR"
    s.color_depth = "32"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)


def _compositor_output(scene, wire):
    """A compositor tree whose output is wire(tree, render_layers_node) -> socket."""
    tree = bpy.data.node_groups.new("tessera-test", "CompositorNodeTree")
    scene.compositing_node_group = tree
    tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
    layers = tree.nodes.new("CompositorNodeRLayers")
    layers.scene = scene
    out = tree.nodes.new("NodeGroupOutput")
    tree.links.new(wire(tree, layers), out.inputs[0])
    return layers


def test_f12_render_equals_the_cli_with_the_same_seed(tessera_registered, tmp_path):
    scene = _open("glossy.blend", samples=3)
    scene.tessera.seed = 7
    scene.tessera.regions = 64
    _render_exr(scene, tmp_path / "engine.exr")
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)
    out = tmp_path / "cli.exr"
    r = subprocess.run([sys.executable, "-m", "tessera.addon.cli", "render", str(blend),
                        "-o", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    engine_img, cli_img = read_image(str(tmp_path / "engine.exr")), read_image(str(out))
    assert engine_img.shape == (30, 40, 4)
    assert engine_img[..., :3].mean() > 0.05
    np.testing.assert_array_equal(engine_img, cli_img)


@pytest.mark.parametrize("pass_name", ["Denoising Albedo", "Denoising Normal", "Normal"])
def test_passes_reach_the_compositor(tessera_registered, tmp_path, pass_name):
    scene = _open("diffuse.blend")
    bpy.context.view_layer.use_pass_normal = True
    _compositor_output(scene, lambda tree, layers: layers.outputs[pass_name])
    _render_exr(scene, tmp_path / "pass.exr")
    got = read_image(str(tmp_path / "pass.exr"))[..., :3]
    ref = pipeline.render_depsgraph(bpy.context.evaluated_depsgraph_get(), render_settings(scene))
    want = ref.albedo if pass_name == "Denoising Albedo" else ref.normal
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)
    assert np.abs(want).max() > 0.1


def test_compositor_denoise_node_uses_the_passes(tessera_registered, tmp_path):
    scene = _open("diffuse.blend", width=64, height=48, samples=1)
    scene.tessera.light_samples = 1     # a noisy input, for the denoiser to show on

    def denoise(tree, layers):
        node = tree.nodes.new("CompositorNodeDenoise")
        for name, socket in (("Image", "Image"), ("Denoising Normal", "Normal"),
                             ("Denoising Albedo", "Albedo")):
            tree.links.new(layers.outputs[name], node.inputs[socket])
        return node.outputs[0]
    _compositor_output(scene, denoise)
    _render_exr(scene, tmp_path / "denoised.exr")
    denoised = read_image(str(tmp_path / "denoised.exr"))[..., :3]
    depsgraph = bpy.context.evaluated_depsgraph_get()
    noisy = pipeline.render_depsgraph(depsgraph, render_settings(scene)).rgba[..., :3]
    scene.tessera.samples = 64
    clean = pipeline.render_depsgraph(depsgraph, render_settings(scene)).rgba[..., :3]
    assert np.isfinite(denoised).all()
    # the denoiser ran on Tessera's image: closer to the converged one than the 1 spp input
    # (at 64 x 48 pixels its blur of the image's detail is most of what is left: it
    # measured 0.5x the input's error, so 0.75 leaves room for noise in that)
    assert np.mean((denoised - clean) ** 2) < 0.75 * np.mean((noisy - clean) ** 2)


def test_denoising_passes_can_be_left_out(tessera_registered):
    scene = _open("diffuse.blend", samples=1)
    scene.tessera.use_denoising_passes = False
    bpy.context.view_layer.use_pass_normal = False
    layers = _compositor_output(scene, lambda tree, layers: layers.outputs["Image"])
    enabled = {o.name for o in layers.outputs if o.enabled}
    assert "Image" in enabled and not enabled & {"Denoising Albedo", "Denoising Normal", "Normal"}
    scene.tessera.use_denoising_passes = True
    layers = _compositor_output(scene, lambda tree, layers: layers.outputs["Image"])
    assert {"Denoising Albedo", "Denoising Normal"} <= {o.name for o in layers.outputs if o.enabled}


def test_settings_survive_save_and_reload_and_reach_the_cli(tessera_registered, tmp_path):
    scene = _open("diffuse.blend")
    p = scene.tessera
    p.samples, p.time_limit, p.seed, p.strategy = 5, 12.5, 3, "mis"
    p.regions, p.map_res, p.light_samples, p.use_horizon_split = 99, 16, 3, False
    p.use_visibility_cache, p.visibility_resolution, p.visibility_rays, p.visibility_spacing = False, 8, 128, 4
    p.tile_size, p.use_precompute_cache, p.precompute_cache_dir = 32, False, "//tessera_cache"
    expected = dataclasses.replace(render_settings(scene), precompute_cache_dir=None)
    path = tmp_path / "saved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=os.path.join(SAMPLES, "glossy.blend"))
    assert bpy.context.scene.tessera.samples != 5
    bpy.ops.wm.open_mainfile(filepath=str(path))
    got = render_settings(bpy.context.scene)
    assert dataclasses.replace(got, precompute_cache_dir=None) == expected
    # a relative cache folder is relative to the .blend, wherever it now is
    assert got.precompute_cache_dir == os.path.join(str(tmp_path), "tessera_cache")
    # the command line reads the same settings from the file, options override them
    from tessera.addon import cli
    args = cli.build_parser().parse_args(["render", str(path), "-o", "x.exr", "--seed", "9"])
    from_cli = cli.settings_from_args(args, got)
    assert from_cli.seed == 9 and from_cli.regions == 99 and from_cli.strategy == "mis"
    assert from_cli.samples == 5 and from_cli.time_limit == 12.5


class _FakeEngine:
    """Stands in for Blender's RenderEngine (Esc can't be pressed in the bpy module):
    records what the frame render asks of it; test_break turns true when told."""

    class _Pass:
        def __init__(self, name, n, channels):
            self.name, self.values = name, np.zeros(n * channels, np.float32)
            self.rect, self.pixels = self, n

        def __len__(self):
            return self.pixels

        def foreach_set(self, values):
            self.values[:] = values

    def __init__(self, width, height, break_after=None):
        self.resolution_x, self.resolution_y = width, height
        self.break_after = break_after
        self.started = None
        self.broke_at = None
        self.updates = 0
        self.ended = False
        self.reports = []
        self.errors = []
        self.passes = {}

    def test_break(self):
        # "Esc" comes break_after seconds after the image was opened
        if (self.break_after is not None and self.started is not None
                and time.perf_counter() - self.started > self.break_after):
            self.broke_at = self.broke_at or time.perf_counter()
            return True
        return False

    def add_pass(self, name, channels, chan_id, layer=""):
        self.passes[name] = channels

    def begin_result(self, x, y, w, h, layer=""):
        self.started = time.perf_counter()
        n = w * h
        passes = [self._Pass("Combined", n, 4)] + [self._Pass(k, n, c) for k, c in self.passes.items()]
        layer_obj = type("Layer", (), {"passes": passes})()
        return type("Result", (), {"layers": [layer_obj]})()

    def update_result(self, result):
        self.updates += 1

    def end_result(self, result):
        self.ended = True
        self.final = result

    def update_stats(self, *a):
        pass

    def update_progress(self, f):
        pass

    def report(self, kind, message):
        self.reports.append((set(kind), message))

    def error_set(self, message):
        self.errors.append(message)


def _frame(fake):
    depsgraph = bpy.context.evaluated_depsgraph_get()
    engine_module._FrameRender(fake, depsgraph).run()
    return fake


def test_cancel_returns_promptly_with_a_partial_image(tessera_registered):
    scene = _open("glossy.blend", width=320, height=240, samples=4096)
    scene.tessera.tile_size = 32
    fake = _FakeEngine(320, 240, break_after=1.0)
    t0 = time.perf_counter()
    _frame(fake)
    returned = time.perf_counter()
    assert fake.broke_at is not None, "the render never asked test_break"
    assert returned - fake.broke_at < 1.0, "Esc took more than a second to stop the render"
    assert returned - t0 < 60
    assert fake.ended and not fake.errors
    combined = fake.final.layers[0].passes[0].values.reshape(240, 320, 4)
    assert combined[..., :3].max() > 0.05     # what was rendered is kept
    assert fake.updates >= 1


def test_progress_updates_the_image_more_than_once(tessera_registered):
    _open("diffuse.blend", samples=8)
    fake = _frame(_FakeEngine(40, 30))
    assert fake.ended and not fake.errors
    assert fake.updates >= 3     # passes of 1, 1, 2, 4 samples, then the final image


def test_unsupported_material_is_a_warning_naming_it(tessera_registered):
    scene = _open("diffuse.blend", samples=1)
    mat = bpy.data.materials.new("ToonPaint")
    tree = mat.node_tree if mat.node_tree else None
    if tree is None:
        mat.use_nodes = True
        tree = mat.node_tree
    out = next(n for n in tree.nodes if n.type == "OUTPUT_MATERIAL")
    toon = tree.nodes.new("ShaderNodeBsdfToon")
    tree.links.new(toon.outputs[0], out.inputs["Surface"])
    mesh_obj = next(o for o in scene.objects if o.type == "MESH")
    mesh_obj.data.materials.clear()
    mesh_obj.data.materials.append(mat)
    fake = _frame(_FakeEngine(40, 30))
    assert not fake.errors and fake.ended
    assert any("WARNING" in k and "ToonPaint" in m for k, m in fake.reports)


def test_missing_hdri_is_an_error_not_a_crash(tessera_registered, tmp_path):
    scene = _open("diffuse.blend", samples=1)
    env = next(n for n in scene.world.node_tree.nodes if n.type == "TEX_ENVIRONMENT")
    image = bpy.data.images.new("moved", 8, 4, float_buffer=True)
    image.source = "FILE"
    image.filepath = str(tmp_path / "gone.exr")      # a file that isn't there
    env.image = image
    fake = _frame(_FakeEngine(40, 30))
    assert len(fake.errors) == 1 and "gone.exr" in fake.errors[0]
    assert any("ERROR" in k and "gone.exr" in m for k, m in fake.reports)
    assert not fake.ended          # no black image passed off as a render
    # through Blender's own operator: the error reaches the caller, Blender lives on
    with pytest.raises(RuntimeError, match="gone.exr"):
        bpy.ops.render.render()
    assert bpy.context.scene.render.engine == "TESSERA"


def test_bad_settings_are_reported(tessera_registered):
    scene = _open("diffuse.blend")
    scene.tessera.samples = 0
    scene.tessera.time_limit = 0.0
    fake = _frame(_FakeEngine(40, 30))
    assert fake.errors and "sample count" in fake.errors[0]


def _engine_registered() -> bool:
    try:
        bpy.context.scene.render.engine = "TESSERA"
        return True
    except TypeError:       # not among the registered engines
        return False


def test_unregister_leaves_nothing_behind(tessera_registered):
    from tessera.addon import ui
    tessera_registered.unregister()
    try:
        assert not hasattr(bpy.types.Scene, "tessera")
        assert not _engine_registered()
        for cls in ui.PANELS:
            assert getattr(bpy.types, cls.__name__, None) is None
        for name in dir(bpy.types):
            engines = getattr(getattr(bpy.types, name), "COMPAT_ENGINES", None)
            assert not (isinstance(engines, set) and "TESSERA" in engines), name
        assert not [n for n in dir(bpy.ops.tessera) if not n.startswith("_")]
    finally:
        tessera_registered.register()
    assert _engine_registered()
    assert getattr(bpy.types, "RENDER_PT_format").COMPAT_ENGINES >= {"TESSERA"}


class _Layout:
    """Records a panel's draw calls; fails on a property or operator that doesn't exist
    (what Blender would draw as an empty or red row)."""

    def __init__(self, drawn):
        self.drawn = drawn
        self.use_property_split = self.use_property_decorate = False
        self.active = self.enabled = True

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, f"{type(data).__name__} has no {name!r}"
        self.drawn.append(name)

    def operator(self, idname, **kw):
        group, name = idname.split(".")
        assert name in dir(getattr(bpy.ops, group)), f"no operator {idname}"
        self.drawn.append(idname)

    def column(self, **kw):
        return self

    def label(self, text="", **kw):
        self.drawn.append(f"label: {text}")

    def separator(self, **kw):
        pass


def test_panels_show_for_tessera_only_and_draw_real_properties(tessera_registered):
    from tessera.addon import ui
    scene = _open("diffuse.blend")
    for strategy in ("regions", "mis"):
        scene.tessera.strategy = strategy
        for engine in ("TESSERA", "CYCLES"):
            context = type("Context", (), {"engine": engine, "scene": scene,
                                           "view_layer": bpy.context.view_layer})()
            for cls in ui.PANELS:
                shown = cls.poll(context)
                region_only = cls in (ui.TESSERA_PT_regions, ui.TESSERA_PT_visibility_cache)
                assert shown == (engine == "TESSERA" and (strategy in ("regions", "auto") or not region_only))
                if shown:
                    drawn = []
                    panel = ui._TesseraPanel()      # a stand-in self: bpy panels can't be made
                    panel.layout = _Layout(drawn)
                    if hasattr(cls, "draw_header"):
                        cls.draw_header(panel, context)
                    cls.draw(panel, context)
                    assert drawn
    # Blender's own panels for output, format, dimensions and colour management
    for name in ("RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_output",
                 "RENDER_PT_color_management", "EEVEE_MATERIAL_PT_surface",
                 "EEVEE_WORLD_PT_surface", "DATA_PT_lens"):
        assert "TESSERA" in getattr(bpy.types, name).COMPAT_ENGINES, name
    assert "TESSERA" not in bpy.types.RENDER_PT_eevee_sampling.COMPAT_ENGINES


# fractions that double and float32 products truncate differently (0.7 * 10) included
@pytest.mark.parametrize("size, border, crop", [
    ((48, 36), (0.25, 0.75, 0.5, 1.0), False),
    ((48, 36), (0.25, 0.75, 0.5, 1.0), True),
    ((10, 10), (0.7, 0.9, 0.7, 0.9), False),
    ((50, 40), (0.1, 0.7, 0.07, 0.29), False),
    ((50, 40), (0.13, 0.71, 0.3, 0.9), True),
])
def test_render_region_renders_its_pixels_where_they_belong(tessera_registered, tmp_path,
                                                           size, border, crop):
    width, height = size
    scene = _open("glossy.blend", width=width, height=height, samples=2)
    scene.tessera.tile_size = 8
    _render_exr(scene, tmp_path / "full.exr")
    full = read_image(str(tmp_path / "full.exr"))
    r = scene.render
    r.use_border, r.use_crop_to_border = True, crop
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = border
    _render_exr(scene, tmp_path / "region.exr")
    region = read_image(str(tmp_path / "region.exr"))
    x0, y0, x1, y1 = engine_module.border_window(r, width, height)
    if border == (0.25, 0.75, 0.5, 1.0):
        assert (x0, y0, x1, y1) == (12, 0, 36, 18)         # the top half's middle
    if crop:
        np.testing.assert_array_equal(region, full[y0:y1, x0:x1])
    else:
        # Blender put the pixels where Tessera rendered them (a shift would show here)
        assert region.shape == full.shape
        np.testing.assert_array_equal(region[y0:y1, x0:x1], full[y0:y1, x0:x1])
        outside = np.ones(full.shape[:2], bool)
        outside[y0:y1, x0:x1] = False
        assert np.all(region[outside, :3] == 0)
    assert region[..., :3].max() > 0.05


def test_cancel_while_preparing_returns_at_once(tessera_registered, tmp_path):
    # an uncached build takes seconds; Esc during it ends the render within a poll
    scene = _open("principled.blend", width=64, height=48, samples=4)
    scene.tessera.use_precompute_cache = False
    scene.tessera.strategy = "regions"      # auto would take mis here, with no maps
    scene.tessera.regions, scene.tessera.map_res = 1024, 64     # a build of ~5 s here
    fake = _FakeEngine(64, 48)
    calls = []

    def esc_soon():
        calls.append(time.perf_counter())
        return len(calls) > 3           # Esc on the fourth look
    fake.test_break = esc_soon
    t0 = time.perf_counter()
    _frame(fake)
    assert len(calls) >= 4 and time.perf_counter() - calls[3] < 0.5
    assert not fake.ended and not fake.errors      # nothing rendered, nothing reported
    assert time.perf_counter() - t0 < 1.5          # not after the build
    # and the build itself stops inside the maps, instead of finishing them in vain
    import threading
    deadline = time.perf_counter() + 2.0
    while any(t.name == "tessera-prepare" for t in threading.enumerate()):
        assert time.perf_counter() < deadline, "the cancelled build kept running"
        time.sleep(0.05)


def test_no_camera_is_an_error_not_a_crash(tessera_registered):
    scene = _open("diffuse.blend", samples=1)
    scene.camera = None
    with pytest.raises(RuntimeError, match="camera"):
        bpy.ops.render.render()
    # our own export says it too, for a depsgraph handed over without one
    fake = _frame(_FakeEngine(40, 30))
    assert fake.errors and "no camera" in fake.errors[0] and not fake.ended


def _f12_memory(renders: int) -> list[float]:
    """Private resident MiB (RssAnon: what the process holds, without mapped library pages,
    see the probe) after each of `renders` F12 renders of glossy.blend in one process."""
    import subprocess
    import sys
    here = os.path.dirname(__file__)
    probe = os.path.join(here, "support", "f12_memory_probe.py")
    blend = os.path.join(os.path.dirname(here), "sample_blends", "glossy.blend")
    done = subprocess.run([sys.executable, probe, blend, str(renders)], capture_output=True,
                          text=True, timeout=60 * renders)
    assert done.returncode == 0, done.stderr[-2000:]
    return [float(x.split()[2]) for x in done.stdout.splitlines() if x.startswith("RSS")]


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads Linux's /proc")
def test_repeated_f12_renders_do_not_grow_memory():
    # issue 12: each render's HDRI and tables used to stay until the cyclic collector ran
    sizes = _f12_memory(16)
    # after the first renders warm up, the last ones hold no more than a little extra
    assert max(sizes[-4:]) < max(sizes[2:6]) + 40, sizes


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads Linux's /proc")
def test_a_hundred_f12_renders_keep_memory_flat():
    """Issue 12's long run: after the first few renders, the memory the process holds stays
    within 50 MB over 100 renders in one Blender process."""
    sizes = _f12_memory(100)
    assert len(sizes) == 100
    assert max(sizes[5:]) - min(sizes[5:]) < 50, sizes


def test_registering_does_not_load_scipy():
    # issue 15: a scipy wheel that fails to load must not break the whole extension; it is
    # needed only where a visibility cache is built or queried
    import subprocess
    import sys
    code = ("import sys, bpy, tessera; tessera.register(); "
            "from tessera.addon import cli, engine, export; from tessera.core import plan; "
            "print('SCIPY', any(m.split('.')[0] == 'scipy' for m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert "SCIPY False" in done.stdout, done.stdout + done.stderr


def test_a_render_without_scipy_skips_only_the_visibility_cache(tmp_path):
    # a scipy that cannot load (a broken wheel) costs the visibility cache, not the render
    import subprocess
    import sys
    blend = os.path.join(os.path.dirname(os.path.dirname(__file__)), "sample_blends",
                         "occlusion.blend")
    code = (
        "import sys, builtins\n"
        "real = builtins.__import__\n"
        "def no_scipy(name, *a, **k):\n"
        "    if name.split('.')[0] == 'scipy':\n"
        "        raise ImportError('scipy blocked by the test')\n"
        "    return real(name, *a, **k)\n"
        "builtins.__import__ = no_scipy\n"
        "from tessera.addon.cli import main\n"
        f"sys.exit(main(['render', {blend!r}, '-o', {str(tmp_path / 'o.exr')!r}, "
        "'--samples', '1', '--resolution', '32x24', '--strategy', 'regions', "
        f"'--precompute-cache-dir', {str(tmp_path / 'c')!r}]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "scipy cannot be loaded" in done.stderr and (tmp_path / "o.exr").is_file()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's heaps")
def test_memory_freed_arrays_are_reused_during_a_render():
    # glibc mapped a render's arrays of a few MB afresh and unmapped them when freed (or
    # trimmed its heaps), so every tile faulted their pages in again; core/heap.py keeps
    # them in the heaps while a render runs
    import subprocess
    code = (
        "import resource, threading, numpy as np\n"
        "from tessera.core import heap\n"
        "def faults(loops=40):\n"
        "    def work(seed):       # a tile's worth of arrays of 0.25-4 MiB, two threads\n"
        "        rng = np.random.default_rng(seed)\n"
        "        for _ in range(loops):\n"
        "            arrays = [np.ones(n) for n in rng.integers(1 << 15, 1 << 19, 12)]\n"
        "            del arrays\n"
        "    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
        "    threads = [threading.Thread(target=work, args=(s,)) for s in range(2)]\n"
        "    [t.start() for t in threads]\n"
        "    [t.join() for t in threads]\n"
        "    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / (2 * loops)\n"
        "faults()\n"
        "default = faults()\n"
        "assert heap.keep_freed_memory()\n"
        "faults()\n"
        "print('FAULTS', default, faults())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    default, kept = (float(x) for x in done.stdout.split("FAULTS")[1].split())
    # pages faulted in per loop by glibc's defaults: 450-3400 over runs (the threads'
    # interleaving decides which heap an array lands in)
    assert default > 100, default
    # reused: of the 6000 or so pages a loop's arrays span, at most a few dozen fault in
    # (0-13 over runs, as the threads interleave)
    assert kept < 25 and kept < default / 10, (default, kept)


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="reads Linux's /proc")
def test_memory_a_render_freed_is_handed_back_to_the_system():
    # issue 12: glibc keeps freed arrays of a few MB in its heaps, so a Blender process
    # that rendered held 60-70 MB more than it used; core/heap.py returns them (and
    # keeps them during a render, as here)
    import subprocess
    import sys
    code = (
        "import numpy as np\n"
        "from tessera.core.heap import keep_freed_memory, release_freed_memory\n"
        "keep_freed_memory()            # as a render does\n"
        "def private():\n"
        "    for line in open('/proc/self/status'):\n"
        "        if line.startswith('RssAnon'): return int(line.split()[1]) / 1024\n"
        "kept, freed = [], []\n"
        "for i in range(3000):          # 100 kB arrays under small ones kept: fragmented\n"
        "    freed.append(np.ones(12500))\n"
        "    kept.append(np.ones(16))\n"
        "freed.clear()\n"
        "before = private()\n"
        "release_freed_memory()\n"
        "print('MIB', before, private())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    before, after = (float(x) for x in done.stdout.split("MIB")[1].split())
    assert before - after > 200, (before, after)
