"""Adaptive sampling (core/adaptive_sampling.py): which pixels stop, when, and that the
image they leave is the same image, only cheaper where it was already clean."""
import numpy as np
import pytest

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core.adaptive_sampling import AdaptiveSampling, automatic_min_samples
from tessera.core.integrator import Renderer
from tessera.core.plan import plan_render
from tessera.core.scene import DIFFUSE, GLOSSY, World
from tessera.core.settings import RenderSettings

WHITE = dict(name="white", kind=DIFFUSE, base_color=(0.8, 0.8, 0.8))


def test_the_automatic_minimum_counts_light_directions_as_cycles_counts_samples():
    # Cycles: ceil(16 / threshold^0.3), at least 4: 64 at 0.01, 32 at 0.1
    assert automatic_min_samples(0.01, 1) == 64
    assert automatic_min_samples(0.1, 1) == 32
    assert automatic_min_samples(0.01, 2) == 32
    # 16 light directions per camera sample: 4 camera samples' worth, but never under 8
    assert automatic_min_samples(0.01, 16) == 8
    assert automatic_min_samples(0.001, 4) == 32       # Cycles' 128 over 4


def test_a_quiet_pixel_stops_only_when_its_neighbours_are_quiet_too():
    a = AdaptiveSampling(threshold=0.01, min_samples=4)
    mean = np.ones((6, 7, 3))
    var = np.full((6, 7, 3), 1e-8)           # error 3e-4 / sqrt(3): quiet
    var[2, 3] = 1e-2                         # one noisy pixel
    keep = a.still_sampling(mean, var, samples=8)
    expected = np.zeros((6, 7), bool)
    expected[1:4, 2:5] = True                # it and its 8 neighbours go on
    assert np.array_equal(keep, expected)
    # before the minimum every pixel goes on, however quiet
    assert a.still_sampling(mean, np.zeros_like(var), samples=3).all()
    # a black pixel with no spread is done; a NaN error is never taken as converged
    assert not a.still_sampling(np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), 8).any()
    nan = np.zeros((3, 3, 3))
    nan[0, 0] = np.nan
    keep = a.still_sampling(nan, np.zeros((3, 3, 3)), 8)
    assert keep[:2, :2].all() and not keep[2].any() and not keep[:, 2].any()


@pytest.mark.parametrize("threshold", [0.0, -1.0, float("nan"), float("inf")])
def test_a_threshold_that_is_not_a_positive_number_is_refused(threshold):
    with pytest.raises(ValueError, match="threshold"):
        AdaptiveSampling(threshold, 8)
    with pytest.raises(ValueError, match="Noise Threshold"):
        RenderSettings(adaptive_threshold=threshold).validate()


def _scene(res=(48, 36)):
    # a diffuse plane half in the shadow of a glossy sphere under a sun sky: noisy where
    # the shadow's edge and the highlight are, quiet on the open plane and the sky
    world = World(image=sun_sky_image(64, 32, sun_dir=(0.4, -0.3, 0.8), sun_ratio=300.0))
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.3)
    return make_scene([(*uv_sphere(center=(0, 0, 1.0), radius=0.8, rings=12, segments=24), 0),
                       (*plane(size=6), 1)], [glossy, WHITE], world, eye=(0, -6, 3),
                      target=(0, 0, 0.5), res=res)


def _render(scene, **kw):
    st = dict(samples=64, strategy="mis", light_samples=2, threads=2, tile_size=16)
    st.update(kw)
    return Renderer(plan_render(scene, RenderSettings(**st))).render()


def test_adaptive_sampling_spends_samples_where_the_noise_is_and_keeps_the_image():
    scene = _scene()
    full = _render(scene, use_adaptive_sampling=False)
    fast = _render(scene, adaptive_threshold=0.02)
    spp = fast.samples
    assert full.samples.min() == full.samples.max() == 64 and full.stats.adaptive is None
    assert not fast.stats.adaptive["ended_converged"] and "converged" not in fast.stats.summary()
    # quiet pixels stopped at the first pass after the minimum (26 camera samples of 2
    # light directions at 0.02: Cycles' 52 light directions; passes end at 24 and 32),
    # noisy ones went on to the count
    min_samples = automatic_min_samples(0.02, 2)
    assert min_samples == 26 and spp.min() == 32 and spp.max() == 64
    report = fast.stats.adaptive
    assert report["min_samples"] == min_samples and 0.2 < report["converged"] < 0.95
    assert fast.stats.samples_per_pixel["mean"] < 0.9 * 64
    assert fast.stats.rays["camera_rays"] == spp.sum()
    # the pixels that went on are the noisier ones, by the full render's own estimate
    error = AdaptiveSampling.pixel_error(full.rgba[..., :3].astype(np.float64),
                                         full.variance.astype(np.float64) * 2)
    assert np.median(error[spp == 64]) > 2 * np.median(error[spp == 32])
    # the same image: 6x6-pixel block means agree with the full render's within their noise
    def blocks(a):
        h, w = a.shape[0] // 6 * 6, a.shape[1] // 6 * 6
        return a[:h, :w, :3].reshape(h // 6, 6, w // 6, 6, 3).mean(axis=(1, 3))
    sigma = np.sqrt(blocks(fast.variance) / 36 + blocks(full.variance) / 36)
    diff = np.abs(blocks(fast.rgba) - blocks(full.rgba))
    assert np.all(diff < 5 * sigma + 1e-4), float(np.max(diff / (sigma + 1e-9)))
    assert np.isfinite(fast.rgba).all()


def test_the_stopped_pixels_do_not_depend_on_threads_or_tiles():
    scene = _scene(res=(40, 30))
    kw = dict(samples=24, light_samples=1, adaptive_threshold=0.05, adaptive_min_samples=8)
    a = _render(scene, threads=1, tile_size=8, **kw)
    b = _render(scene, threads=2, tile_size=32, **kw)
    assert a.samples.min() < a.samples.max()
    assert np.array_equal(a.samples, b.samples) and np.array_equal(a.rgba, b.rgba)


def test_a_render_whose_every_pixel_converged_ends_before_its_sample_count():
    # nothing but a plain sky: every pixel's samples agree, so all stop at the minimum
    scene = make_scene([], [WHITE], World(color=np.array([0.3, 0.4, 0.5], np.float32)),
                       res=(16, 12))
    r = _render(scene, samples=4096, adaptive_min_samples=8)
    assert r.samples.min() == r.samples.max() == 8
    assert r.stats.adaptive["converged"] == 1.0 and not r.stats.time_limit_reached
    assert r.stats.adaptive["ended_converged"] and "(every pixel converged)" in r.stats.summary()
    # a time-limited render ends there too, long before its limit
    t = _render(scene, samples=0, time_limit=600.0, adaptive_min_samples=8)
    assert t.samples.max() == 8 and t.stats.time["render"] < 60


def test_a_render_region_only_judges_its_own_pixels():
    scene = _scene(res=(40, 30))
    r = Renderer(plan_render(scene, RenderSettings(samples=32, strategy="mis", light_samples=1,
                                                   adaptive_threshold=0.05,
                                                   adaptive_min_samples=8)))
    out = r.render(region=(10, 5, 30, 25))
    assert (out.samples[:5] == 0).all() and (out.samples[:, :10] == 0).all()
    inside = out.samples[5:25, 10:30]
    assert inside.min() == 8 and inside.max() == 32
