"""Cycles as the reference: render the open scene with Cycles, direct lighting only.

The settings are those of README.md's "Matching Cycles", under which Tessera and Cycles
compute the same integral: no bounces after the first hit, a box pixel filter of width 1,
no denoising, no adaptive sampling, no clamping, CPU.

A test and benchmark harness, not part of the extension (it lives under tests/, which the
package leaves out): tests import it as `support.cycles_reference`, and
benchmarks/compare_cycles.py puts tests/ on sys.path to import it the same way.
"""
from __future__ import annotations

import os
import tempfile
import time

import numpy as np


def configure_cycles(scene, samples: int, seed: int = 0, threads: int = 0,
                     time_limit: float = 0.0, transparent_bounces: int = 0,
                     transparent_film: bool = False) -> None:
    scene.render.engine = "CYCLES"
    c = scene.cycles
    c.device = "CPU"
    c.samples = int(samples)
    c.time_limit = float(time_limit)
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.seed = int(seed)
    c.use_animated_seed = False
    for attr in ("max_bounces", "diffuse_bounces", "glossy_bounces", "transmission_bounces",
                 "volume_bounces", "transparent_max_bounces"):
        setattr(c, attr, 0)
    # surfaces with alpha: Tessera crosses up to core.cutouts.MAX_CROSSINGS of them
    c.transparent_max_bounces = int(transparent_bounces)
    c.sample_clamp_direct = 0.0
    c.sample_clamp_indirect = 0.0
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    scene.render.film_transparent = bool(transparent_film)
    scene.render.threads_mode = "FIXED" if threads else "AUTO"
    if threads:
        scene.render.threads = int(threads)
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0


def configure_exr_output(scene, path: str, resolution: tuple[int, int] | None = None) -> None:
    """Write the render to `path` as a 32-bit EXR, at `resolution` (100 %) if given."""
    if resolution is not None:
        scene.render.resolution_x, scene.render.resolution_y = resolution
        scene.render.resolution_percentage = 100
    settings = scene.render.image_settings
    settings.file_format = "OPEN_EXR"
    settings.color_depth = "32"
    settings.exr_codec = "ZIP"
    scene.render.filepath = path


def render_cycles(scene=None, samples: int = 64, seed: int = 0, threads: int = 0,
                  time_limit: float = 0.0, resolution: tuple[int, int] | None = None,
                  transparent_bounces: int = 0, transparent_film: bool = False):
    """Render `scene` (default: the context scene) with Cycles.

    Returns (rgba float32 (H, W, 4) with row 0 at the top, wall seconds of the render call).
    """
    import bpy
    import OpenImageIO as oiio
    scene = scene or bpy.context.scene
    configure_cycles(scene, samples, seed, threads, time_limit, transparent_bounces,
                     transparent_film)
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "cycles.exr")
        configure_exr_output(scene, path, resolution)
        t = time.perf_counter()
        bpy.ops.render.render(write_still=True, scene=scene.name)
        seconds = time.perf_counter() - t
        buf = oiio.ImageBuf(path)
        rgba = np.asarray(buf.get_pixels(oiio.FLOAT), np.float32)
    if rgba.shape[2] == 3:
        rgba = np.concatenate([rgba, np.ones(rgba.shape[:2] + (1,), np.float32)], axis=2)
    return rgba, seconds
