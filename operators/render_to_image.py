"""Render to Image: a Tessera render of the active scene into a float image in
bpy.data.images. It is a real render by the TESSERA engine (Blender's render depsgraph:
render visibility, render modifier levels, the Render Region), taken from the engine
instead of the Render Result, whose pixels Python cannot read."""
from __future__ import annotations

import time

import bpy
from bpy.props import StringProperty

from ..addon.engine import captured_results
from ..addon.reporting import failure_message
from .images import show_image, write_float_image

DEFAULT_IMAGE = "Tessera Render"


class RenderFailed(Exception):
    """Blender's render ended with an error (the engine has reported it)."""


def render_into_image(context, image_name: str):
    """Render the context's scene and view layer with Tessera into image `image_name`.
    Returns (image, RenderResult, wall seconds). Raises RenderFailed."""
    scene, layer = context.scene, context.view_layer
    if not layer.use:
        raise RenderFailed(f"view layer {layer.name!r} is disabled for rendering")
    t0 = time.perf_counter()
    engine_before = scene.render.engine
    # for this render only: Tessera, and only the active view layer (Blender's `layer`
    # argument doesn't limit a render to one)
    others = [v for v in scene.view_layers if v.use and v != layer]
    scene.render.engine = "TESSERA"
    for v in others:
        v.use = False
    try:
        with captured_results() as results:
            try:
                bpy.ops.render.render()
            except RuntimeError as e:          # the engine's error_set, or Blender's own
                message = str(e).strip().removeprefix("Error: ").removeprefix("Tessera: ")
                raise RenderFailed(message) from None
    finally:
        scene.render.engine = engine_before
        for v in others:
            v.use = True
    mine = [result for name, result in results if name == layer.name]
    if not mine:
        raise RenderFailed("the render was cancelled")
    result = mine[-1]
    image = write_float_image(image_name, result.rgba)
    return image, result, time.perf_counter() - t0


def summary(image, result, seconds: float) -> str:
    return (f"Tessera: {result.stats.summary()}; {seconds:.2f} s in all -> image "
            f"{image.name!r}")


class TESSERA_OT_render_to_image(bpy.types.Operator):
    bl_idname = "tessera.render_to_image"
    bl_label = "Render to Image"
    bl_description = ("Render the active scene and view layer with Tessera and its settings "
                      "into a float image (see it in an Image Editor), without opening the "
                      "render window")
    bl_options = {'REGISTER'}

    image_name: StringProperty(
        name="Image", default=DEFAULT_IMAGE,
        description="Image to render into: reused (and resized) if it exists, else created")

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "tessera")

    def execute(self, context):
        try:
            image, result, seconds = render_into_image(context, self.image_name)
        except Exception as e:
            self.report({'ERROR'}, f"Tessera: {failure_message(e, RenderFailed)}")
            return {'CANCELLED'}
        show_image(context, image)
        self.report({'INFO'}, summary(image, result, seconds))
        return {'FINISHED'}
