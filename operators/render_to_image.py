"""Render to Image: a Tessera render of the active scene into a float image, without the
render window (the engine's path: same export, same settings, same image)."""
from __future__ import annotations

import time
import traceback

import bpy
from bpy.props import StringProperty

from ..addon.pipeline import render_depsgraph
from ..addon.properties import render_settings
from ..core.scene import SceneError
from .images import show_image, write_float_image
from .progress import Progress
from ..addon.reporting import warnings_reported

DEFAULT_IMAGE = "Tessera Render"


def render_into_image(context, image_name: str):
    """Render the context's scene with its Tessera settings into image `image_name`.
    Returns (image, RenderResult, wall seconds). Raises SceneError / ValueError."""
    settings = render_settings(context.scene).validate()
    t0 = time.perf_counter()
    with Progress(context.window_manager) as progress:
        result = render_depsgraph(context.evaluated_depsgraph_get(), settings,
                                  progress=progress)
    image = write_float_image(image_name, result.rgba)
    return image, result, time.perf_counter() - t0


def summary(image, result, seconds: float) -> str:
    st = result.stats
    w, h = st["resolution"]
    spp = st["samples_per_pixel"]
    samples = (f"{spp['min']}" if spp["min"] == spp["max"] else f"{spp['min']}-{spp['max']}")
    stopped = ", stopped early" if st["stopped_early"] else ""
    return (f"Tessera: {w}x{h}, {samples} spp ({st['strategy']}{stopped}) in {seconds:.2f} s "
            f"(rendering {st['time']['render']:.2f} s) -> image {image.name!r}")


class TESSERA_OT_render_to_image(bpy.types.Operator):
    bl_idname = "tessera.render_to_image"
    bl_label = "Render to Image"
    bl_description = ("Render the active scene with Tessera and its settings into a float "
                      "image (see it in an Image Editor), without opening the render window")
    bl_options = {'REGISTER'}

    image_name: StringProperty(
        name="Image", default=DEFAULT_IMAGE,
        description="Image to render into: reused (and resized) if it exists, else created")

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "tessera")

    def execute(self, context):
        try:
            with warnings_reported(self) as notes:
                image, result, seconds = render_into_image(context, self.image_name)
                notes.extend(result.stats["warnings"])
        except (SceneError, ValueError) as e:          # the scene or the settings: say why
            self.report({'ERROR'}, f"Tessera: {e}")
            return {'CANCELLED'}
        except Exception as e:      # a bug must end in a message, never in a dead Blender
            traceback.print_exc()
            self.report({'ERROR'}, f"Tessera: internal error ({type(e).__name__}: {e}); "
                        "see the console")
            return {'CANCELLED'}
        show_image(context, image)
        self.report({'INFO'}, summary(image, result, seconds))
        return {'FINISHED'}
