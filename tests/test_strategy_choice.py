"""The pilot's choices (core/strategy_choice.py): the variance model, the light-sample
count, and the renders that follow them."""
import numpy as np
import pytest

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core import camera_samples, strategy_choice
from tessera.core.integrator import Renderer, render
from tessera.core.plan import plan_render
from tessera.core.scene import DIFFUSE, GLOSSY, World
from tessera.core.settings import RenderSettings

WHITE = dict(name="white", kind=DIFFUSE, base_color=(1.0, 1.0, 1.0))


@pytest.mark.parametrize("errors, expected, evaluated", [
    ({1: 5, 2: 4, 4: 3, 8: 2, 16: 1}, 16, {4, 8, 16}),      # falling all the way up
    ({1: 1, 2: 2, 4: 3, 8: 4, 16: 5}, 1, {1, 2, 4, 8}),     # rising: all the way down
    ({1: 3, 2: 1, 4: 2, 8: 4, 16: 5}, 2, {1, 2, 4, 8}),     # a minimum below the pair
    ({1: 3, 2: 2, 4: 1, 8: 2, 16: 3}, 4, {2, 4, 8}),        # at the pair's lower count
    ({1: 3, 2: 2, 4: 2, 8: 2, 16: 3}, 4, {2, 4, 8}),        # ties go to fewer
])
def test_the_count_search_walks_from_the_middle_pair_while_the_error_falls(
        errors, expected, evaluated):
    seen = set()
    chosen = strategy_choice.search((1, 2, 4, 8, 16), lambda k: seen.add(k) or errors[k])
    assert chosen == expected and seen == evaluated
    assert strategy_choice.search((3,), lambda k: 1 / 0) == 3      # one count: nothing to measure


@pytest.mark.parametrize("errors, expected, evaluated", [
    # the second technique's half is best, its quarter better still, its eighth not
    ({None: 4, (1, .5): 3, (.5, 1): 5, (1, .25): 2, (1, .125): 2.5}, (1, .25),
     {None, (1, .5), (.5, 1), (1, .25), (1, .125)}),
    # no half split beats the even one: nothing further is tried
    ({None: 1, (1, .5): 3, (.5, 1): 2}, None, {None, (1, .5), (.5, 1)}),
    # the first technique's half, and a tie at its quarter goes to fewer directions
    ({None: 4, (1, .5): 5, (.5, 1): 3, (.25, 1): 3, (.125, 1): 4}, (.25, 1),
     {None, (1, .5), (.5, 1), (.25, 1), (.125, 1)}),
])
def test_the_split_search_halves_the_others_share_while_the_error_falls(
        errors, expected, evaluated):
    seen = set()
    chosen = strategy_choice.search_split(2, 8, lambda s: seen.add(s) or errors[s])
    assert chosen == expected and seen == evaluated


def test_the_split_search_skips_splits_that_round_to_the_same_counts():
    seen = []
    # 2 light samples: a half is 1 direction and so are a quarter and an eighth
    chosen = strategy_choice.search_split(3, 2, lambda s: seen.append(s) or (2 if s is None else 1))
    assert chosen == (1, .5, .5)            # the first of the tied halves
    assert seen == [None, (1, .5, .5), (.5, 1, .5), (.5, .5, 1)]
    # one light sample, or one technique: no split to try
    assert strategy_choice.search_split(2, 1, lambda s: 1 / 0) is None
    assert strategy_choice.search_split(1, 8, lambda s: 1 / 0) is None


def test_the_split_minimises_the_modelled_error_at_equal_time():
    # the second technique's directions only add variance (as BSDF sampling of a diffuse
    # surface under a sun does beside environment sampling): fewer of them win
    def shade(strategy, k, shares, pixel_ids, sample_idx, seed):
        counts = strategy_choice.split_counts(k, shares, 2)
        rng = np.random.default_rng([seed, k, *counts])
        n = pixel_ids.size
        spread = 0.1 / counts[0] + 0.02 * counts[1] / counts[0]
        return 1.0 + np.sqrt(spread) * rng.standard_normal((n, 3))
    candidate, _ = _fake_candidate(0.0, 1.0)
    best, why = strategy_choice.choose([candidate], shade, 64, 48, light_samples=(8,),
                                       split=True)
    assert best.shares == (1.0, 0.125), why
    assert "at 8 light samples split 8/1 expected cleanest" in why
    even, _ = strategy_choice.choose([candidate], shade, 64, 48, light_samples=(8,))
    assert even.shares is None


def test_the_pilots_buy_equal_cost():
    cost = lambda k, shares=None: strategy_choice.relative_cost("mis", light_samples=k,
                                                                shares=shares)
    spent = {k: strategy_choice.pilot_samples(cost, k) * cost(k)
             for k in strategy_choice.LIGHT_SAMPLE_CHOICES}
    budget = spent[strategy_choice.BUDGET_LIGHT_SAMPLES]
    assert strategy_choice.pilot_samples(cost, 8) == strategy_choice.PILOT_SAMPLES
    assert all(abs(v / budget - 1) < 0.15 for v in spent.values()), spent
    assert strategy_choice.pilot_samples(cost, 1) >= 3 * strategy_choice.PILOT_SAMPLES


def test_the_relative_variance_of_two_means_is_one_samples_for_independent_samples():
    rng = np.random.default_rng(3)
    mean, sd, samples = 2.0, 0.5, 8
    first, second = (mean + sd * rng.standard_normal((4000, samples, 3)) for _ in range(2))
    got = strategy_choice.relative_variance(first, second)
    assert got == pytest.approx(sd ** 2 / (mean ** 2 + 1e-2), rel=0.05)


def _fake_candidate(camera_part: float, light_part: float):
    """A candidate whose samples vary by camera_part per camera sample plus light_part / K
    per light-sample mean, with the mis cost model."""
    def shade(strategy, k, shares, pixel_ids, sample_idx, seed):
        rng = np.random.default_rng([seed, k])
        n = pixel_ids.size
        return (1.0 + np.sqrt(camera_part) * rng.standard_normal((n, 3))
                + np.sqrt(light_part / k) * rng.standard_normal((n, 3)))

    class Named:
        name = "mis"
        techniques = ("env", "brdf")
    cost = lambda k, shares=None: strategy_choice.relative_cost("mis", light_samples=k,
                                                                shares=shares)
    return strategy_choice.Candidate(Named(), cost), shade


@pytest.mark.parametrize("camera_part, light_part, expected", [
    (0.0, 1.0, 16),        # only the light samples vary: as many as allowed
    (1.0, 0.01, 1),        # only the camera rays vary: one light sample is enough
    # both: where cost x (A + B / K) is least (12 % below 1 and 4), small beside the
    # mean so that relMSE's normalisation by the noisy mean does not move it
    (0.04, 0.095, 2),
])
def test_the_light_sample_count_minimises_the_modelled_error_at_equal_time(
        camera_part, light_part, expected):
    candidate, shade = _fake_candidate(camera_part, light_part)
    best, why = strategy_choice.choose([candidate], shade, 64, 48)
    assert best is candidate and best.light_samples == expected, why
    errors = {k: candidate.error_at_equal_time(k) for k, shares in candidate.measured
              if shares is None}
    assert min(errors, key=errors.get) == expected
    assert f"at {expected} light samples" in why


def test_a_count_given_by_the_settings_is_kept_and_piloted_once():
    candidate, shade = _fake_candidate(0.0, 1.0)
    counts = []
    best, _ = strategy_choice.choose(
        [candidate], lambda s, k, *rest: counts.append(k) or shade(s, k, *rest), 64, 48,
        light_samples=(3,))
    assert best.light_samples == 3 and set(counts) == {3}
    assert len(counts) == len(strategy_choice.PILOT_SEEDS)


def _glossy_under_a_sun(res=(32, 24)):
    world = World(image=sun_sky_image(64, 32, sun_dir=(0.3, 0.5, 0.8), sun_ratio=1e3))
    glossy = dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.3)
    return make_scene([(*uv_sphere(center=(0, 0, 1.0), radius=1.0, rings=16, segments=32), 0),
                       (*plane(size=20), 1)], [glossy, WHITE], world, eye=(0, -4, 1.5),
                      target=(0, 0, 0.6), res=res)


def test_automatic_light_samples_are_chosen_for_any_strategy_and_stated(monkeypatch):
    monkeypatch.setattr(strategy_choice, "MIN_CAMERA_SAMPLES_TO_CHOOSE", 0)
    # 128x96: enough pixels for the pilot's grid (at 32x24 its choice follows its seeds)
    scene = _glossy_under_a_sun((128, 96))
    r = Renderer(plan_render(scene, RenderSettings(samples=2, strategy="mis", seed=1)))
    stage = r.plan.log.find("strategy_choice")
    assert stage is not None and stage.built.startswith("light samples: mis at ")
    chosen = stage.details["mis"]["light_samples"]
    assert chosen in strategy_choice.LIGHT_SAMPLE_CHOICES
    assert r.strategy.light_samples == chosen
    # under a sun the light samples vary far more than the camera rays do
    assert chosen > 2
    assert r.render().stats.light_samples == chosen
    # a count the settings give is used as it is, with no pilot for it
    fixed = Renderer(plan_render(scene, RenderSettings(samples=2, strategy="mis",
                                                       light_samples=3)))
    assert fixed.strategy.light_samples == 3 and fixed.plan.log.find("strategy_choice") is None


def test_the_pilots_split_is_the_one_rendered_and_stated(monkeypatch):
    monkeypatch.setattr(strategy_choice, "MIN_CAMERA_SAMPLES_TO_CHOOSE", 0)
    scene = _diffuse_under_a_sun()
    r = Renderer(plan_render(scene, RenderSettings(samples=2, strategy="mis", seed=1,
                                                   use_light_sample_split=True)))
    stage = r.plan.log.find("strategy_choice")
    details = stage.details["mis"]
    assert any(" split " in name for name in details["pilot"])     # splits were measured
    stats = r.render().stats
    assert stats.directions == dict(zip(("env", "brdf"), details["directions"]))
    # one technique keeps every light sample, and the line says how they were split
    k, directions = stats.light_samples, details["directions"]
    assert max(directions) == k and min(directions) >= 1
    split = "" if min(directions) == k else " split " + "/".join(map(str, directions))
    assert f"at {k} light samples{split} expected cleanest" in stage.built
    # off (the default): every technique draws them all, and no split is measured
    off = Renderer(plan_render(scene, RenderSettings(samples=2, strategy="mis", seed=1)))
    details = off.plan.log.find("strategy_choice").details["mis"]
    assert not any(" split " in name for name in details["pilot"])
    k = off.strategy.light_samples
    assert off.render().stats.directions == {"env": k, "brdf": k}


def _diffuse_under_a_sun(res=(128, 96)):
    world = World(image=sun_sky_image(64, 32, sun_dir=(0.3, 0.5, 0.8), sun_ratio=3e3))
    return make_scene([(*uv_sphere(center=(0, 0, 1.0), radius=1.0, rings=16, segments=32), 0),
                       (*plane(size=20), 0)], [WHITE], world, eye=(0, -4, 1.5),
                      target=(0, 0, 0.6), res=res)


@pytest.mark.parametrize("samples, expected", [(1, (2,)), (3, (2,)), (4, None), (0, None)])
def test_a_short_render_keeps_the_default_count_and_says_why(samples, expected):
    # 320x240: 4 samples (or a time limit) are worth a pilot for the count, 3 are not
    choices = strategy_choice.light_sample_choices(0, 320 * 240 * samples)
    assert choices == (expected or strategy_choice.LIGHT_SAMPLE_CHOICES)
    assert strategy_choice.light_sample_choices(5, 320 * 240 * samples) == (5,)
    scene = _glossy_under_a_sun((16, 12))
    r = Renderer(plan_render(scene, RenderSettings(samples=2, strategy="mis")))
    assert r.strategy.light_samples == strategy_choice.DEFAULT_LIGHT_SAMPLES
    assert r.plan.log.find("strategy_choice") is None
    assert any("not worth a pilot for the count" in b for b in r.plan.log.built)


def test_a_render_does_not_depend_on_how_its_points_are_chunked(monkeypatch):
    # many light samples cut a batch into more chunks: the same numbers, the same image
    scene = _glossy_under_a_sun((24, 18))
    settings = RenderSettings(samples=4, strategy="mis", light_samples=16, seed=3,
                              tile_size=24)
    whole = render(scene, settings).rgba
    monkeypatch.setattr(camera_samples, "_DIRECTIONS_PER_CHUNK", 16 * 37)
    np.testing.assert_array_equal(render(scene, settings).rgba, whole)


def test_the_pilot_is_read_back_for_the_same_scene_and_settings(monkeypatch, tmp_path):
    monkeypatch.setattr(strategy_choice, "MIN_CAMERA_SAMPLES_TO_CHOOSE", 0)
    scene = _glossy_under_a_sun()

    def plan(**kw):
        st = dict(samples=2, strategy="mis", seed=1, precompute_cache_dir=str(tmp_path))
        return plan_render(scene, RenderSettings(**{**st, **kw}))

    def pilot(p):
        stage = p.log.find("strategy_choice")
        return stage, [c["hit"] for c in stage.cache if c["kind"] == "pilot"]
    first, hits = pilot(plan())
    assert hits == [False]
    # another seed and thread count read it back, and shade nothing for it
    real = camera_samples.CameraSampleShader.shade
    monkeypatch.setattr(camera_samples.CameraSampleShader, "shade",
                        lambda *a, **k: pytest.fail("the pilot shaded again"))
    again = plan(seed=9, threads=1)
    second, hits = pilot(again)
    assert pilot(plan(samples=24))[1] == [True]     # an artist's next sample count too
    assert hits == [True] and "read from the precompute cache" in second.built
    assert second.details == first.details
    assert again.strategy.light_samples == first.details["mis"]["light_samples"]
    monkeypatch.setattr(camera_samples.CameraSampleShader, "shade", real)
    # what the pilot measures changes with the scene and with the shading settings
    assert pilot(plan(mis_heuristic="power"))[1] == [False]
    scene.materials.roughness[0] = 0.6
    assert pilot(plan())[1] == [False]
    scene.world.image[3, 5] *= 4.0          # the World's pixels key it too
    assert pilot(plan())[1] == [False]
    assert pilot(plan(seed=4))[1] == [True]
    # and nothing is kept with the cache off
    files = sorted(tmp_path.iterdir())
    assert pilot(plan(use_precompute_cache=False, seed=2))[1] == [False]
    assert sorted(tmp_path.iterdir()) == files
