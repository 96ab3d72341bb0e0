"""Where and how `tessera render` writes a frame, as `blender -b` would.

- Paths: `//` is the .blend's folder; a run of `#` is the frame number padded to that
  many digits; a path without `#` is used as it is for one frame, and for several gets
  four digits before its extension (`out.png` -> `out0001.png`).
- Colour: an EXR is scene-linear RGBA (as Blender writes it); a PNG goes through the
  scene's colour management (view transform, look, exposure, gamma, display), by
  Blender's own OpenColorIO: the file F12's Save As would write.
- Without an output path, the scene's own: its Output path (`render.frame_path`, frame
  number and extension as Blender adds them) in its file format and settings.
"""
from __future__ import annotations

import os
import re

import numpy as np

_HASHES = re.compile(r"#+")


def frame_path(pattern: str, frame: int, blend_path: str, several: bool) -> str:
    """The output path of `frame`, one of `several` or the only one."""
    path = pattern
    if path.startswith("//"):
        path = os.path.join(os.path.dirname(os.path.abspath(blend_path)), path[2:])
    folder, name = os.path.split(path)
    if _HASHES.search(name):
        name = _HASHES.sub(lambda m: f"{frame:0{len(m.group(0))}d}", name)
    elif several:
        stem, ext = os.path.splitext(name)
        name = f"{stem}{frame:04d}{ext}"
    return os.path.join(folder, name)


def _kind(path: str, scene, scene_format: bool) -> str:
    """How a frame is written: "layers" (a multilayer EXR, with the render passes), "exr"
    (linear RGBA), "view" (Blender's writer in the scene's format, through the colour
    management) or "png" (8-bit RGBA through it)."""
    if scene_format:
        fmt = scene.render.image_settings.file_format
        return {"OPEN_EXR_MULTILAYER": "layers", "OPEN_EXR": "exr"}.get(fmt, "view")
    ext = os.path.splitext(path)[1].lower()
    return "layers" if ext == ".exr" else "png" if ext == ".png" else "exr"


def writes_passes(path: str, scene, scene_format: bool = False) -> bool:
    """Whether write_frame puts the render passes into the file (a multilayer EXR)."""
    return _kind(path, scene, scene_format) == "layers"


def write_frame(path: str, result, scene, layer: str = "ViewLayer",
                scene_format: bool = False) -> None:
    """Write a render (core.integrator.RenderResult) of view layer `layer`.

    `scene_format`: as the scene's Output properties say (its file format, colour depth,
    compression...), as `blender -b` writes: an EXR scene-linear (a multilayer one with
    the render passes), any other format through the scene's colour management.
    Else by `path`'s extension: .exr linear (multilayer with the passes), .png 8-bit RGBA
    through the colour management."""
    from ..core.image_io import write_image, write_layers
    from ..core.render_passes import PASSES
    kind = _kind(path, scene, scene_format)
    if kind in ("view", "png"):
        _write_through_view(path, result.rgba, scene, force_png=kind == "png")
    elif kind == "layers" and result.passes:
        write_layers(path, layer, {"Combined": ("RGBA", result.rgba), **{
            name: (PASSES[name].channels, image) for name, image in result.passes.items()}})
    else:
        write_image(path, result.rgba)      # an EXR (another extension: a one-line error)


def _write_through_view(path: str, rgba: np.ndarray, scene, force_png: bool) -> None:
    """Blender's own writer, through the scene's colour management: in the scene's file
    format, or (force_png) as an 8-bit RGBA PNG."""
    import bpy
    h, w = rgba.shape[:2]
    image = bpy.data.images.new("tessera-output", w, h, alpha=True, float_buffer=True)
    fmt = scene.render.image_settings
    saved = (fmt.file_format, fmt.color_mode, fmt.color_depth)
    tmp = path + ".tmp" + os.path.splitext(path)[1]
    try:
        # Blender's float buffers are premultiplied, rows bottom first
        image.pixels.foreach_set(np.ascontiguousarray(rgba[::-1], np.float32).reshape(-1))
        if force_png:
            fmt.file_format, fmt.color_mode, fmt.color_depth = "PNG", "RGBA", "8"
        try:
            image.save_render(tmp, scene=scene)
        except RuntimeError as exc:
            raise OSError(f"cannot write {path!r}: {str(exc).strip() or 'write failed'}") from None
        try:
            os.replace(tmp, path)
        except OSError as exc:
            raise OSError(f"cannot write {path!r}: {exc.strerror or exc}") from None
    finally:
        if force_png:
            fmt.file_format, fmt.color_mode, fmt.color_depth = saved
        bpy.data.images.remove(image)
        if os.path.exists(tmp):
            os.remove(tmp)
