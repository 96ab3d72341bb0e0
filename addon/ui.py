"""Tessera's panels in Render and View Layer Properties, and Blender's own panels that
apply to it (Output, Format, Dimensions, Color Management, materials, World, camera)."""
from __future__ import annotations

import bpy

ENGINE = "TESSERA"

# Blender's panels that work unchanged for Tessera (missing ones, in other versions, are
# skipped). Mesh and camera data panels that every engine shows are added by prefix.
BLENDER_PANELS = (
    "RENDER_PT_format", "RENDER_PT_frame_range", "RENDER_PT_time_stretching",
    "RENDER_PT_output", "RENDER_PT_output_color_management", "RENDER_PT_output_pixel_density",
    "RENDER_PT_encoding", "RENDER_PT_encoding_video", "RENDER_PT_encoding_audio",
    "RENDER_PT_post_processing", "RENDER_PT_stamp", "RENDER_PT_stamp_note",
    "RENDER_PT_stamp_burn", "RENDER_PT_color_management",
    "RENDER_PT_color_management_display_settings", "RENDER_PT_color_management_curves",
    "RENDER_PT_color_management_white_balance", "RENDER_PT_color_management_working_space",
    "RENDER_PT_color_management_advanced", "RENDER_PT_simplify", "RENDER_PT_simplify_render",
    "VIEWLAYER_PT_context_layer", "OBJECT_PT_visibility",
    "EEVEE_MATERIAL_PT_context_material", "EEVEE_MATERIAL_PT_surface",
    "EEVEE_MATERIAL_PT_viewport_settings", "MATERIAL_PT_custom_props", "EEVEE_WORLD_PT_surface",
)
# lamps and light probes: Tessera lights by the World alone
_LIGHTING_DATA = ("DATA_PT_light", "DATA_PT_context_light", "DATA_PT_custom_props_light",
                  "DATA_PT_spot", "DATA_PT_cone", "DATA_PT_area", "DATA_PT_preview")
_added_to: list = []     # the panels given ENGINE, to take it back exactly


class _TesseraPanel:
    bl_space_type = "PROPERTIES"
    bl_region_type = "WINDOW"
    bl_context = "render"
    COMPAT_ENGINES = {ENGINE}

    @classmethod
    def poll(cls, context):
        return context.engine in cls.COMPAT_ENGINES

    def prepare(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        return layout, context.scene.tessera


def _switch_and_its_settings(col, p, switch: str, *settings: str) -> None:
    """A checkbox, then the settings it governs, greyed out while it is off."""
    col.prop(p, switch)
    sub = col.column()
    sub.active = getattr(p, switch)
    for name in settings:
        sub.prop(p, name)


class TESSERA_PT_sampling(_TesseraPanel, bpy.types.Panel):
    bl_label = "Sampling"

    def draw(self, context):
        layout, p = self.prepare(context)
        col = layout.column()
        col.prop(p, "samples")
        col.prop(p, "time_limit")
        col.prop(p, "seed")
        col.prop(p, "sample_pattern")
        col.separator()
        col.prop(p, "strategy")
        col.prop(p, "light_samples")
        col.prop(p, "use_light_sample_split")
        col.prop(p, "use_irradiance_control")
        col.separator()
        _switch_and_its_settings(col, p, "use_adaptive_sampling", "adaptive_threshold",
                                 "adaptive_min_samples")
        if p.samples == 0 and p.time_limit <= 0:
            col.label(text="Set samples, a time limit, or both", icon="ERROR")


class _RegionsPanel(_TesseraPanel):
    """Settings that only the regions strategy (and auto, which may choose it) reads."""

    @classmethod
    def poll(cls, context):
        return super().poll(context) and context.scene.tessera.strategy in ("regions", "auto")


class TESSERA_PT_regions(_RegionsPanel, bpy.types.Panel):
    bl_label = "Regions"

    def draw(self, context):
        layout, p = self.prepare(context)
        col = layout.column()
        col.prop(p, "regions")
        col.prop(p, "map_res")
        col.prop(p, "use_horizon_split")
        layout.operator("tessera.show_tessellation", icon="MESH_ICOSPHERE")


class TESSERA_PT_visibility_cache(_RegionsPanel, bpy.types.Panel):
    bl_label = "Visibility Cache"
    bl_options = {"DEFAULT_CLOSED"}

    def draw_header(self, context):
        self.layout.prop(context.scene.tessera, "use_visibility_cache", text="")

    def draw(self, context):
        layout, p = self.prepare(context)
        col = layout.column()
        col.active = p.use_visibility_cache
        col.prop(p, "visibility_resolution")
        col.prop(p, "visibility_rays")
        col.prop(p, "visibility_spacing")


class TESSERA_PT_film(_TesseraPanel, bpy.types.Panel):
    bl_label = "Film"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, _ = self.prepare(context)
        layout.prop(context.scene.render, "film_transparent")


class TESSERA_PT_performance(_TesseraPanel, bpy.types.Panel):
    bl_label = "Performance"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, p = self.prepare(context)
        rd = context.scene.render
        col = layout.column()
        col.prop(rd, "threads_mode")
        sub = col.column(align=True)
        sub.enabled = rd.threads_mode == "FIXED"
        sub.prop(rd, "threads")
        col.prop(p, "tile_size")
        col.separator()
        _switch_and_its_settings(col, p, "use_precompute_cache", "precompute_cache_dir",
                                 "precompute_cache_limit")
        layout.operator("tessera.clear_precompute_cache", icon="TRASH")
        layout.operator("tessera.render_to_image", icon="IMAGE_DATA")


class TESSERA_PT_build_log(_TesseraPanel, bpy.types.Panel):
    """What the last render built, read back or skipped, stage by stage (the log that
    `tessera render` prints and --stats-json writes)."""
    bl_label = "Last Render's Build"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        from .engine import last_build_log
        col = self.layout.column(align=True)
        lines = last_build_log.get(context.scene.name)
        if not lines:
            col.label(text="No Tessera render of this scene yet")
        for line in lines or ():
            col.label(text=line)


class TESSERA_PT_passes(_TesseraPanel, bpy.types.Panel):
    bl_label = "Passes"
    bl_context = "view_layer"

    def draw(self, context):
        layout, p = self.prepare(context)
        layer = context.view_layer
        col = layout.column(heading="Data", align=True)
        for switch in ("use_pass_z", "use_pass_position", "use_pass_normal", "use_pass_uv",
                       "use_pass_object_index", "use_pass_material_index"):
            col.prop(layer, switch)
        if hasattr(layer, "cycles"):
            col.prop(layer.cycles, "pass_debug_sample_count", text="Sample Count")
        col = layout.column(heading="Light", align=True)
        for switch in ("use_pass_diffuse_direct", "use_pass_diffuse_color",
                       "use_pass_glossy_direct", "use_pass_glossy_color",
                       "use_pass_emit", "use_pass_environment"):
            col.prop(layer, switch)
        if hasattr(layer, "cycles"):
            col.prop(layer.cycles, "use_pass_shadow_catcher")
        layout.prop(p, "use_denoising_passes")


PANELS = (TESSERA_PT_sampling, TESSERA_PT_regions, TESSERA_PT_visibility_cache,
          TESSERA_PT_film, TESSERA_PT_performance, TESSERA_PT_build_log, TESSERA_PT_passes)


def _compatible_blender_panels():
    names = set(BLENDER_PANELS)
    names.update(n for n in dir(bpy.types) if n.startswith("DATA_PT_"))
    for name in sorted(names):
        panel = getattr(bpy.types, name, None)
        engines = getattr(panel, "COMPAT_ENGINES", None)
        if not isinstance(engines, set):
            continue
        if name.startswith("DATA_PT_") and ("BLENDER_RENDER" not in engines
                                            or name.startswith(_LIGHTING_DATA)):
            continue       # engine-specific data panels, and lights Tessera doesn't render
        yield panel


def register():
    try:
        for cls in PANELS:
            bpy.utils.register_class(cls)
        for panel in _compatible_blender_panels():
            if ENGINE not in panel.COMPAT_ENGINES:
                panel.COMPAT_ENGINES.add(ENGINE)
                _added_to.append(panel)
    except Exception:
        unregister()            # half a UI would outlive the extension
        raise


def unregister():
    while _added_to:
        _added_to.pop().COMPAT_ENGINES.discard(ENGINE)
    for cls in reversed(PANELS):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
