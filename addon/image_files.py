"""A Blender image's pixels as the exporter hands them to core/texture.py: Blender's own
buffer for a file, packed or generated image; each tile's file for a UDIM image; the
file of the scene's frame for an image sequence, numbered as Blender numbers it.

Every reader returns (pixels (H, W, 3 or 4) float32 with row 0 at the top, sRGB-encoded):
RGBA where the alpha is below 1 somewhere, and whether the colour is an 8-bit sRGB
image's, which Cycles interpolates before decoding; else scene linear. An image in any
other colour space is converted to scene linear by Blender's own OpenColorIO config
(through OpenImageIO), as Cycles converts such images when it loads them.
"""
from __future__ import annotations

import os
import re

import bpy
import numpy as np

from ..core.scene import SceneError

_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def image_data(image, owner: str, log, sequence_number=None):
    """The pixels of `image`; of a sequence, those of file `sequence_number`
    (sequence_frame's, or None: Blender's current one)."""
    if sequence_number is not None:
        return file_data(sequence_path(image, sequence_number), image, owner)
    if image.source not in ("FILE", "GENERATED"):
        log(f"{owner}: image {image.name!r} source {image.source}: only its "
            "current frame is used")
    w, h = image.size  # reading the size loads the image
    if w * h == 0:
        image.reload()
        w, h = image.size
    if w * h == 0 or not image.has_data:
        raise SceneError(f"{owner}: image {image.name!r} could not be loaded "
                         f"(file missing or unreadable: {image_path(image)})")
    n = len(image.pixels)
    channels = n // (w * h)
    buf = np.empty(n, np.float32)
    image.pixels.foreach_get(buf)
    # Blender stores rows bottom first; core wants row 0 at the top.
    px = buf.reshape(h, w, channels)[::-1]
    # Float buffers are converted to scene linear when Blender loads them; byte buffers
    # come back as stored (value / 255), still in the image's colour space.
    return _decoded(_channels(px), image, owner, image.is_float, float_is_linear=True)


def udim_tiles(image, owner: str, log) -> dict:
    """{tile number: (pixels, sRGB-encoded)} of a UDIM image, each tile's file read with
    OpenImageIO (Blender's `pixels` hold one tile)."""
    pattern = bpy.path.abspath(image.filepath_raw, library=image.library)
    if "<UDIM>" not in pattern:
        raise SceneError(f"{owner}: UDIM image {image.name!r} has no <UDIM> in its path "
                         f"({pattern}); packed tiles are not supported")
    return {int(t.number): file_data(pattern.replace("<UDIM>", str(t.number)), image, owner)
            for t in image.tiles}


def sequence_frame(frame: int, duration: int, start: int, offset: int, cyclic: bool) -> int:
    """The number of the file an image sequence shows at scene frame `frame` (Blender's
    image user: frames from `start` on, `duration` of them, then held or, `cyclic`,
    repeated; `offset` added last)."""
    if duration <= 0:
        return offset
    f = frame - start + 1
    if cyclic:
        f %= duration
        if f == 0:
            f = duration
    else:
        f = min(max(f, 0), duration)
    return f + offset


def sequence_path(image, number: int) -> str:
    """The image's file path with its last number (the frame) replaced by `number`, padded
    to the same width, as Blender's sequence paths are."""
    path = bpy.path.abspath(image.filepath, library=image.library)
    folder, name = os.path.split(path)
    match = _LAST_NUMBER.search(name)
    if match is None:
        return path
    digits = match.group(1)
    name = name[:match.start()] + f"{number:0{len(digits)}d}" + name[match.end():]
    return os.path.join(folder, name)


def file_data(path: str, image, owner: str):
    """(pixels, sRGB-encoded) of one image file, in `image`'s colour space."""
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(path)
    if buf.has_error:
        raise SceneError(f"{owner}: image {image.name!r} could not be read ({path})")
    px = _channels(np.asarray(buf.get_pixels(oiio.FLOAT), np.float32))
    is_float = buf.spec().format.basetype in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE)
    return _decoded(px, image, owner, is_float, float_is_linear=False)


def image_path(image) -> str:
    if image.packed_file is not None:
        return "<packed>"
    return os.path.normpath(bpy.path.abspath(image.filepath, library=image.library)) \
        if image.filepath else "<no path>"


def _decoded(px: np.ndarray, image, owner: str, is_float: bool, float_is_linear: bool):
    """(pixels, sRGB-encoded) of pixels stored in `image`'s colour space: as they are
    when linear (or float and already converted, `float_is_linear`), left encoded for an
    8-bit sRGB image (Cycles interpolates before decoding), else converted."""
    name = image.colorspace_settings.name
    if _linear(image) or (is_float and float_is_linear):
        return px, False
    if name == "sRGB" and not is_float:
        return px, True
    return _to_scene_linear(px, name, image, owner), False


def _to_scene_linear(px: np.ndarray, name: str, image, owner: str) -> np.ndarray:
    """RGB of `px` from colour space `name` to scene linear by Blender's OCIO config."""
    import OpenImageIO as oiio
    # Blender's config, or the one $OCIO names (Blender reads it too)
    config = os.environ.get("OCIO") or os.path.join(
        bpy.utils.system_resource("DATAFILES", path="colormanagement"), "config.ocio")
    h, w, c = px.shape
    rgb = oiio.ImageBuf(oiio.ImageSpec(w, h, 3, oiio.FLOAT))
    rgb.set_pixels(oiio.ROI(0, w, 0, h, 0, 1, 0, 3), np.ascontiguousarray(px[..., :3]))
    out = oiio.ImageBufAlgo.colorconvert(rgb, name, "scene_linear", colorconfig=config)
    if out.has_error:
        raise SceneError(f"{owner}: image {image.name!r}: its colour space {name!r} cannot "
                         f"be converted ({out.geterror()})")
    converted = np.array(px)
    converted[..., :3] = np.asarray(out.get_pixels(oiio.FLOAT), np.float32).reshape(h, w, 3)
    return converted


def _linear(image) -> bool:
    cs = image.colorspace_settings
    return cs.is_data or cs.name in ("Linear Rec.709", "scene_linear")


def _channels(px: np.ndarray) -> np.ndarray:
    """RGB, or RGBA when the alpha is below 1 somewhere (cut-outs); grey images as RGB."""
    if px.shape[2] >= 3:
        rgb = px[..., :3]
    else:
        rgb = np.repeat(px[..., :1], 3, axis=2)
    if px.shape[2] == 4 and (px[..., 3] < 1.0).any():
        rgb = px
    return np.ascontiguousarray(rgb, dtype=np.float32)
