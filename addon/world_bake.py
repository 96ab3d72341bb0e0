"""Any World node tree, as Cycles shades it: baked to an equirectangular map.

Tessera reads a plain Background <- Environment Texture (<- Mapping) world directly. Any
other tree (a Sky Texture, gradients, mixes, procedural textures, colour nodes) is
rendered by Cycles itself through an equirectangular panoramic camera at the origin, in
a separate process (a render cannot start inside Blender's own render, and the baking
scene must not disturb the user's file). Each pixel is the world's radiance averaged
over the pixel (box filter), the texel Tessera's bilinear lookup then reads, in Cycles'
own equirectangular layout. The map is cached with the rest of the precompute, keyed by
a description of the node tree (every node's type, settings, input values, links, and
its images' files or pixels).

Where the camera's view changes faster than the map's rows follow (a Sky Texture's
horizon steps within a fraction of a degree), the same process bakes those rows again in
finer latitude bands, through the panoramic camera's latitude limits, and the camera
reads them instead (core/fine_bands.py). The rows are found on the map itself
(`fine_rows`), so a gradient's or a colour ramp's step is found as a sky's is. Lighting
reads the map: a glossy lobe averages over many rows (a mirror's reflection of the
horizon is as soft as the map).

A tree that reads a Light Path node's Is Camera Ray is baked twice: as the panoramic
camera's rays see it (what the camera shows), and with Is Camera Ray 0 (what lights the
scene: shadow and BSDF rays are not camera rays). Other Light Path outputs are baked as
camera rays see them, with a warning.
"""
from __future__ import annotations

import inspect
import json
import os
import tempfile

import numpy as np

from . import image_files
from .blender_output import blender_output_silenced
from .blender_process import run_script
from .node_links import follow, surface_node

BAKE_SAMPLES = 16
DEFAULT_WIDTH = 1024
MAX_WIDTH = 4096
# fine bands: rows per map row, samples per fine pixel (a sixteenth of a map pixel: 4
# is 64 per map pixel's area), the departure that calls for them, and at most how many
# map rows (about 11 degrees at 512 rows) get them
FINE_ROWS = 16
FINE_SAMPLES = 4
FINE_THRESHOLD = 0.005
MAX_FINE_ROWS = 32
FORMAT_VERSION = 2
# the panoramic camera's rotation (degrees) that puts Cycles' equirectangular image in the
# layout of an Environment Texture (found by baking one and comparing; tested)
CAMERA_ROTATION = (90.0, 0.0, 270.0)

_SCRIPT = r"""
import math, sys
import bpy
(src, name, out, width, height, samples, rx, ry, rz, mode, fine, fine_samples, threshold,
 most) = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
with bpy.data.libraries.load(src) as (data_from, data_to):
    data_to.worlds = [name]
scene = bpy.context.scene
scene.world = data_to.worlds[0]
if mode == "lighting":          # what shadow and BSDF rays see: not camera rays
    tree = scene.world.node_tree
    for link in list(tree.links):
        if link.from_node.type == "LIGHT_PATH" and link.from_socket.name == "Is Camera Ray":
            zero = tree.nodes.new("ShaderNodeValue")
            zero.outputs[0].default_value = 0.0
            tree.links.new(zero.outputs[0], link.to_socket)
cam = bpy.data.objects.new("bake", bpy.data.cameras.new("bake"))
scene.collection.objects.link(cam)
scene.camera = cam
cam.data.type, cam.data.panorama_type = "PANO", "EQUIRECTANGULAR"
cam.rotation_euler = tuple(math.radians(float(a)) for a in (rx, ry, rz))
r, c = scene.render, scene.cycles
r.engine, c.device, c.samples = "CYCLES", "CPU", int(samples)
c.use_denoising = c.use_adaptive_sampling = False
c.pixel_filter_type, c.filter_width = "BOX", 1.0
c.seed = 0
r.resolution_x, r.resolution_y, r.resolution_percentage = int(width), int(height), 100
r.film_transparent = False
r.use_persistent_data = True  # the fine bands reuse the synced world (a sky's tables: ~1.5 s)
r.image_settings.file_format, r.image_settings.color_depth = "OPEN_EXR", "32"
r.filepath = out
bpy.ops.render.render(write_still=True)
if int(fine):                   # finer rows where the map's rows change too fast
    import json
    bands = []
    baked = bpy.data.images.load(out)
    px = np.empty(len(baked.pixels), np.float32)
    baked.pixels.foreach_get(px)
    h, w = int(height), int(width)
    top_first = px.reshape(h, w, 4)[::-1, :, :3]     # Blender's rows count from the bottom
    for i, (r0, r1) in enumerate(fine_rows(top_first, float(threshold), int(most))):
        cam.data.latitude_max = math.pi / 2 - r0 * math.pi / h
        cam.data.latitude_min = math.pi / 2 - r1 * math.pi / h
        r.resolution_y = (r1 - r0) * int(fine)
        c.samples = int(fine_samples)
        r.filepath = f"{out}.band{i}.exr"
        bpy.ops.render.render(write_still=True)
        bands.append([r0, r1, r.filepath])
    with open(out + ".bands.json", "w") as f:
        json.dump(bands, f)
"""


def needs_bake(tree) -> bool:
    """A world tree Tessera cannot read directly (see export._export_world)."""
    node, _ = surface_node(tree)
    if node is None:
        return False                        # black, as Cycles renders it
    if node.mute or node.type not in ("BACKGROUND", "EMISSION"):
        return True
    if follow(node.inputs["Strength"]) is not None:
        return True
    src = follow(node.inputs["Color"])
    if src is None:
        return False
    tex, out = src
    if tex.type != "TEX_ENVIRONMENT" or tex.mute or out.name != "Color":
        return True
    if tex.projection != "EQUIRECTANGULAR":
        return True
    vec = follow(tex.inputs["Vector"])
    if vec is None:
        return False
    n, sock = vec
    if n.type == "TEX_COORD":
        return sock.name != "Generated"
    if n.type != "MAPPING" or n.mute or any(follow(n.inputs[k]) is not None
                                            for k in ("Location", "Rotation", "Scale")
                                            if k in n.inputs):
        return True
    inner = follow(n.inputs["Vector"])
    return inner is not None and not (inner[0].type == "TEX_COORD"
                                      and inner[1].name == "Generated")


def bake_world(world, log, disk=None) -> tuple[np.ndarray, np.ndarray | None, tuple]:
    """(lighting, camera, bands): (H, W, 3) float32 linear radiance of `world`, row 0 at
    the top (Strength included), as it lights the scene and, where a Light Path's Is
    Camera Ray makes it differ, as the camera sees it (else None); and the camera's fine
    bands (scene.FineBand). Kept in the precompute cache `disk` (the default one
    without)."""
    tree = world.node_tree
    used = _light_path_outputs(tree)
    if used - {"Is Camera Ray"}:
        log(f"world {world.name!r}: its Light Path {', '.join(sorted(used - {'Is Camera Ray'}))} "
            "are baked as camera rays see them; the same map lights the scene")
    camera, bands = _baked(world, "camera", disk)
    if "Is Camera Ray" not in used:
        return camera, None, bands
    return _baked(world, "lighting", disk)[0], camera, bands


def _baked(world, mode: str, disk) -> tuple[np.ndarray, tuple]:
    """The bake of `world` as camera rays ("camera") or the scene's rays ("lighting") see
    it, and its fine bands (scene.FineBand; only the camera's, and only where the tree reads
    no image: an image's own rows are its detail)."""
    from ..core.precompute_cache import PrecomputeCache, content_key
    from ..core.scene import FineBand
    import bpy
    width = _width(world.node_tree)
    height = width // 2
    fine = FINE_ROWS if mode == "camera" and not _images(world.node_tree) else 0
    key = content_key("world_bake", tree=describe(world.node_tree), width=width,
                      samples=BAKE_SAMPLES, blender=bpy.app.version_string,
                      format=FORMAT_VERSION, mode=mode, fine=fine,
                      fine_samples=FINE_SAMPLES, threshold=FINE_THRESHOLD,
                      most=MAX_FINE_ROWS)
    cache = PrecomputeCache(None) if disk is None else disk

    def build():
        image, rows, bands = _render(world, width, height, mode, fine)
        return {"image": image, "band_rows": rows, "bands": bands}

    def parse(arrays):
        img = np.asarray(arrays["image"], np.float32)
        rows = np.asarray(arrays["band_rows"], np.int64).reshape(-1, 2)
        fine_px = np.asarray(arrays["bands"], np.float32)
        spans = rows[:, 1] - rows[:, 0]
        if (img.shape != (height, width, 3) or not np.isfinite(img).all()
                or (rows.size and (rows.min() < 0 or rows.max() > height or spans.min() < 1))
                or fine_px.shape != (int(spans.sum()) * fine, width, 3)
                or not np.isfinite(fine_px).all()):
            raise ValueError(f"baked world of shape {img.shape}, bands {rows.tolist()} "
                             f"of shape {fine_px.shape}")
        stops = np.cumsum(spans * fine)
        return img, tuple(FineBand(1.0 - r1 / height, 1.0 - r0 / height, px)
                          for (r0, r1), px in zip(rows.tolist(), np.split(fine_px, stops[:-1])))
    return cache.get_or_build("world_bake", key, build, parse)


def _render(world, width: int, height: int, mode: str = "camera",
            fine: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(map (height, width, 3), band rows (n, 2) [start, stop) of the map's rows, the
    bands' pixels stacked (fine rows per map row, width, 3)), row 0 at the top."""
    import bpy
    from ..core.image_io import read_image
    with tempfile.TemporaryDirectory() as tmp:
        src, out = os.path.join(tmp, "world.blend"), os.path.join(tmp, "world.exr")
        with blender_output_silenced():    # Blender logs its partial write's internals
            # absolute paths: a relative one would be read from the temporary folder
            bpy.data.libraries.write(src, {world}, path_remap="ABSOLUTE", fake_user=True)
        run_script(_SCRIPT_WITH_ROWS, [src, world.name, out, width, height, BAKE_SAMPLES,
                                       *CAMERA_ROTATION, mode, fine, FINE_SAMPLES,
                                       FINE_THRESHOLD, MAX_FINE_ROWS],
                   out, f"world {world.name!r}: baking it with Cycles failed")
        img = _finite(read_image(out)[..., :3])
        bands = []
        if fine:
            with open(out + ".bands.json") as f:
                bands = json.load(f)
        rows = np.array([b[:2] for b in bands], np.int64).reshape(-1, 2)
        fine_px = [_finite(read_image(b[2])[..., :3]) for b in bands]
    return (img, rows, np.concatenate(fine_px) if fine_px
            else np.zeros((0, width, 3), np.float32))


def _finite(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0))


def fine_rows(image: np.ndarray, threshold: float, most: int) -> list:
    """[start, stop) ranges of the map's rows (top first) that change faster than a
    bilinear lookup between rows follows: where a row's mean departs from the mean of its
    two neighbours' by more than `threshold` of its level (a step, or a bend, across the
    row). The `most` rows that depart most, each widened by a row on both sides so that a
    band's edges lie where the rows agree. (The bake's own process runs it too, after
    `import numpy as np`.)"""
    level = np.asarray(image, np.float64).mean(axis=tuple(range(1, np.ndim(image))))
    between = 0.5 * (level[:-2] + level[2:])
    scale = np.maximum(0.5 * (np.abs(level[1:-1]) + np.abs(between)),
                       1e-6 * max(float(np.abs(level).max(initial=0.0)), 1e-30))
    departs = np.abs(level[1:-1] - between) / scale
    rows = np.flatnonzero(departs > threshold)
    rows = rows[np.argsort(departs[rows], kind="stable")[::-1][:most]] + 1
    flagged = np.zeros(level.size + 2, np.int8)
    for step in (-1, 0, 1):
        flagged[1 + np.clip(rows + step, 0, level.size - 1)] = 1
    edges = np.diff(flagged)
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


_SCRIPT_WITH_ROWS = "import numpy as np\n" + inspect.getsource(fine_rows) + _SCRIPT


def _images(tree) -> list:
    return [n.image for n in tree.nodes
            if n.type in ("TEX_ENVIRONMENT", "TEX_IMAGE") and n.image is not None]


def _width(tree) -> int:
    """The map's width: the widest image the tree reads (its detail), else DEFAULT_WIDTH."""
    widths = [image.size[0] for image in _images(tree)]
    width = max(widths) if widths else DEFAULT_WIDTH
    return int(min(MAX_WIDTH, max(64, width)) // 2 * 2)


def _light_path_outputs(tree) -> set:
    """The names of the Light Path outputs the tree reads."""
    return {link.from_socket.name for link in tree.links
            if link.from_node.type == "LIGHT_PATH" and link.is_valid}


def describe(tree) -> str:
    """Every node's type, settings and input values, the links, and the images' sources:
    what the baked map depends on."""
    parts = []
    for node in sorted(tree.nodes, key=lambda n: n.name):
        props = []
        for prop in node.bl_rna.properties:
            if prop.identifier in ("rna_type", "name", "label", "location", "width", "height",
                                   "dimensions", "select", "show_options", "show_preview",
                                   "show_texture", "hide", "parent", "color", "use_custom_color",
                                   "location_absolute", "width_hidden", "bl_idname", "bl_label",
                                   "bl_description", "bl_icon", "bl_static_type",
                                   "bl_width_default", "bl_width_min", "bl_width_max",
                                   "bl_height_default", "bl_height_min", "bl_height_max",
                                   "internal_links", "inputs", "outputs", "type", "warning_propagation",
                                   "color_tag"):
                continue
            try:
                value = getattr(node, prop.identifier)
            except AttributeError:
                continue
            props.append(f"{prop.identifier}={_value(value)}")
        inputs = [f"{s.identifier}={_value(getattr(s, 'default_value', None))}" for s in node.inputs]
        parts.append(f"{node.type}:{node.name}:{';'.join(props)}:{';'.join(inputs)}")
        if node.type == "GROUP" and node.node_tree is not None:
            parts.append("{" + describe(node.node_tree) + "}")
    for link in tree.links:
        parts.append(f"link:{link.from_node.name}.{link.from_socket.identifier}->"
                     f"{link.to_node.name}.{link.to_socket.identifier}:{link.is_muted}")
    return "\n".join(parts)


def _value(v) -> str:
    if v is None or isinstance(v, (bool, int, float, str)):
        return repr(v)
    if hasattr(v, "bl_rna") and v.__class__.__name__ == "Image":
        return image_files.source_key(v)
    if hasattr(v, "elements"):              # a colour ramp
        return repr([(e.position, tuple(e.color)) for e in v.elements]) + v.interpolation
    if hasattr(v, "bl_rna"):
        return getattr(v, "name", v.__class__.__name__)
    try:
        return repr(tuple(v))
    except TypeError:
        return repr(v)
