"""A Blender image's pixels as the exporter hands them to core/texture.py: Blender's own
buffer for a file, packed or generated image; each tile's file (or packed file) for a UDIM
image; the file of the scene's frame for an image sequence, numbered as Blender numbers
it; for a movie (or a packed sequence), the frame Blender's image user shows, decoded by
a separate Blender (Tessera has no video decoder, and Blender's `pixels` hold whichever
frame was read last) and kept in the precompute cache.

Every reader returns (pixels (H, W, 3 or 4) float32 with row 0 at the top, sRGB-encoded):
RGBA where the alpha is below 1 somewhere, and whether the colour is an 8-bit sRGB
image's, which Cycles interpolates before decoding; else scene linear. An image in any
other colour space is converted to scene linear by Blender's own OpenColorIO config
(through OpenImageIO), as Cycles converts such images when it loads them.
"""
from __future__ import annotations

import hashlib
import os
import re
import tempfile

import bpy
import numpy as np

from ..core.scene import SceneError
from .blender_output import blender_output_silenced
from .blender_process import run_script

_LAST_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def frame_number(image, user, frame: int):
    """The file number (sequence) or frame (movie) that image user `user` shows at scene
    frame `frame` (sequence_frame); None for a still image or without a user."""
    if image.source not in ("SEQUENCE", "MOVIE") or user is None:
        return None
    return sequence_frame(frame, user.frame_duration, user.frame_start, user.frame_offset,
                          user.use_cyclic)


def pixels_of(image, owner: str, log, number=None, disk=None):
    """(pixels, sRGB-encoded) of a still image, or of a sequence's or movie's frame
    `number` (frame_number's; None: Blender's current one)."""
    if number is not None and shown_by_image_user(image):
        return frame_data(image, number, owner, disk)
    return image_data(image, owner, log, number)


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
    """{tile number: (pixels, sRGB-encoded)} of a UDIM image, each tile's file or packed
    file read with OpenImageIO (Blender's `pixels` hold one tile)."""
    packed = {int(p.tile_number): p for p in image.packed_files}
    if packed:
        missing = sorted(int(t.number) for t in image.tiles if int(t.number) not in packed)
        if missing:
            raise SceneError(f"{owner}: UDIM image {image.name!r} is packed without tiles "
                             f"{', '.join(map(str, missing))}")
        return {int(t.number): packed_file_data(packed[int(t.number)], image, owner)
                for t in image.tiles}
    pattern = bpy.path.abspath(image.filepath_raw, library=image.library)
    if "<UDIM>" not in pattern:
        raise SceneError(f"{owner}: UDIM image {image.name!r} has no <UDIM> in its path "
                         f"({pattern})")
    return {int(t.number): file_data(pattern.replace("<UDIM>", str(t.number)), image, owner)
            for t in image.tiles}


def packed_file_data(packed, image, owner: str):
    """(pixels, sRGB-encoded) of one of an image's packed files (ImagePackedFile), its
    bytes read with OpenImageIO from a temporary file named like the original."""
    suffix = os.path.splitext(packed.filepath)[1] or ".png"
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "packed" + suffix)
        with open(path, "wb") as f:
            f.write(bytes(packed.packed_file.data))
        return file_data(path, image, owner)


def shown_by_image_user(image) -> bool:
    """Whether the image's pixels for a frame come from Blender's image user (frame_data):
    a movie, or a packed sequence (Blender packs one of its files)."""
    return image.source == "MOVIE" or (image.source == "SEQUENCE"
                                       and image.packed_file is not None)


# Run by a separate Blender: a Geometry Nodes Image Texture on one point reads the frame
# through an image user, which leaves it the image's last frame read: what `pixels` give.
_FRAME_SCRIPT = r"""
import sys
import bpy
import numpy as np
src, name, frame, out = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
with bpy.data.libraries.load(src) as (data_from, data_to):
    data_to.images = [name]
image = data_to.images[0]
mesh = bpy.data.meshes.new("point")
mesh.vertices.add(1)
obj = bpy.data.objects.new("point", mesh)
bpy.context.scene.collection.objects.link(obj)
tree = bpy.data.node_groups.new("frame", "GeometryNodeTree")
tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
texture = tree.nodes.new("GeometryNodeImageTexture")
texture.inputs["Image"].default_value = image
texture.inputs["Frame"].default_value = int(frame)
store = tree.nodes.new("GeometryNodeStoreNamedAttribute")
store.data_type = "FLOAT_COLOR"
store.inputs["Name"].default_value = "color"
tree.links.new(tree.nodes.new("NodeGroupInput").outputs[0], store.inputs["Geometry"])
tree.links.new(texture.outputs["Color"], store.inputs["Value"])
tree.links.new(store.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
obj.modifiers.new("frame", "NODES").node_group = tree
obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
w, h = image.size
if w * h == 0 or not image.has_data:
    sys.exit(f"frame {frame} of {name!r} could not be read")
buf = np.empty(len(image.pixels), np.float32)
image.pixels.foreach_get(buf)
np.savez(out, pixels=buf.reshape(h, w, -1), is_float=np.array(image.is_float))
"""
FRAME_FORMAT = 1


def frame_data(image, number: int, owner: str, disk=None):
    """(pixels, sRGB-encoded) of frame `number` of a movie or packed sequence
    (shown_by_image_user), as Blender's image user numbers frames (sequence_frame), kept
    in the precompute cache `disk` (the default one without)."""
    from ..core.precompute_cache import PrecomputeCache, content_key
    # a packed sequence's frames are still read from their files when they exist
    frame_file = (file_identity(sequence_path(image, number)) if image.source == "SEQUENCE"
                  else None)
    key = content_key("image_frame", source=source_key(image), frame=int(number),
                      frame_file=frame_file, blender=bpy.app.version_string,
                      format=FRAME_FORMAT)
    cache = PrecomputeCache(None) if disk is None else disk

    def build():
        with tempfile.TemporaryDirectory() as tmp:
            src, out = os.path.join(tmp, "image.blend"), os.path.join(tmp, "frame.npz")
            with blender_output_silenced():    # Blender logs its partial write's internals
                # absolute paths: a relative one would be read from the temporary folder
                bpy.data.libraries.write(src, {image}, path_remap="ABSOLUTE", fake_user=True)
            run_script(_FRAME_SCRIPT, [src, image.name, int(number), out], out,
                       f"{owner}: frame {number} of image {image.name!r} could not be read "
                       f"({image_path(image)})")
            with np.load(out, allow_pickle=False) as arrays:
                return {"pixels": arrays["pixels"], "is_float": arrays["is_float"]}

    def parse(arrays):
        px = np.asarray(arrays["pixels"], np.float32)
        if px.ndim != 3 or px.shape[2] not in (1, 2, 3, 4) or px.size == 0:
            raise ValueError(f"frame of shape {px.shape}")
        return px, bool(arrays["is_float"])
    px, is_float = cache.get_or_build("image_frame", key, build, parse)
    # Blender stores rows bottom first; core wants row 0 at the top.
    return _decoded(_channels(px[::-1]), image, owner, is_float, float_is_linear=True)


def source_key(image) -> str:
    """An image by its content's identity: packed bytes' hash, or the file's path, size
    and modification time."""
    if image.packed_file is not None:
        h = hashlib.sha256()
        for packed in image.packed_files:
            h.update(bytes(packed.packed_file.data))
        return "packed:" + h.hexdigest()
    return file_identity(bpy.path.abspath(image.filepath, library=image.library),
                         f"{image.source}:{tuple(image.size)}")


def file_identity(path: str, missing: str = "") -> str:
    """A file by its path, size and modification time (`missing` added when absent)."""
    try:
        st = os.stat(path)
        return f"file:{os.path.normpath(path)}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        return f"missing:{path}:{missing}"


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
