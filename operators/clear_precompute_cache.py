"""Clear Precompute Cache: delete the cached tessellations, convolution maps and
visibility caches in the folder the scene's settings name."""
from __future__ import annotations

import pathlib

import bpy

from ..addon.properties import render_settings
from ..core.precompute_cache import PrecomputeCache


def clear_cache(scene) -> tuple[int, pathlib.Path]:
    """(files removed, folder) for the scene's cache folder (empty setting: the default).
    Only Tessera's own entries go; other files in the folder stay."""
    # enabled whatever the scene's "use" toggle says: clearing was asked for explicitly
    cache = PrecomputeCache(render_settings(scene).precompute_cache_dir, enabled=True)
    return cache.clear(), cache.directory


class TESSERA_OT_clear_precompute_cache(bpy.types.Operator):
    bl_idname = "tessera.clear_precompute_cache"
    bl_label = "Clear Precompute Cache"
    bl_description = ("Delete the tessellations, convolution maps and visibility caches "
                      "stored in the cache folder; the next render builds them again")
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and hasattr(context.scene, "tessera")

    def invoke(self, context, event):
        # a shared folder may serve a render farm: ask before deleting from a button
        return context.window_manager.invoke_confirm(self, event)

    def execute(self, context):
        removed, folder = clear_cache(context.scene)
        if removed:
            self.report({'INFO'}, f"Tessera: removed {removed} precompute cache "
                        f"file{'s' if removed != 1 else ''} from {folder}")
        else:
            self.report({'INFO'}, f"Tessera: no precompute cache entries in {folder}")
        return {'FINISHED'}
