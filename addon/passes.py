"""Which of core/render_passes.py's passes a Blender view layer asks for: the switches
Blender's View Layer > Passes panel shows (the ones Cycles reads, as in its
list_render_passes), for F12 and `tessera render` alike."""
from __future__ import annotations

# the view layer's switch of each core/render_passes.py pass (Cycles' list_render_passes)
PASS_SWITCHES = {"Depth": "use_pass_z", "Position": "use_pass_position", "UV": "use_pass_uv",
                 "Object Index": "use_pass_object_index",
                 "Material Index": "use_pass_material_index",
                 "Diffuse Direct": "use_pass_diffuse_direct",
                 "Diffuse Color": "use_pass_diffuse_color",
                 "Glossy Direct": "use_pass_glossy_direct",
                 "Glossy Color": "use_pass_glossy_color",
                 "Emission": "use_pass_emit", "Environment": "use_pass_environment"}


def render_passes(view_layer) -> list[str]:
    """The core/render_passes.py passes this view layer asks for (the sample count and the
    shadow catcher are switches on the view layer's Cycles settings, as in Cycles' panel)."""
    names = [n for n, switch in PASS_SWITCHES.items() if getattr(view_layer, switch, False)]
    cycles = getattr(view_layer, "cycles", None)
    for name, switch in (("Debug Sample Count", "pass_debug_sample_count"),
                         ("Shadow Catcher", "use_pass_shadow_catcher")):
        if getattr(cycles, switch, False):
            names.append(name)
    return names
