"""Tessera's render settings on the Scene (`scene.tessera`), saved in the .blend.

The PropertyGroup is made from core/settings.py's declarations: every setting whose
Blender home is `tessera.<name>` becomes a property with that setting's label, tooltip,
default and range. `render_settings(scene)` reads every setting Blender holds (Tessera's
own, and Blender's thread count and Film > Transparent) into the core's RenderSettings:
the one reading that the render engine, the operators and the `tessera` command line
share, so a batch render uses what the artist set.
"""
from __future__ import annotations

import operator

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, StringProperty

from ..core.settings import SETTINGS, RenderSettings

# Blender 4.5+ asks path properties to say that "//" (relative to the .blend) is meant
_RELATIVE_PATH = {"PATH_SUPPORTS_BLEND_RELATIVE"} if bpy.app.version >= (4, 5, 0) else set()
_INT_LIMIT = 2 ** 31 - 1


def _property(s):
    """The bpy property of one core.settings.Setting."""
    common = dict(name=s.label, description=s.tooltip)
    if s.kind == "bool":
        return BoolProperty(default=s.default, **common)
    if s.kind == "enum":
        # (identifier, name, description, number): Blender's form with a fixed number
        items = [(v, label, tip, item[3] if len(item) > 3 else i)
                 for i, item in enumerate(s.items) for v, label, tip in [item[:3]]]
        return EnumProperty(items=items, default=s.default, **common)
    if s.kind == "path":
        return StringProperty(default=s.default or "", subtype=s.subtype,
                              options=_RELATIVE_PATH, **common)
    limits = {}
    if s.min is not None:
        limits["min"] = s.min
    if s.max is not None:
        limits["max"] = min(s.max, _INT_LIMIT) if s.kind == "int" else s.max
    if s.soft_max is not None:
        limits["soft_max"] = s.soft_max
    if s.kind == "int":
        return IntProperty(default=s.default, subtype=s.subtype, **limits, **common)
    # a float shown as a duration needs the unit as well as the subtype
    unit = s.subtype if s.subtype == "TIME_ABSOLUTE" else "NONE"
    return FloatProperty(default=s.default, subtype=s.subtype, unit=unit, **limits, **common)


TesseraSceneSettings = type("TesseraSceneSettings", (bpy.types.PropertyGroup,), {
    "__annotations__": {s.tessera_property: _property(s) for s in SETTINGS
                        if s.tessera_property},
    "__doc__": "Tessera render settings (core/settings.py declares each)",
})


def _value(scene, s):
    value = operator.attrgetter(s.blender)(scene)
    if s.tessera_property and s.old_properties and scene.tessera.get(s.tessera_property) is None:
        # never set under its name: a file saved before a rename keeps the old key
        for old in s.old_properties:
            stored = scene.tessera.get(old)
            if stored is not None:
                value = type(s.default)(stored) if s.kind in ("bool", "int") else stored
                break
    if s.kind == "path":
        path = value.strip()
        return bpy.path.abspath(path) if path else None
    if s.kind == "float":
        # Blender keeps floats in single precision: 0.01 comes back as 0.00999999977.
        # Seven significant digits give back the decimal that was typed (and the same
        # float32), so a setting reads as declared and the stats show what the panel does
        return float(f"{value:.7g}")
    return value


def render_settings(scene) -> RenderSettings:
    """The core's settings from what the scene holds (`blender -t N` included: Blender's
    effective thread count, else Fixed, else the system's)."""
    return RenderSettings(**{s.name: _value(scene, s) for s in SETTINGS if s.blender})


def blend_render_settings(scene) -> RenderSettings:
    """render_settings of a scene in a file opened outside Blender's UI (the command
    line): the settings group is registered first if the extension isn't enabled."""
    if not hasattr(bpy.types.Scene, "tessera"):
        register()
    return render_settings(scene)


def register():
    _use_extension_cache_dir()
    bpy.utils.register_class(TesseraSceneSettings)
    bpy.types.Scene.tessera = bpy.props.PointerProperty(
        type=TesseraSceneSettings, name="Tessera", description="Tessera render settings")


def _use_extension_cache_dir() -> None:
    """Inside Blender, the precompute cache defaults to the extension's user folder
    (Blender removes it with the extension); outside one (the bpy module, the CLI) the
    user cache folder stays the default."""
    from ..core.precompute_cache import set_application_cache_dir
    package = __package__.rsplit(".", 1)[0]
    try:
        folder = bpy.utils.extension_path_user(package, path="precompute_cache", create=True)
    except (ValueError, RuntimeError, AttributeError):     # not installed as an extension
        return
    set_application_cache_dir(folder)


def unregister():
    from ..core.precompute_cache import set_application_cache_dir
    set_application_cache_dir(None)
    del bpy.types.Scene.tessera
    bpy.utils.unregister_class(TesseraSceneSettings)
