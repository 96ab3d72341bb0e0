"""core/settings.py is the one declaration of every setting: the Blender properties, the
command line, the validation and the README table are made from it and must agree."""
import dataclasses
import math
import os
import re

import pytest

from tessera.core import settings as schema
from tessera.core.sample_pattern import PATTERNS
from tessera.core.settings import SETTINGS, RenderSettings
from tessera.core.strategies import STRATEGIES

ROOT = os.path.dirname(os.path.dirname(__file__))
README_START, README_END = "<!-- settings-table -->", "<!-- /settings-table -->"


def test_every_field_is_a_declared_setting_with_its_default():
    fields = {f.name: f.default for f in dataclasses.fields(RenderSettings)}
    assert fields == {s.name: s.default for s in SETTINGS}
    RenderSettings().validate()          # the defaults are valid


def test_enum_values_are_what_the_core_knows():
    assert set(schema.BY_NAME["strategy"].values) == set(STRATEGIES) | {"auto"}
    assert set(schema.BY_NAME["sample_pattern"].values) == set(PATTERNS)


def _bad_values(s):
    if s.kind == "bool":
        return [2, "yes"]
    if s.kind == "enum":
        return ["nonsense", None]
    if s.kind == "path":
        return [3]
    bad = [math.nan, math.inf, "3"]
    if s.min is not None:
        bad.append(s.min if s.min_exclusive else s.min - 1)
    if s.max is not None:
        bad.append(s.max + 1)
    if s.kind == "int":
        bad.append(1.5)
    return bad


@pytest.mark.parametrize("s", SETTINGS, ids=lambda s: s.name)
def test_validation_refuses_what_the_range_forbids_and_names_the_setting(s):
    for value in _bad_values(s):
        with pytest.raises(ValueError, match=re.escape(s.name) if s.kind != "enum" else "unknown"):
            dataclasses.replace(RenderSettings(time_limit=1.0), **{s.name: value}).validate()
    for value in (s.min, s.max):
        if value is not None and not (value == s.min and s.min_exclusive):
            dataclasses.replace(RenderSettings(time_limit=1.0), **{s.name: value}).validate()


def test_the_command_line_has_one_option_per_setting_with_its_range_and_default():
    from tessera.addon import cli
    parser = cli.build_parser()
    render = next(a for a in parser._subparsers._group_actions[0].choices.values()
                  if a.prog.endswith("render"))
    options = {a.dest: a for a in render._actions}
    for s in SETTINGS:
        if not s.cli:
            assert s.name not in options
            continue
        action = options[s.name]
        assert s.cli in action.option_strings
        assert action.default is None             # not given: the .blend's value stands
        assert s.default_text() in action.help
        if s.kind == "enum":
            assert tuple(action.choices) == s.values
        if s.kind in ("int", "float") and s.max is not None:
            assert s.range_text() in action.help
    # an option given overrides the base; one not given keeps it
    base = RenderSettings(samples=7, regions=99)
    args = parser.parse_args(["render", "x.blend", "-o", "x.exr", "--regions", "33",
                              "--no-visibility-cache", "--precompute-cache-dir", "shared-cache"])
    got = cli.settings_from_args(args, base)
    assert (got.samples, got.regions, got.use_visibility_cache, got.precompute_cache_dir) == \
        (7, 33, False, "shared-cache")


def test_the_blender_properties_match_the_declarations(tessera_registered):
    import bpy
    from tessera.addon.properties import render_settings
    props = bpy.types.Scene.bl_rna.properties["tessera"].fixed_type.properties
    declared = {s.tessera_property: s for s in SETTINGS if s.tessera_property}
    # every PropertyGroup has rna_type and name of its own
    assert set(declared) == {p.identifier for p in props} - {"rna_type", "name"}
    for name, s in declared.items():
        p = props[name]
        assert p.name == s.label and p.description == s.tooltip
        if s.kind in ("int", "float"):
            assert p.default == pytest.approx(s.default)
            assert p.hard_min == pytest.approx(s.min)
            if s.max is not None:
                assert p.hard_max == pytest.approx(min(s.max, 2 ** 31 - 1))
        elif s.kind == "enum":
            assert p.default == s.default
            assert tuple(i.identifier for i in p.enum_items) == s.values
        elif s.kind == "bool":
            assert p.default == s.default
    # a new scene reads back as the declared defaults (Blender's own threads and film aside)
    scene = bpy.data.scenes.new("schema-defaults")
    try:
        got = render_settings(scene)
        expected = dataclasses.replace(RenderSettings(), threads=scene.render.threads,
                                       transparent_background=scene.render.film_transparent)
        assert got == expected
    finally:
        bpy.data.scenes.remove(scene)


def test_the_readme_settings_table_is_current():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    assert README_START in text and README_END in text, "README lost its settings table markers"
    current = text.split(README_START, 1)[1].split(README_END, 1)[0].strip()
    assert current == schema.markdown_table(), (
        "README.md's settings table is out of date; run "
        "`.venv/bin/python tools/update_readme_settings.py`")


def test_an_enum_keeps_the_numbers_older_blend_files_stored(tessera_registered):
    # Blender saves an enum as its number: Auto came after the first release, so the five
    # strategies keep the numbers they were saved under
    import bpy
    props = bpy.types.Scene.bl_rna.properties["tessera"].fixed_type.properties
    numbers = {i.identifier: i.value for i in props["strategy"].enum_items}
    assert numbers == {"regions": 0, "mis": 1, "env": 2, "brdf": 3, "pixel": 4, "auto": 5}


def test_old_option_names_still_work_and_say_their_new_name():
    from tessera.addon import cli
    args = cli.build_parser().parse_args(
        ["render", "x.blend", "-o", "x.exr", "--cache-res", "8", "--cache-rays", "64",
         "--cache-spacing", "4", "--no-cache", "--cache-dir", "shared-cache"])
    with pytest.warns(UserWarning, match="--cache-res is now --visibility-res"):
        got = cli.settings_from_args(args)
    assert (got.visibility_resolution, got.visibility_rays, got.visibility_spacing,
            got.use_precompute_cache, got.precompute_cache_dir) == (8, 64, 4, False, "shared-cache")
    # an empty folder means the default folder, as in Blender, not the current directory
    args = cli.build_parser().parse_args(["render", "x.blend", "-o", "x.exr",
                                          "--precompute-cache-dir", ""])
    assert cli.settings_from_args(args).precompute_cache_dir is None


def test_a_blend_saved_before_the_renames_keeps_its_values(tessera_registered):
    import bpy
    from tessera.addon.properties import render_settings
    scene = bpy.data.scenes.new("old-names")
    try:
        # what a file saved with the first release holds: ID properties under the old names
        old = {"cache_res": 8, "cache_rays": 64, "cache_spacing": 16, "horizon_split": 0,
               "cache_directory": "farm_cache"}
        for name, value in old.items():
            scene.tessera[name] = value
        got = render_settings(scene)
        assert (got.visibility_resolution, got.visibility_rays, got.visibility_spacing,
                got.use_horizon_split) == (8, 64, 16, False)
        assert got.precompute_cache_dir.endswith("farm_cache")
        # a value set under the new name wins
        scene.tessera.visibility_resolution = 32
        assert render_settings(scene).visibility_resolution == 32
    finally:
        bpy.data.scenes.remove(scene)
