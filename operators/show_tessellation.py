"""Show Tessellation: the World's HDRI cut into the scene's M spherical triangles, as an
equirectangular image, each triangle tinted by the region sampler's probability for an
up-facing diffuse surface. What to look at when choosing M.

The weights and the picture are core's (core/region_weights.py,
core/tessellation_picture.py); this module reads the scene and writes the image."""
from __future__ import annotations

import dataclasses

import bpy
import numpy as np
from bpy.props import IntProperty, StringProperty

from ..addon.export import export_world
from ..addon.properties import render_settings
from ..addon.reporting import failure_message, warnings_reported
from ..core.environment import Environment
from ..core.precompute_cache import PrecomputeCache
from ..core.region_weights import diffuse_plan, up_facing_probabilities
from ..core.tessellation_picture import TessellationPicture, tessellation_picture
from .images import show_image, write_float_image
from .progress import Progress

DEFAULT_IMAGE = "Tessera Tessellation"
MAX_WIDTH = 1024


@dataclasses.dataclass
class TessellationView:
    picture: TessellationPicture
    probabilities: np.ndarray     # (T,) per triangle, sums to 1
    regions: int                  # M
    constant_world: bool


def tessellation_view(context, width: int = MAX_WIDTH) -> TessellationView:
    """Build (or read from the precompute cache) the scene's tessellation and its
    up-facing diffuse weights, and draw them. Raises SceneError / ValueError."""
    settings = render_settings(context.scene).validate()
    with Progress(context.window_manager) as progress:
        cache = PrecomputeCache.for_settings(settings)
        environment = Environment(export_world(context.evaluated_depsgraph_get().scene_eval,
                                               cache))
        plan = diffuse_plan(environment, settings.regions, settings.map_res, cache)
        progress(0.8)
        probabilities = up_facing_probabilities(plan, settings.use_horizon_split)
        picture = tessellation_picture(environment, plan.tessellation, probabilities,
                                       min(int(width), MAX_WIDTH))
    return TessellationView(picture, probabilities, plan.tessellation.regions,
                            environment.is_constant)


def summary(view: TessellationView, image) -> str:
    p = view.probabilities
    used = p[p > 0]
    below = p.size - used.size
    return (f"Tessera: {view.regions} regions, {p.size} triangles; up-facing diffuse "
            f"weights {used.min():.2e} to {used.max():.2e}"
            + (f", {below} below the horizon" if below else "")
            + f" -> image {image.name!r} {image.size[0]}x{image.size[1]}")


class TESSERA_OT_show_tessellation(bpy.types.Operator):
    bl_idname = "tessera.show_tessellation"
    bl_label = "Show Tessellation"
    bl_description = ("Draw the World's HDRI with the spherical triangles the region "
                      "sampler cuts it into (Regions setting), each tinted by how likely "
                      "it is sampled for an up-facing diffuse surface (shadows left out)")
    bl_options = {'REGISTER'}

    image_name: StringProperty(
        name="Image", default=DEFAULT_IMAGE,
        description="Image to draw into: reused (and resized) if it exists, else created")
    width: IntProperty(
        name="Width", default=MAX_WIDTH, min=64, max=MAX_WIDTH, subtype="PIXEL",
        description="Width of the equirectangular image (its height is half of it)")

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "tessera")

    def execute(self, context):
        try:
            with warnings_reported(self):
                view = tessellation_view(context, self.width)
                image = write_float_image(self.image_name, view.picture.rgba)
        except Exception as e:      # a bug too must end in a message, never a dead Blender
            self.report({'ERROR'}, f"Tessera: {failure_message(e)}")
            return {'CANCELLED'}
        if view.constant_world:
            self.report({'WARNING'}, "Tessera: the world is a constant colour, so renders "
                        "sample the BSDF and do not use these regions")
        show_image(context, image)
        self.report({'INFO'}, summary(view, image))
        return {'FINISHED'}
