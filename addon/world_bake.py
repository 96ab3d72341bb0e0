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

A tree that reads a Light Path node's Is Camera Ray is baked twice: as the panoramic
camera's rays see it (what the camera shows), and with Is Camera Ray 0 (what lights the
scene: shadow and BSDF rays are not camera rays). Other Light Path outputs are baked as
camera rays see them, with a warning.
"""
from __future__ import annotations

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
FORMAT_VERSION = 1
# the panoramic camera's rotation (degrees) that puts Cycles' equirectangular image in the
# layout of an Environment Texture (found by baking one and comparing; tested)
CAMERA_ROTATION = (90.0, 0.0, 270.0)

_SCRIPT = r"""
import math, sys
import bpy
src, name, out, width, height, samples, rx, ry, rz, mode = sys.argv[sys.argv.index("--") + 1:]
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
r.image_settings.file_format, r.image_settings.color_depth = "OPEN_EXR", "32"
r.filepath = out
bpy.ops.render.render(write_still=True)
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


def bake_world(world, log, disk=None) -> tuple[np.ndarray, np.ndarray | None]:
    """(lighting, camera): (H, W, 3) float32 linear radiance of `world`, row 0 at the top
    (Strength included), as it lights the scene and, where a Light Path's Is Camera Ray
    makes it differ, as the camera sees it (else None). Kept in the precompute cache
    `disk` (the default one without)."""
    tree = world.node_tree
    used = _light_path_outputs(tree)
    if used - {"Is Camera Ray"}:
        log(f"world {world.name!r}: its Light Path {', '.join(sorted(used - {'Is Camera Ray'}))} "
            "are baked as camera rays see them; the same map lights the scene")
    camera = _baked(world, "camera", disk)
    if "Is Camera Ray" not in used:
        return camera, None
    return _baked(world, "lighting", disk), camera


def _baked(world, mode: str, disk) -> np.ndarray:
    """The bake of `world` as camera rays ("camera") or the scene's rays ("lighting") see it."""
    from ..core.precompute_cache import PrecomputeCache, content_key
    import bpy
    width = _width(world.node_tree)
    height = width // 2
    key = content_key("world_bake", tree=describe(world.node_tree), width=width,
                      samples=BAKE_SAMPLES, blender=bpy.app.version_string,
                      format=FORMAT_VERSION, mode=mode)
    cache = PrecomputeCache(None) if disk is None else disk

    def build():
        return {"image": _render(world, width, height, mode)}

    def parse(arrays):
        img = np.asarray(arrays["image"], np.float32)
        if img.shape != (height, width, 3) or not np.isfinite(img).all():
            raise ValueError(f"baked world of shape {img.shape}")
        return img
    return cache.get_or_build("world_bake", key, build, parse)


def _render(world, width: int, height: int, mode: str = "camera") -> np.ndarray:
    import bpy
    from ..core.image_io import read_image
    with tempfile.TemporaryDirectory() as tmp:
        src, out = os.path.join(tmp, "world.blend"), os.path.join(tmp, "world.exr")
        with blender_output_silenced():    # Blender logs its partial write's internals
            # absolute paths: a relative one would be read from the temporary folder
            bpy.data.libraries.write(src, {world}, path_remap="ABSOLUTE", fake_user=True)
        run_script(_SCRIPT, [src, world.name, out, width, height, BAKE_SAMPLES,
                             *CAMERA_ROTATION, mode],
                   out, f"world {world.name!r}: baking it with Cycles failed")
        img = read_image(out)[..., :3]
    return np.ascontiguousarray(np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0))


def _width(tree) -> int:
    """The map's width: the widest image the tree reads (its detail), else DEFAULT_WIDTH."""
    widths = [n.image.size[0] for n in tree.nodes
              if n.type in ("TEX_ENVIRONMENT", "TEX_IMAGE") and n.image is not None]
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
