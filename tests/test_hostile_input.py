"""Geometry a hostile (or unlucky) user hands over: degenerate, tiny, huge, infinite.

A triangle is judged by its own shape; a bad vertex drops only its own triangle and
never decides anything about the others (issue 12).
"""
from __future__ import annotations

import functools
import warnings

import numpy as np
import pytest

from tessera.core import scene as sc
from tessera.core.integrator import render
from tessera.core.scene import World
from tessera.core.settings import RenderSettings

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere

WHITE = dict(name="w", kind=sc.DIFFUSE, base_color=(0.8, 0.8, 0.8))


def _scene(pos, nrm=None):
    pos = np.asarray(pos, np.float32)
    if nrm is None:
        nrm = np.tile(np.array([0, 0, 1], np.float32), (len(pos), 3, 1))
    camera = make_scene([], [], World()).camera
    return sc.Scene(pos, np.asarray(nrm, np.float32), np.zeros(len(pos), np.int32),
                    sc.Materials.from_list([WHITE]), camera, World(color=np.ones(3, np.float32)))


def _validated(pos, nrm=None):
    s = _scene(pos, nrm)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        s.validate()
    return s, [str(w.message) for w in caught]


def test_a_centimetre_bead_on_a_20_km_ground_keeps_every_triangle():
    ground, _ = plane(size=2e4)
    bead, _ = uv_sphere(center=(0, 0, 0.005), radius=0.005, rings=8, segments=16)
    s, messages = _validated(np.concatenate([ground, bead]))
    assert s.triangle_count == len(ground) + len(bead), messages
    assert not messages


def test_one_far_away_triangle_does_not_make_the_scene_disappear():
    bead, _ = uv_sphere(radius=0.5, rings=8, segments=16)
    far = np.array([[[1e9, 0, 0], [1e9 + 1e4, 0, 0], [1e9, 1e4, 0]]], np.float32)
    s, messages = _validated(np.concatenate([bead, far]))
    assert s.triangle_count == len(bead) + 1, messages


def test_an_infinite_vertex_drops_only_its_own_triangle_and_says_why():
    bead, _ = uv_sphere(radius=0.5, rings=8, segments=16)
    inf = np.array([[[0, 0, 0], [np.finfo(np.float32).max, 0, 0], [0, 1, 0]]], np.float32)
    s, messages = _validated(np.concatenate([bead, inf]))
    assert s.triangle_count == len(bead)
    assert len(messages) == 1 and "1 triangles with non-finite or infinite" in messages[0]
    assert s.extent() < 2.0          # the dropped vertex plays no part in the scene's size


@pytest.mark.parametrize("size", [1e-4, 1.0, 1e6])
def test_collinear_and_coincident_corners_are_dropped_at_any_size(size):
    good = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float64) * size
    collinear = np.array([[0, 0, 0], [1, 1, 0], [2, 2, 0]], np.float64) * size
    point = np.zeros((3, 3))
    sliver = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1e-4, 0]], np.float64) * size
    s, messages = _validated(np.stack([good, collinear, point, sliver]))
    assert s.triangle_count == 2                         # the good one and the thin sliver
    assert any("2 zero-area triangles were dropped" in m for m in messages), messages


def test_fuzzed_meshes_keep_every_valid_triangle_and_render_finite():
    # random meshes with NaN, Inf, FLT_MAX, huge and tiny coordinates, duplicated and
    # degenerate triangles, zero and NaN normals, and both windings: each valid triangle
    # (finite, below the infinite stand-in, corners clearly not collinear) is kept, and
    # the render is finite
    rng = np.random.default_rng(12)
    for case in range(12):
        n = 60
        scale = 10.0 ** rng.uniform(-4, 6)
        centre = rng.normal(size=3) * scale * 3
        pos = centre + rng.normal(size=(n, 3, 3)) * scale
        nrm = rng.normal(size=(n, 3, 3))
        kind = rng.integers(0, 8, n)
        pos[kind == 1, 0, 0] = np.nan
        pos[kind == 2, 1, 2] = np.inf
        pos[kind == 3, 2, 1] = np.finfo(np.float32).max
        pos[kind == 4, 2] = pos[kind == 4, 1]                       # coincident corners
        pos[kind == 5] = pos[kind == 5][:, [0, 2, 1]]               # other winding
        pos[kind == 6] = pos[np.nonzero(kind == 6)[0] - 1]          # a duplicate
        nrm[kind == 7] = 0.0
        nrm[rng.random(n) < 0.1, 0, 0] = np.nan
        p32 = pos.astype(np.float32)
        p = p32.astype(np.float64)
        area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
        longest2 = np.max([((p[:, i] - p[:, j]) ** 2).sum(1) for i, j in ((0, 1), (0, 2), (1, 2))],
                          axis=0)
        with np.errstate(invalid="ignore"):
            valid = (np.isfinite(p) & (np.abs(p) < 1e30)).all(axis=(1, 2)) & (area2 > 1e-6 * longest2)
        s = _scene(p32, nrm.astype(np.float32))
        s.object_names, s.object_ids = ["fuzz"], np.zeros(n, np.int32)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            s.validate()
        kept = {tuple(t.ravel()) for t in s.positions}
        assert all(tuple(t.ravel()) in kept for t in p32[valid]), case
        assert np.isfinite(s.normals).all() and np.allclose(np.linalg.norm(s.normals, axis=2), 1, atol=1e-5)
        look = s.positions.reshape(-1, 3).mean(axis=0) if s.triangle_count else np.zeros(3)
        s.camera = make_scene([], [], World(), eye=tuple(look + [0, -8 * scale, 2 * scale]),
                              target=tuple(look), res=(16, 12)).camera
        out = render(s, RenderSettings(samples=1, strategy="mis", seed=case))
        assert np.isfinite(out.rgba).all(), case


def test_a_render_leaves_no_reference_cycle_holding_the_hdri():
    # each render's environment (HDRI pixels, sampling tables) must be freed when the
    # render's objects go, not when the cyclic garbage collector happens to run
    import gc
    import weakref

    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from support.scenes import sun_sky_image

    world = World(image=sun_sky_image(64, 32, sun_ratio=1e3))
    scene = make_scene([(*uv_sphere(rings=8, segments=16), 0), (*plane(), 0)], [WHITE], world,
                       res=(16, 12))
    gc.collect()
    gc.disable()
    try:
        for strategy in ("mis", "regions", "pixel", "auto"):
            renderer = Renderer(plan_render(scene, RenderSettings(samples=1, strategy=strategy,
                                                                  regions=16)))
            renderer.render()
            refs = [weakref.ref(x) for x in (renderer, renderer.plan, renderer.environment,
                                             renderer.environment.sampler, renderer.shader)]
            del renderer
            alive = [r() for r in refs if r() is not None]
            assert not alive, (strategy, [type(x).__name__ for x in alive])
    finally:
        gc.enable()


# -- a precompute cache that lies ---------------------------------------------------------

def _damages(name: str, a: np.ndarray):
    """(label, damaged copy) for one member: out-of-range values of its own kind, a
    shorter array and a reshaped one."""
    out = []
    if a.dtype.kind == "f":
        for label, value in (("nan", np.nan), ("negative", -1.0), ("inf", np.inf)):
            d = a.copy()
            d.reshape(-1)[d.size // 2 if d.size else 0:][:1] = value
            out.append((label, d))
    elif a.dtype.kind in "iu":
        for label, value in (("negative", -5), ("too large", 10 ** 6)):
            d = a.astype(np.int64)
            d.reshape(-1)[d.size // 2 if d.size else 0:][:1] = value
            out.append((label, d.astype(a.dtype) if a.dtype.kind == "i" else d))
    else:
        out.append(("wrong text", np.array("bogus")))
    if name == "node_normals":                   # a plane turned over: a valid-looking tree
        d = a.copy()
        split = np.flatnonzero(np.any(a != 0, axis=1))[0]
        d[split] = -d[split]
        out.append(("flipped", d))
    if a.ndim:
        out.append(("truncated", a[:-1]))
        if a.ndim > 1:
            out.append(("flattened", a.reshape(-1)))
    return out


def _corruption_cases():
    return [(kind, member) for kind, members in (
        ("tessellation", ("regions", "depth", "triangles", "solid_angles", "region",
                          "region_solid_angles", "vertices", "tri_vertices", "node_normals",
                          "node_children", "node_triangle")),
        ("convolution_map", ("kind", "alpha", "map_res", "values", "pole_values")),
        ("visibility", ("resolution", "position", "normal", "radius", "images", "stats")),
        ("visibility_probe", ("found",)),
        ("irradiance", ("bright", "grid", "layout")))
        for member in members]


@pytest.fixture(scope="module")
def cached_occluder(tmp_path_factory):
    from support.scenes import sun_sky_image
    world = World(image=sun_sky_image(64, 32, sun_dir=(0.3, 0.5, 0.8), sun_ratio=1e3))
    glossy = dict(name="g", kind=sc.GLOSSY, base_color=(0.8, 0.8, 0.8), roughness=0.4)
    scene = make_scene([(*plane(size=20), 0),
                        (*uv_sphere(center=(0, 0, 1.1), radius=1.0, rings=12, segments=24), 1)],
                       [WHITE, glossy], world, eye=(0, -4, 1.5), target=(0, 0, 0.5), res=(24, 18))
    settings = dict(samples=1, strategy="regions", regions=16, map_res=8,
                    visibility_resolution=8, visibility_rays=64, seed=3)
    clean_dir = tmp_path_factory.mktemp("clean_cache")
    clean = render(scene, RenderSettings(precompute_cache_dir=str(clean_dir), **settings))
    assert {p.name.split("-")[0] for p in clean_dir.glob("*.npz")} == \
        {"tessellation", "convolution_map", "visibility", "visibility_probe", "irradiance"}
    return scene, settings, clean_dir, clean.rgba


@pytest.mark.parametrize("kind,member", _corruption_cases())
def test_every_corrupted_cache_member_is_rebuilt_with_a_warning(cached_occluder, tmp_path,
                                                               kind, member):
    # each member of each kind of entry, damaged in every way its type allows, is refused
    # with one warning naming the kind, rebuilt, and the image equals the clean render's
    import shutil

    from tessera.core.precompute_cache import PrecomputeCacheWarning
    scene, settings, clean_dir, clean = cached_occluder
    files = sorted(clean_dir.glob(f"{kind}-*.npz"))
    with np.load(files[0], allow_pickle=False) as npz:
        original = {name: npz[name] for name in npz.files}
    for label, damaged in _damages(member, original[member]):
        cache = tmp_path / f"{member}-{label}".replace(" ", "_")
        shutil.copytree(clean_dir, cache)
        np.savez(cache / files[0].name, **dict(original, **{member: damaged}))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got = render(scene, RenderSettings(precompute_cache_dir=str(cache), **settings))
        cache_warnings = [str(w.message) for w in caught
                          if issubclass(w.category, PrecomputeCacheWarning)]
        assert len(cache_warnings) == 1 and kind in cache_warnings[0], (label, cache_warnings)
        np.testing.assert_array_equal(got.rgba, clean, err_msg=f"{kind}.{member} {label}")


# members whose negative values are legitimate (coordinates, directions), and counts that
# may be as large as they like (the visibility pass's statistics: reports only)
_SIGNED = {"triangles", "vertices", "node_normals", "position", "normal", "bright"}
_UNBOUNDED = {"stats"}


@pytest.mark.parametrize("kind,member", _corruption_cases())
def test_impossible_contents_are_refused_even_under_a_matching_checksum(cached_occluder,
                                                                        tmp_path, kind, member):
    # a builder bug (or a hand edit that rewrites the checksum) must still not reach the
    # render: every value no valid entry can hold is refused by the entry's own parser
    import shutil

    from tessera.core import precompute_cache as pc
    scene, settings, clean_dir, clean = cached_occluder
    files = sorted(clean_dir.glob(f"{kind}-*.npz"))
    with np.load(files[0], allow_pickle=False) as npz:
        original = {name: npz[name] for name in npz.files}
    arrays = {k: v for k, v in original.items() if k not in pc._RESERVED}
    for label, damaged in _damages(member, original[member]):
        if (label == "negative" and member in _SIGNED) or (label == "too large"
                                                           and member in _UNBOUNDED):
            continue
        cache = tmp_path / f"{member}-{label}".replace(" ", "_")
        shutil.copytree(clean_dir, cache)
        entry = dict(arrays, **{member: damaged})
        reserved = {k: original[k] for k in pc._RESERVED}
        reserved[pc._CHECKSUM_MEMBER] = np.array(pc._checksum(entry))
        np.savez(cache / files[0].name, **entry, **reserved)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got = render(scene, RenderSettings(precompute_cache_dir=str(cache), **settings))
        cache_warnings = [str(w.message) for w in caught
                          if issubclass(w.category, pc.PrecomputeCacheWarning)]
        assert len(cache_warnings) == 1 and kind in cache_warnings[0], (label, cache_warnings)
        np.testing.assert_array_equal(got.rgba, clean, err_msg=f"{kind}.{member} {label}")


def test_every_damaged_pilot_entry_is_measured_again_with_a_warning(tmp_path, monkeypatch):
    # the pilot's measurements choose the light samples: a damaged entry must be refused,
    # measured again, and make the same choice and the same image as a clean one
    import shutil

    from tessera.core import strategy_choice
    from tessera.core.precompute_cache import PrecomputeCacheWarning
    monkeypatch.setattr(strategy_choice, "MIN_CAMERA_SAMPLES_TO_CHOOSE", 0)
    world = World(image=sun_sky_image(32, 16, sun_dir=(0.3, 0.5, 0.8), sun_ratio=1e2))
    scene = make_scene([(*plane(size=20), 0)], [WHITE], world, res=(16, 12))
    settings = dict(samples=1, strategy="mis", seed=3)
    clean_dir = tmp_path / "clean"
    clean = render(scene, RenderSettings(precompute_cache_dir=str(clean_dir), **settings))
    entry, = clean_dir.glob("pilot-*.npz")
    with np.load(entry, allow_pickle=False) as npz:
        original = {name: npz[name] for name in npz.files}
    damaged_any = 0
    for member in ("k0", "shares0", "variance0", "samples0"):
        for label, damaged in _damages(member, original[member]):
            cache = tmp_path / f"{member}-{label}".replace(" ", "_")
            shutil.copytree(clean_dir, cache)
            np.savez(cache / entry.name, **dict(original, **{member: damaged}))
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                got = render(scene, RenderSettings(precompute_cache_dir=str(cache), **settings))
            said = [str(w.message) for w in caught if issubclass(w.category, PrecomputeCacheWarning)]
            assert len(said) == 1 and "pilot" in said[0], (member, label, said)
            assert got.stats.light_samples == clean.stats.light_samples
            np.testing.assert_array_equal(got.rgba, clean.rgba, err_msg=f"{member} {label}")
            damaged_any += 1
    assert damaged_any >= 14


def test_a_centimetre_bead_casts_the_same_contact_shadow_on_a_20_km_ground():
    # the ray offsets must follow the geometry near the point, not the scene's extent:
    # the bead, its contact shadow and the ground around it render the same whether the
    # ground is 1 m or 20 km across (the 20 km one lost its contact shadow entirely when
    # the offset floor was 1e-6 of the extent, 2 cm)
    bead = (*uv_sphere(center=(0, 0, 0.005), radius=0.005, rings=16, segments=32), 0)
    images = {}
    for size in (1.0, 2e4):
        scene = make_scene([(*plane(size=size), 0), bead], [WHITE], World(color=np.ones(3, np.float32)),
                           eye=(0, -0.03, 0.012), target=(0, 0, 0.003), res=(48, 36),
                           clip_start=1e-4)
        images[size] = render(scene, RenderSettings(samples=128, strategy="brdf", seed=1,
                                                        light_samples=2)).rgba[..., 0]
    small, huge = images[1.0], images[2e4]
    contact = (slice(22, 26), slice(15, 33))        # the ground just in front of the bead
    assert small[contact].mean() < 0.6                # there is a contact shadow to keep
    assert abs(huge[contact].mean() / small[contact].mean() - 1) < 0.05
    assert abs(huge.mean() / small.mean() - 1) < 0.01


@functools.lru_cache(maxsize=None)
def _contact_render(scale: float) -> np.ndarray:
    """A sphere resting on a ground 10^4 times its size, lit by a low sun, seen from close
    by: its contact shadow and the lit ground around it, everything scaled by `scale`."""
    ball = uv_sphere(center=(0, 0, 0.5 * scale), radius=0.5 * scale, rings=16, segments=32)
    ground = plane(size=1e4 * scale)
    world = World(image=sun_sky_image(128, 64, sun_dir=(0.6, -0.3, 0.5), sun_ratio=1e3))
    s = make_scene([(*ball, 0), (*ground, 0)], [WHITE], world,
                   eye=(0.0, -2.2 * scale, 1.1 * scale), target=(0.0, 0.0, 0.3 * scale),
                   res=(48, 36), clip_start=0.01 * scale, clip_end=1e5 * scale)
    settings = RenderSettings(samples=4, strategy="mis", light_samples=2, seed=5, threads=1,
                              use_precompute_cache=False)
    return render(s, settings).rgba[..., :3].astype(np.float64)


@pytest.mark.parametrize("scale", [1e-4, 1e-2, 1e2])
def test_a_contact_shadow_renders_the_same_from_1e_4_to_1e6_units(scale):
    """Direct light from a world at infinity does not depend on the scene's size: a ball on
    a ground 10^4 times larger (0.5e-4 to 1e6 units across the cases) gives the image of
    the unit scene. Too small a ray offset shows as acne (a darker lit ground), too large
    a one as light leaking into the contact shadow; the same seed draws the same numbers,
    so only rounding may differ."""
    from tessera.core.metrics import block_means
    unit, scaled = _contact_render(1.0), _contact_render(scale)
    assert unit.min() < 0.1 * np.median(unit)           # the contact shadow is there
    np.testing.assert_allclose(block_means(scaled, 6), block_means(unit, 6), rtol=0.01, atol=1e-3)
    # pixel for pixel: rounding may move a few silhouette pixels, nothing else
    assert np.mean(np.abs(scaled - unit) > 0.02 * (unit + 0.05)) < 0.02
