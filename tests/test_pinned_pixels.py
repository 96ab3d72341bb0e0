"""Pixel values pinned before the settings/plan/integrator restructuring (issue 11).

The same scene, settings and seed must keep giving the same image: a refactor that
changes which random numbers a sample draws, the order of the techniques or a lobe's
map shows up here at once. The values were taken with the code before the
restructuring, and taken again when the environment sampler became bilinear (session 11:
every case that samples the environment draws other directions; `pixel` and `brdf`
kept theirs); the tolerance only allows for a different CPU's SIMD rounding.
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
    'regions': (1.645209761152251, [
        (2.33282208442688, 2.33282208442688, 2.498119592666626),
        (16.184186935424805, 14.385945320129395, 12.681035041809082),
        (2.296170234680176, 2.296170234680176, 2.440540075302124),
        (2.460043430328369, 2.460043430328369, 2.6267192363739014),
        (2.768843412399292, 2.768843412399292, 2.8935906887054443),
        (0.9228754639625549, 0.8203337788581848, 0.8752320408821106),
    ]),
    'mis': (1.6254120382648478, [
        (2.216623306274414, 2.216623306274414, 2.3742053508758545),
        (13.838759422302246, 12.301119804382324, 10.857013702392578),
        (3.0017988681793213, 3.0017988681793213, 3.132948875427246),
        (2.953645944595337, 2.953645944595337, 3.0935044288635254),
        (2.340135335922241, 2.340135335922241, 2.5323588848114014),
        (0.9413647055625916, 0.8367686867713928, 0.853881299495697),
    ]),
    'pixel': (1.6294263019628528, [
        (3.4199013710021973, 3.4199013710021973, 3.4218738079071045),
        (1.6599622964859009, 1.4755221605300903, 1.3052929639816284),
        (0.4149644076824188, 0.4149644076824188, 0.580950140953064),
        (0.34927883744239807, 0.34927883744239807, 0.35370367765426636),
        (6.179898738861084, 6.179898738861084, 6.1821088790893555),
        (0.81138676404953, 0.7212327122688293, 0.6318095326423645),
    ]),
    'env': (1.6340868481346924, [
        (2.3973612785339355, 2.3973612785339355, 2.620532751083374),
        (12.382842063903809, 11.00697135925293, 9.632843017578125),
        (2.898043155670166, 2.898043155670166, 2.970637559890747),
        (2.6428067684173584, 2.6428067684173584, 2.643479108810425),
        (2.4605941772460938, 2.4605941772460938, 2.6916449069976807),
        (0.5517484545707703, 0.4904431104660034, 0.42919713258743286),
    ]),
    'brdf': (2.1575446665462934, [
        (0.4000000059604645, 0.4000000059604645, 0.5600000023841858),
        (4.55183219909668, 4.046072959899902, 3.673887252807617),
        (0.30000001192092896, 0.30000001192092896, 0.42000001668930054),
        (0.30000001192092896, 0.30000001192092896, 0.41999998688697815),
        (0.4000000059604645, 0.4000000059604645, 0.5600000023841858),
        (0.22434572875499725, 0.19941842555999756, 0.24428756535053253),
    ]),
    'regions_random': (1.6529853810328576, [
        (3.2391164302825928, 3.2391164302825928, 3.363165855407715),
        (9.110812187194824, 8.09850025177002, 7.261423587799072),
        (1.8880987167358398, 1.8880987167358398, 2.0670626163482666),
        (3.512721300125122, 3.512721300125122, 3.6301167011260986),
        (2.579582691192627, 2.579582691192627, 2.7638039588928223),
        (0.6750770807266235, 0.6000685095787048, 0.613023042678833),
    ]),
    'occlusion_regions': (0.1400247068965756, [
        (0.10005012154579163, 0.07605321705341339, 0.08852978050708771),
        (0.02960812672972679, 0.026740314438939095, 0.027611421421170235),
        (0.1372256726026535, 0.16831174492835999, 0.22759801149368286),
        (0.07987059652805328, 0.061430562287569046, 0.07091007381677628),
        (0.1018475741147995, 0.0750725120306015, 0.08443060517311096),
        (0.20025305449962616, 0.1459091603755951, 0.15202036499977112),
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
    # the irradiance control variate (session 14) changes what a Lambert point's samples
    # add, not which numbers they draw: with it off the pinned values still hold, which
    # shows that nothing else moved; tests/test_irradiance.py holds it against them
    settings = RenderSettings(samples=2, threads=1, use_precompute_cache=False,
                              use_irradiance_control=False, **settings)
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
