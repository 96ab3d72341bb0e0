"""Tessera's operators (registered by the extension): one module per operator.

UI buttons: tessera.render_to_image, tessera.clear_precompute_cache,
tessera.show_tessellation.
"""
import bpy

from .clear_precompute_cache import TESSERA_OT_clear_precompute_cache
from .render_to_image import TESSERA_OT_render_to_image
from .show_tessellation import TESSERA_OT_show_tessellation

CLASSES = (TESSERA_OT_render_to_image, TESSERA_OT_clear_precompute_cache,
           TESSERA_OT_show_tessellation)


def register():
    try:
        for cls in CLASSES:
            bpy.utils.register_class(cls)
    except Exception:
        unregister()            # the extension's register() only undoes whole modules
        raise


def unregister():
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
