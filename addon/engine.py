"""The TESSERA render engine: F12 and `blender -b scene.blend -E TESSERA -f 1`.

A render exports the render depsgraph (addon/export.py), builds the Renderer through
addon/pipeline.py (the path the `tessera` command line takes too) and shows the image
as it refines: Blender's render-result calls are made only on the thread that runs
`render()` (the Renderer's callbacks run there), at most every UPDATE_SECONDS while
tiles finish and after every pass. Esc is polled as the tiles run and stops within a
tile's time, keeping what was rendered.
"""
from __future__ import annotations

import contextlib
import time

import bpy
import numpy as np

from ..core import heap, jit
from ..core.cancel import RenderCancelled
from ..core.render_passes import PASSES
from ..core.scene import SceneError
from . import pipeline
from .export import export_scene
from .passes import render_passes
from .properties import render_settings
from .reporting import failure_message, warnings_reported

UPDATE_SECONDS = 0.5   # how often a refining image is shown while tiles finish
_result_sinks: list[list] = []    # see captured_results
# the build log of each scene's last render (scene name -> lines), for the Build panel
last_build_log: dict[str, list[str]] = {}


@contextlib.contextmanager
def captured_results():
    """The core RenderResults (view layer name, result) of the renders Blender runs with
    this engine inside the block: Render to Image takes the engine's own image this way."""
    sink: list = []
    _result_sinks.append(sink)
    try:
        yield sink
    finally:
        _result_sinks.remove(sink)


def output_passes(scene, view_layer):
    """(name, channel ids, type) of every pass Tessera writes for this view layer."""
    yield "Combined", "RGBA", "COLOR"
    if view_layer.use_pass_normal:
        yield "Normal", "XYZ", "VECTOR"
    for name in render_passes(view_layer):
        spec = PASSES[name]
        yield name, spec.channels, spec.kind
    if scene.tessera.use_denoising_passes:
        yield "Denoising Normal", "XYZ", "VECTOR"
        yield "Denoising Albedo", "RGB", "COLOR"


class TesseraRenderEngine(bpy.types.RenderEngine):
    bl_idname = "TESSERA"
    bl_label = "Tessera"
    bl_use_preview = False              # material previews stay with EEVEE
    bl_use_eevee_viewport = True        # so does the Material Preview viewport
    bl_use_postprocess = True           # the compositor and sequencer run after a render
    bl_use_shading_nodes_custom = False  # materials are Blender's shader node trees
    # no __init__: Blender 4.4+ constructs engines with arguments, which an override
    # would have to take as (*args, **kwargs) and pass on

    def render(self, depsgraph):
        _FrameRender(self, depsgraph).run()
        heap.release_freed_memory()     # the frame's arrays are gone with its _FrameRender

    def update_render_passes(self, scene=None, renderlayer=None):
        for name, channels, kind in output_passes(scene, renderlayer):
            self.register_pass(scene, renderlayer, name, len(channels), channels, kind)


class _FrameRender:
    """One frame of one view layer: export, build, render, write the passes."""

    def __init__(self, engine: TesseraRenderEngine, depsgraph):
        self.engine, self.depsgraph = engine, depsgraph
        self.scene = depsgraph.scene
        self.view_layer = depsgraph.view_layer
        self.result = None          # Blender's RenderResult, open between begin and end
        self.renderer = None
        self.last_update = 0.0
        self.window = (0, 0, 0, 0)   # the pixels written (the render border, or all)

    # -- the stages ----------------------------------------------------------------

    def run(self) -> None:
        engine = self.engine
        try:
            settings = render_settings(self.scene).validate()
            self.status("Exporting scene")
            # approximated materials, cleaned HDRI pixels, an unwritable cache: reported
            with warnings_reported(engine) as notes:
                from ..core.precompute_cache import PrecomputeCache
                t = time.perf_counter()
                disk = PrecomputeCache.for_settings(settings)   # the bake's and the plan's
                scene = export_scene(self.depsgraph, disk)
                export_seconds = time.perf_counter() - t
                notes.extend(scene.warnings)
                self.status("Preparing (BVH, regions, visibility cache)")
                self.renderer = pipeline.prepare(scene, settings, should_stop=engine.test_break,
                                                 disk=disk)
            lines = last_build_log[self.scene.name] = self.renderer.plan.log.lines()
            for line in lines:
                print(f"Tessera: {line}")
            self.open_result(scene.camera.width, scene.camera.height)
            final = self.renderer.render(progress=self.on_pass, should_stop=engine.test_break,
                                         tile_done=self.on_tile, region=self.window,
                                         passes=render_passes(self.view_layer))
            final.stats.time["export"] = export_seconds     # as the command line's stats
            self.write(final.rgba, final.normal, final.albedo, final.passes)
            engine.update_progress(1.0)
            self.report_done(final.stats)
            jit.after_render()      # compiles the kernels, if not cached, for the next one
            for sink in _result_sinks:
                sink.append((self.view_layer.name, final))
        except RenderCancelled:
            pass                    # Esc while preparing: nothing to show
        except Exception as e:      # a bug too must not take Blender down or end silently
            self.fail(failure_message(e))
        finally:
            if self.result is not None:
                engine.end_result(self.result)   # keeps a partial image after Esc

    def open_result(self, width: int, height: int) -> None:
        engine = self.engine
        if (engine.resolution_x, engine.resolution_y) != (width, height):
            raise SceneError(f"the camera's {width}x{height} pixels differ from Blender's "
                             f"{engine.resolution_x}x{engine.resolution_y}")
        self.window = border_window(self.scene.render, width, height)
        layer = self.view_layer.name
        for name, channels, _ in output_passes(self.scene, self.view_layer):
            if name != "Combined":
                engine.add_pass(name, len(channels), channels, layer=layer)
        # full-frame coordinates: Blender clips the result to the border itself
        self.result = engine.begin_result(0, 0, width, height, layer=layer)
        x0, y0, x1, y1 = self.window
        if len(self.result.layers[0].passes[0].rect) != (x1 - x0) * (y1 - y0):
            raise SceneError("the render border could not be matched to Blender's; "
                             "turn Render Region off")

    # -- callbacks from Renderer.render (on this thread) -----------------------------

    def on_tile(self, x0, y0, x1, y1) -> None:
        if time.perf_counter() - self.last_update >= UPDATE_SECONDS:
            self.show_current()

    def on_pass(self, fraction: float, info: dict) -> None:
        self.show_current()
        self.engine.update_progress(min(1.0, fraction))
        target = self.renderer.settings.samples
        samples = f"{info['samples']}/{target}" if target else f"{info['samples']}"
        self.status(f"Pass {info['passes']} | {samples} samples | "
                    f"{_clock(info['elapsed'])} | est. relMSE {info['est_relmse']:.2e}")

    def show_current(self) -> None:
        film = self.renderer.film
        passes = ({} if film.passes is None else
                  film.passes.images(film.count, max(1, int(film.count.max()))))
        self.write(film.rgba(), film.normal, film.albedo, passes)
        self.last_update = time.perf_counter()

    # -- output --------------------------------------------------------------------

    def write(self, rgba, normal, albedo, passes) -> None:
        """The passes into Blender's result (its rows run bottom to top)."""
        if self.result is None:
            return
        x0, y0, x1, y1 = self.window
        data = {"Combined": rgba, "Normal": normal, "Denoising Normal": normal,
                "Denoising Albedo": albedo, **passes}
        layer = self.result.layers[0]
        for rp in layer.passes:
            values = data.get(rp.name)
            if values is None:
                continue
            crop = np.ascontiguousarray(values[y0:y1, x0:x1][::-1], dtype=np.float32)
            rp.rect.foreach_set(crop.reshape(-1))
        self.engine.update_result(self.result)

    def status(self, info: str) -> None:
        self.engine.update_stats("Tessera", info)

    def report_done(self, stats) -> None:
        self.status(f"Done{stats.ending()} | {stats.spp_text()} samples | "
                    f"{_clock(stats.time['render'])} | est. relMSE {stats.est_relmse:.2e}")

    def fail(self, message: str) -> None:
        self.engine.report({"ERROR"}, f"Tessera: {message}")
        self.engine.error_set(f"Tessera: {message}")


def border_window(render, width: int, height: int) -> tuple[int, int, int, int]:
    """The pixels (x0, y0, x1, y1; row 0 at the top) that Blender's Render Region keeps,
    the whole frame without one. Blender's border is in fractions from the bottom left."""
    if not render.use_border:
        return 0, 0, width, height

    def edge(fraction, size):      # as Blender: a float32 product, truncated
        return int(np.float32(fraction) * np.float32(size))
    x0, x1 = edge(render.border_min_x, width), edge(render.border_max_x, width)
    b0, b1 = edge(render.border_min_y, height), edge(render.border_max_y, height)
    return x0, height - b1, x1, height - b0


def _clock(seconds: float) -> str:
    m, s = divmod(seconds, 60.0)
    return f"{int(m):02d}:{s:05.2f}"


def register():
    bpy.utils.register_class(TesseraRenderEngine)
    # the first F12 should find the shading kernels compiled: start that now, in a
    # process of its own, if this machine has not cached them yet (core/jit.py)
    if not jit.compiled():
        jit.start_background_compile()


def unregister():
    bpy.utils.unregister_class(TesseraRenderEngine)
