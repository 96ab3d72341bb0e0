"""Tessera's render settings on the Scene (`scene.tessera`), saved in the .blend.

`render_settings(scene)` turns them, with Blender's own thread setting, into the
core's RenderSettings: the one reading that the render engine, the operators and the
`tessera` command line share, so a batch render uses what the artist set.
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core.integrator import MAX_MAP_RES, MIN_MAP_RES, RenderSettings
from ..core.tessellation import MAX_REGIONS
from ..core.visibility_cache import MAX_RES, MIN_RES
from ..core.visibility_prepass import MAX_RAYS, MAX_SPACING, MIN_RAYS, MIN_SPACING

_DEFAULTS = RenderSettings()
# Blender 4.5+ asks path properties to say that "//" (relative to the .blend) is meant
_RELATIVE_PATH = {"PATH_SUPPORTS_BLEND_RELATIVE"} if bpy.app.version >= (4, 5, 0) else set()

STRATEGY_ITEMS = [
    ("regions", "Regions",
     "Product of BRDF and environment over spherical triangles adapted to the HDRI, "
     "with shadows from the visibility cache (the method; best for most scenes)"),
    ("mis", "MIS", "Environment and BSDF sampling combined, as Cycles does"),
    ("env", "Environment", "Environment importance sampling only"),
    ("brdf", "BSDF", "BSDF importance sampling only"),
    ("pixel", "Pixel Product",
     "Per-point product on a coarse grid: slow, a correctness baseline"),
]


class TesseraSceneSettings(bpy.types.PropertyGroup):
    samples: IntProperty(
        name="Samples", default=_DEFAULTS.samples, min=0, soft_max=4096,
        description="Camera samples per pixel; 0 renders until the time limit")
    time_limit: FloatProperty(
        name="Time Limit", default=0.0, min=0.0, soft_max=3600.0, subtype="TIME_ABSOLUTE",
        unit="TIME_ABSOLUTE",
        description="Stop rendering after this long (the scene's precomputation not "
        "counted); 0 means no limit. With a sample count too, whichever comes first")
    seed: IntProperty(
        name="Seed", default=_DEFAULTS.seed, min=0,
        description="Seed of the sample pattern: the same seed gives the same image")
    sample_pattern: EnumProperty(
        name="Pattern", default=_DEFAULTS.sample_pattern,
        items=[("sobol", "Sobol", "Owen-scrambled Sobol' points: a pixel's samples are "
                "stratified, so noise falls faster with samples"),
               ("random", "Random", "Independent random numbers (for comparisons)")],
        description="How a pixel's samples are spread over their random dimensions")
    strategy: EnumProperty(
        name="Strategy", items=STRATEGY_ITEMS, default=_DEFAULTS.strategy,
        description="How each shading point chooses its light directions")
    light_samples: IntProperty(
        name="Light Samples", default=_DEFAULTS.light_samples, min=1, soft_max=16, max=256,
        description="Light directions per technique per camera sample; they share the point's setup")
    regions: IntProperty(
        name="Regions", default=_DEFAULTS.regions, min=1, max=MAX_REGIONS, soft_max=4096,
        description="Spherical triangles the sphere of directions is cut into, finer "
        "where the HDRI is bright. More follow sharp lights and glossy lobes better, "
        "at more cost per sample")
    map_res: IntProperty(
        name="Map Resolution", default=_DEFAULTS.map_res, min=MIN_MAP_RES, max=MAX_MAP_RES,
        description="Rows of each BRDF convolution map (columns are twice as many): "
        "how finely the region weights follow the surface direction")
    horizon_split: BoolProperty(
        name="Split at Horizon", default=_DEFAULTS.horizon_split,
        description="Sample only the part of a triangle above the surface")
    use_visibility_cache: BoolProperty(
        name="Visibility Cache", default=_DEFAULTS.visibility_cache,
        description="Bring shadows into the region weights with a visibility pre-pass. "
        "Dropped by itself when the scene has almost no occlusion")
    cache_res: IntProperty(
        name="Cache Resolution", default=_DEFAULTS.cache_res, min=MIN_RES, max=MAX_RES,
        description="Texels per side of each cache point's visibility image")
    cache_rays: IntProperty(
        name="Rays per Point", default=_DEFAULTS.cache_rays, min=MIN_RAYS, max=MAX_RAYS,
        soft_max=4096, description="Shadow rays cast from each visibility cache point")
    cache_spacing: IntProperty(
        name="Point Spacing", default=_DEFAULTS.cache_spacing, min=MIN_SPACING,
        max=MAX_SPACING, subtype="PIXEL",
        description="Pixels between visibility cache points; halved where visibility "
        "changes quickly")
    tile_size: IntProperty(
        name="Tile Size", default=_DEFAULTS.tile_size, min=8, max=4096, subtype="PIXEL",
        description="Pixels per side of the squares rendered in parallel")
    use_precompute_cache: BoolProperty(
        name="Precompute Cache", default=_DEFAULTS.precompute_cache,
        description="Keep tessellations, convolution maps and visibility caches on disk "
        "and reuse them in later renders")
    cache_directory: StringProperty(
        name="Cache Folder", default="", subtype="DIR_PATH", options=_RELATIVE_PATH,
        description="Where the precompute cache lives; empty uses $TESSERA_CACHE_DIR or "
        "the user cache folder. A shared folder serves a whole render farm")
    use_denoising_passes: BoolProperty(
        name="Denoising Data", default=True,
        description="Also write the Denoising Normal and Denoising Albedo passes, for the "
        "compositor's Denoise node")


def cache_directory(props) -> str | None:
    path = props.cache_directory.strip()
    return bpy.path.abspath(path) if path else None


def render_settings(scene) -> RenderSettings:
    """The core's settings from `scene.tessera` and Blender's own thread count and
    Film > Transparent."""
    p = scene.tessera
    r = scene.render
    return RenderSettings(
        samples=p.samples, time_limit=p.time_limit, strategy=p.strategy, seed=p.seed,
        sample_pattern=p.sample_pattern,
        # Blender's effective count: `blender -t N`, else Fixed, else the system's
        tile_size=p.tile_size, threads=r.threads,
        light_samples=p.light_samples, regions=p.regions, map_res=p.map_res,
        horizon_split=p.horizon_split, precompute_cache=p.use_precompute_cache,
        cache_dir=cache_directory(p), visibility_cache=p.use_visibility_cache,
        cache_res=p.cache_res, cache_rays=p.cache_rays, cache_spacing=p.cache_spacing,
        transparent_background=r.film_transparent)


def blend_render_settings(scene) -> RenderSettings:
    """render_settings of a scene in a file opened outside Blender's UI (the command
    line): the settings group is registered first if the extension isn't enabled."""
    if not hasattr(bpy.types.Scene, "tessera"):
        register()
    return render_settings(scene)


def register():
    bpy.utils.register_class(TesseraSceneSettings)
    bpy.types.Scene.tessera = bpy.props.PointerProperty(
        type=TesseraSceneSettings, name="Tessera", description="Tessera render settings")


def unregister():
    del bpy.types.Scene.tessera
    bpy.utils.unregister_class(TesseraSceneSettings)
