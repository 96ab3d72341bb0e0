"""Pixel values pinned before the settings/plan/integrator restructuring (issue 11).

The same scene, settings and seed must keep giving the same image: a refactor that
changes which random numbers a sample draws, the order of the techniques or a lobe's
map shows up here at once. The values were taken with the code before the
restructuring; the tolerance only allows for a different CPU's SIMD rounding.
"""
import dataclasses
import os

import numpy as np
import pytest

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core.integrator import Renderer
from tessera.core.plan import plan_render
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, World
from tessera.core.settings import RenderSettings

ROOT = os.path.dirname(os.path.dirname(__file__))
PIXELS = [(5, 25), (20, 15), (31, 22), (12, 27), (35, 26), (25, 19)]
CASES = {
    "regions": dict(strategy="regions"),
    "mis": dict(strategy="mis"),
    "pixel": dict(strategy="pixel"),
    "env": dict(strategy="env"),
    "brdf": dict(strategy="brdf"),
    "regions_random": dict(strategy="regions", sample_pattern="random", seed=3),
}
# case: (mean of the RGB image, RGB at PIXELS)
PINNED = {
    'regions': (1.62558970843597, [
        (2.2922327518463135, 2.2922327518463135, 2.457526922225952),
        (15.288690567016602, 13.589947700500488, 11.962908744812012),
        (2.2823715209960938, 2.2823715209960938, 2.426840305328369),
        (2.5013294219970703, 2.5013294219970703, 2.644618272781372),
        (2.2048697471618652, 2.2048697471618652, 2.330324172973633),
        (1.112619400024414, 0.9889950752258301, 1.0228694677352905),
    ]),
    'mis': (1.6371675621425836, [
        (2.7714011669158936, 2.7714011669158936, 2.928983211517334),
        (17.028472900390625, 15.136421203613281, 13.318209648132324),
        (3.001331329345703, 3.001331329345703, 3.1344850063323975),
        (2.518588066101074, 2.518588066101074, 2.6253440380096436),
        (2.0774004459381104, 2.0774004459381104, 2.269702672958374),
        (0.9407221674919128, 0.8361974954605103, 0.8533761501312256),
    ]),
    'pixel': (1.629426302160856, [
        (3.4199013710021973, 3.4199013710021973, 3.4218738079071045),
        (1.6599624156951904, 1.4755221605300903, 1.3052929639816284),
        (0.4149644076824188, 0.4149644076824188, 0.580950140953064),
        (0.34927886724472046, 0.34927886724472046, 0.35370367765426636),
        (6.179898738861084, 6.179898738861084, 6.1821088790893555),
        (0.8113867044448853, 0.7212326526641846, 0.6318094730377197),
    ]),
    'env': (1.6409834246285673, [
        (2.9639785289764404, 2.9639785289764404, 3.187150478363037),
        (10.15174388885498, 9.023772239685059, 7.897679805755615),
        (2.972886562347412, 2.972886562347412, 3.0476691722869873),
        (2.27912974357605, 2.27912974357605, 2.2796080112457275),
        (2.193864583969116, 2.193864583969116, 2.424995183944702),
        (0.5509156584739685, 0.48970285058021545, 0.42854398488998413),
    ]),
    'brdf': (2.1575446656439454, [
        (0.4000000059604645, 0.4000000059604645, 0.5600000023841858),
        (4.55183219909668, 4.046072959899902, 3.673887252807617),
        (0.30000001192092896, 0.30000001192092896, 0.41999998688697815),
        (0.30000001192092896, 0.30000001192092896, 0.41999998688697815),
        (0.4000000059604645, 0.4000000059604645, 0.5600000023841858),
        (0.22434572875499725, 0.19941842555999756, 0.24428756535053253),
    ]),
    'regions_random': (1.652212354948796, [
        (2.5470635890960693, 2.5470635890960693, 2.6802282333374023),
        (8.286949157714844, 7.366177082061768, 6.598038673400879),
        (1.8366156816482544, 1.8366156816482544, 2.0154545307159424),
        (2.9093992710113525, 2.9093992710113525, 3.0273947715759277),
        (2.55637264251709, 2.55637264251709, 2.7399959564208984),
        (0.6812058687210083, 0.6055163741111755, 0.6173368096351624),
    ]),
    'occlusion_regions': (0.14009487816294294, [
        (0.10005012154579163, 0.07605321705341339, 0.0885297879576683),
        (0.029601894319057465, 0.026734868064522743, 0.02760579250752926),
        (0.13732220232486725, 0.168373703956604, 0.22761382162570953),
        (0.07987059652805328, 0.061430562287569046, 0.07091006636619568),
        (0.1018475741147995, 0.0750725120306015, 0.08443060517311096),
        (0.20011813938617706, 0.14582571387290955, 0.1519532948732376),
    ]),
}


def _synthetic():
    world = World(image=sun_sky_image(64, 32, sun_ratio=1e3))
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.8, 0.7), roughness=0.45)
    white = dict(name="w", kind=DIFFUSE, base_color=(0.8, 0.8, 0.8))
    principled = dict(name="p", kind=PRINCIPLED, base_color=(0.7, 0.3, 0.2), roughness=0.5,
                      metallic=0.0)
    return make_scene([(*uv_sphere(rings=12, segments=24), 0), (*plane(), 1),
                       (*uv_sphere(center=(1.6, 0.5, 0.4), radius=0.4, rings=8, segments=16), 2)],
                      [glossy, white, principled], world, res=(40, 30))


def _render(scene, **settings):
    settings = RenderSettings(samples=2, threads=1, use_precompute_cache=False, **settings)
    return Renderer(plan_render(scene, settings)).render()


def _check(name, result):
    mean, pixels = PINNED[name]
    got = np.array([result.rgba[y, x, :3] for x, y in PIXELS], np.float64)
    np.testing.assert_allclose(got, np.array(pixels), rtol=2e-6, atol=1e-7, err_msg=name)
    assert abs(result.rgba[..., :3].astype(np.float64).mean() - mean) <= 2e-6 * mean, name


@pytest.mark.parametrize("name", list(CASES))
def test_synthetic_scene_renders_the_pinned_pixels(name):
    _check(name, _render(_synthetic(), **CASES[name]))


def test_occlusion_sample_with_the_visibility_cache_renders_the_pinned_pixels():
    pytest.importorskip("bpy")
    from tessera.addon import export
    scene = export.export_file(os.path.join(ROOT, "sample_blends", "occlusion.blend"))
    scene.camera = dataclasses.replace(scene.camera, resolution_x=40, resolution_y=30,
                                       resolution_percentage=100)
    scene.validate()
    result = _render(scene, strategy="regions")
    assert any(b.startswith("visibility cache") for b in result.stats.built)
    _check("occlusion_regions", result)
