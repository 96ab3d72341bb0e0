"""BRDF x environment convolution maps: lobes, map values against brute force, lookups."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from tessera.core import brdf
from tessera.core import convolution_maps as cm
from tessera.core import spherical_triangle as sph
from tessera.core.color import luminance
from tessera.core.environment import Environment
from tessera.core.scene import World

MAP_RES = 32
SUN_DIR = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])


# -- triangles and environments --------------------------------------------------------
def unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def octahedron(levels: int = 0) -> np.ndarray:
    """(8 * 2^levels, 3, 3) counter-clockwise triangles tiling the sphere: the octahedron's
    faces, each bisected `levels` times at the midpoint of its longest edge."""
    faces = []
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            for sz in (1.0, -1.0):
                a, b, c = np.diag([sx, sy, sz])
                faces.append((a, b, c) if sx * sy * sz > 0 else (a, c, b))
    tris = np.array(faces)
    for _ in range(levels):
        edge = np.stack([np.linalg.norm(tris[:, (k + 1) % 3] - tris[:, (k + 2) % 3], axis=-1)
                         for k in range(3)], axis=-1)
        # rotate so that the longest edge is (b, c); rotation keeps the orientation
        order = (np.argmax(edge, axis=-1)[:, None] + np.arange(3)) % 3
        tris = np.take_along_axis(tris, order[..., None], axis=1)
        a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
        m = unit(b + c)
        tris = np.concatenate([np.stack([a, b, m], 1), np.stack([a, m, c], 1)])
    return tris


def solid_angles(tris: np.ndarray) -> np.ndarray:
    return sph.solid_angle(tris[:, 0], tris[:, 1], tris[:, 2])


def containing(tris: np.ndarray, d) -> np.ndarray:
    inside = sph.contains(tris[:, 0], tris[:, 1], tris[:, 2], np.asarray(d, np.float64))
    return tris[np.nonzero(inside)[0][0]]


def small_triangle(centre, radius: float) -> np.ndarray:
    """A counter-clockwise equilateral-ish triangle of circumradius `radius` (radians)."""
    n = unit(centre)
    t = unit(np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0]))
    b = np.cross(n, t)
    ang = 2 * np.pi * np.arange(3) / 3
    return unit(n + np.tan(radius) * (np.cos(ang)[:, None] * t + np.sin(ang)[:, None] * b))


def sky_image(height: int) -> np.ndarray:
    """A smooth, coloured sky (bright zenith, darker ground, an azimuthal gradient)."""
    probe = Environment(World(image=np.zeros((height, 2 * height, 3), np.float32)))
    d = probe.pixel_directions("world")
    base = 0.15 + 0.8 * (0.5 + 0.5 * d[..., 2]) ** 2 + 0.3 * (0.5 + 0.5 * d[..., 0])
    return (base[..., None] * np.array([0.8, 1.0, 1.3])).astype(np.float32)


def with_sun(img: np.ndarray, ratio: float = 1e4) -> np.ndarray:
    """One pixel of the map `ratio` x brighter than the sky's mean, at SUN_DIR (the
    pixel is 0.5 degrees for a 720 x 360 map)."""
    H, W = img.shape[:2]
    row = int(np.arccos(SUN_DIR[2]) / np.pi * H)
    col = int(((0.5 - np.arctan2(SUN_DIR[1], SUN_DIR[0]) / (2 * np.pi)) % 1.0) * W)
    out = img.copy()
    out[row, col] = img.mean(axis=(0, 1)) * ratio
    return out


@functools.lru_cache(maxsize=None)
def environment(kind: str, height: int = 360) -> Environment:
    sky = sky_image(height)
    return Environment(World(image=with_sun(sky) if kind == "sun" else sky))


def brute_force(lobe, tri, env, free_dirs, n: int = 400) -> np.ndarray:
    """C_t(f) by dense stratified sampling of the triangle: (len(free_dirs),)."""
    g = (np.arange(n) + 0.5) / n
    u = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    w = sph.sample_uniform(tri[0], tri[1], tri[2], u)
    lum = luminance(env.radiance(w)).astype(np.float64)
    omega = float(solid_angles(tri[None])[0])
    dens = lobe.density(w @ np.asarray(free_dirs, np.float64).T)          # (N, F)
    return (dens * lum[:, None]).sum(axis=0) * omega / len(w)


def probe_texels(tri, width: float) -> np.ndarray:
    """Flat texel indices at angular distances 0 .. 4 lobe widths from the triangle's
    centre: where the map has its peak, its flanks and its tail."""
    dirs = cm.texel_directions(MAP_RES).reshape(-1, 3)
    centre = unit(tri.sum(axis=0))
    angle = np.arccos(np.clip(dirs @ centre, -1, 1))
    picks = [int(np.argmin(np.abs(angle - k * width))) for k in (0.0, 0.5, 1.0, 2.0, 4.0)]
    return np.unique(picks)


# -- lobes -------------------------------------------------------------------------------
@pytest.mark.parametrize("lobe", [cm.LobeSpec("diffuse")]
                         + [cm.LobeSpec("glossy", a) for a in (0.02, 0.05, 0.2, 0.5, 1.0)],
                         ids=lambda lobe: f"{lobe.kind}-{lobe.alpha}")
def test_lobe_densities_integrate_to_one(lobe):
    # the lobe depends on theta only: integrate 2 pi sin(theta) g(cos theta) on a fine grid
    n = 400_000
    theta = (np.arange(n) + 0.5) * (np.pi / n)
    total = np.sum(lobe.density(np.cos(theta)) * np.sin(theta)) * 2 * np.pi * (np.pi / n)
    assert abs(total - 1.0) < 1e-4, total


def test_glossy_lobe_is_ggx_reflection_at_normal_incidence():
    rng = np.random.default_rng(3)
    f = unit(rng.normal(size=(500, 3)))
    w = unit(rng.normal(size=(500, 3)))
    keep = np.einsum("ij,ij->i", f, w) > -0.99           # the half vector exists
    f, w = f[keep], w[keep]
    for alpha in (0.05, 0.4):
        h = unit(f + w)
        expected = brdf.ggx_d(alpha * alpha, np.einsum("ij,ij->i", f, h)) / 4
        got = cm.LobeSpec("glossy", alpha).density(np.einsum("ij,ij->i", f, w))
        np.testing.assert_allclose(got, expected, rtol=1e-6)
    assert cm.LobeSpec("glossy", 0.1).density(np.float32(1.0)).dtype == np.float32


def test_lobe_spec_validates_and_keys():
    assert cm.LobeSpec("diffuse", 0.7) == cm.LobeSpec("diffuse")
    assert cm.LobeSpec("diffuse").key() != cm.LobeSpec("glossy", 0.1).key()
    assert cm.LobeSpec("glossy", 0.1).key() != cm.LobeSpec("glossy", 0.2).key()
    for bad in (("glossy", 0.0), ("glossy", float("nan")), ("mirror", 0.1)):
        with pytest.raises(ValueError):
            cm.LobeSpec(*bad)


def test_minimum_alpha_resolves_the_lobe():
    """The constant: a point light's map, read between texels, keeps the lobe's shape.

    Measured L1 error of the interpolated lobe over 16 random light directions, R = 32,
    mean (worst): alpha * R = 1: 0.31 (0.41), 1.57: 0.14 (0.18), 2: 0.10 (0.12), 3: 0.05
    (0.06); the worst peak kept is 0.28, 0.54, 0.66, 0.82 of the true one."""
    rng = np.random.default_rng(0)
    f = unit(rng.normal(size=(200_000, 3)))
    lights = unit(rng.normal(size=(16, 3)))
    for R in (16, 32):
        tex = cm.texel_directions(R).reshape(-1, 3)
        poles = np.array([[0, 0, 1.0], [0, 0, -1.0]])

        def interpolation_error(alpha):
            lobe = cm.LobeSpec("glossy", alpha)
            cmap = cm.ConvolutionMap(lobe, R, lobe.density(tex @ lights.T).reshape(R, 2 * R, -1),
                                     lobe.density(poles @ lights.T))
            true = lobe.density(f @ lights.T)
            l1 = np.abs(cmap.lookup(f) - true).sum(axis=0) / true.sum(axis=0)
            peak = np.diagonal(cmap.lookup(lights)) / lobe.density(1.0)
            return l1.max(), peak.min()

        l1, peak = interpolation_error(cm.minimum_alpha(R))
        assert l1 < 0.13 and peak > 0.6, (R, l1, peak)
        # and not needlessly broad: half as wide is markedly worse
        l1_half, peak_half = interpolation_error(cm.minimum_alpha(R) / 2)
        assert l1_half > 0.25 and peak_half < 0.5, (R, l1_half, peak_half)


# -- map values against brute force ------------------------------------------------------
def test_texel_directions_layout():
    d = cm.texel_directions(4)
    assert d.shape == (4, 8, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    np.testing.assert_allclose(np.arccos(d[:, 0, 2]), np.pi * (np.arange(4) + 0.5) / 4)
    np.testing.assert_allclose(np.mod(np.arctan2(d[1, :, 1], d[1, :, 0]), 2 * np.pi),
                               2 * np.pi * (np.arange(8) + 0.5) / 8)


@functools.lru_cache(maxsize=None)
def probe_triangles() -> dict:
    """Large (an octahedron face), medium (~0.1 sr), tiny (~1e-4 sr), all holding or near
    the sun, and one at the pole."""
    tiny = small_triangle(unit(SUN_DIR + [0.003, 0.0, 0.0]), 0.0088)
    return {"large": containing(octahedron(0), SUN_DIR),
            "medium": containing(octahedron(4), SUN_DIR),
            "tiny": tiny,
            "pole": containing(octahedron(6), unit([0.01, 0.02, 1.0]))}


def test_supersample_grid_is_sample_uniform():
    """The builder fills in sample_uniform's grid from its u1 = 0 and u1 = 1 ends (Arvo's
    arc from B to C'); that must be sample_uniform itself, for large and tiny triangles."""
    rng = np.random.default_rng(4)
    tris = np.concatenate([octahedron(0), octahedron(5)[::9],
                           np.stack([small_triangle(unit(rng.normal(size=3)), r)
                                     for r in (1e-2, 1e-3, 1e-4, 3e-5, 1e-6)])])
    g0, g1, share = cm._cell_grid(5, 3)
    got = cm._grid_points(tris, g0, g1)
    u = np.stack(np.meshgrid(g0, g1, indexing="ij"), axis=-1)
    want = sph.sample_uniform(tris[:, None, None, 0], tris[:, None, None, 1],
                              tris[:, None, None, 2], u[None])
    assert np.abs(got - want).max() < 1e-12
    np.testing.assert_allclose(share.sum(), 1.0)


@pytest.mark.parametrize("sky", ["smooth", "sun"])
@pytest.mark.parametrize("lobe", [cm.LobeSpec("diffuse"),
                                  cm.LobeSpec("glossy", cm.minimum_alpha(MAP_RES)),
                                  cm.LobeSpec("glossy", 0.3)],
                         ids=lambda lobe: f"{lobe.kind}-{lobe.alpha:.3f}")
def test_map_values_match_brute_force(lobe, sky):
    env = environment(sky)
    tris = probe_triangles()
    assert abs(solid_angles(tris["tiny"][None])[0] - 1e-4) < 3e-5
    stacked = np.stack(list(tris.values()))
    cmap = cm.build_convolution_map(lobe, stacked, solid_angles(stacked), env, MAP_RES)
    flat = cmap.values.reshape(-1, len(tris))
    texels = cm.texel_directions(MAP_RES).reshape(-1, 3)
    for t, (name, tri) in enumerate(tris.items()):
        picks = probe_texels(tri, lobe.width if lobe.kind == "glossy" else 0.5)
        ref = brute_force(lobe, tri, env, texels[picks])
        got = flat[picks, t]
        # relative error, where the value is at least a tenth of the triangle's largest
        scale = np.maximum(ref, 0.1 * ref.max())
        err = np.abs(got - ref) / scale
        assert err.max() < 0.03, (name, np.round(err, 4), got, ref)


@pytest.mark.parametrize("sky", ["smooth", "sun"])
def test_diffuse_maps_sum_to_the_irradiance(sky):
    """Over a whole tessellation, sum_t C_t(f) is the cosine-convolved environment."""
    env = environment(sky, 180)
    tris = octahedron(7)
    R = 16
    cmap = cm.build_convolution_map(cm.LobeSpec("diffuse"), tris, solid_angles(tris), env, R)
    f = cm.texel_directions(R).reshape(-1, 3)
    pix = env.pixel_directions("world").reshape(-1, 3)
    weight = (env.luminance_image() * env.pixel_solid_angles()).reshape(-1)
    ref = (np.maximum(f @ pix.T, 0.0) / np.pi) @ weight
    got = cmap.values.sum(axis=-1, dtype=np.float64).reshape(-1)
    np.testing.assert_allclose(got, ref, rtol=0.01)
    poles = np.maximum(np.array([[0, 0, 1.0], [0, 0, -1.0]]) @ pix.T, 0) / np.pi @ weight
    np.testing.assert_allclose(cmap.pole_values.sum(axis=-1), poles, rtol=0.01)


@pytest.mark.parametrize("lobe, tol", [(cm.LobeSpec("diffuse"), 1e-3),
                                       (cm.LobeSpec("glossy", 0.3), 1e-3),
                                       (cm.LobeSpec("glossy", cm.minimum_alpha(MAP_RES)), 1e-2)],
                         ids=["diffuse", "glossy-0.3", "glossy-min"])
def test_white_world_maps_sum_to_one(lobe, tol):
    """Normalised lobes: a white world gives sum_t C_t(f) = 1 everywhere. (Cells 0.7 alpha
    wide leave the narrowest lobe up to 0.65 % off where its peak falls inside a cell:
    measured -0.64 %, rms 0.18 %; cells alpha wide would be 2 % off.)"""
    env = Environment(World(color=np.ones(3, np.float32)))
    tris = octahedron(7)
    cmap = cm.build_convolution_map(lobe, tris, solid_angles(tris), env, MAP_RES)
    total = cmap.values.sum(axis=-1, dtype=np.float64)
    assert np.abs(total - 1).max() < tol, (total.min(), total.max())
    assert np.abs(cmap.pole_values.sum(axis=-1) - 1).max() < tol


def test_black_and_tiny_worlds_give_finite_maps():
    tris = octahedron(3)
    omega = solid_angles(tris)
    black = Environment(World(color=np.zeros(3, np.float32)))
    for lobe in (cm.LobeSpec("diffuse"), cm.LobeSpec("glossy", 0.1)):
        cmap = cm.build_convolution_map(lobe, tris, omega, black, 8)
        assert cmap.values.shape == (8, 16, len(tris)) and not cmap.values.any()
        dark = Environment(World(image=np.zeros((4, 8, 3), np.float32)))
        assert not cm.build_convolution_map(lobe, tris, omega, dark, 8).values.any()
        # a map with more texels (2 * 32^2) than the environment has pixels (4 x 8)
        tiny = Environment(World(image=np.full((4, 8, 3), 2.0, np.float32)))
        cmap = cm.build_convolution_map(lobe, tris, omega, tiny, 32)
        assert np.isfinite(cmap.values).all() and (cmap.values >= 0).all()
        np.testing.assert_allclose(cmap.values.sum(axis=-1), 2.0, rtol=0.02)


def test_degenerate_triangles_contribute_nothing():
    tris = octahedron(2)
    flat = np.stack([tris[0, 0], tris[0, 0], tris[0, 1]])[None]
    both = np.concatenate([tris, flat])
    cmap = cm.build_convolution_map(cm.LobeSpec("glossy", 0.1), both, solid_angles(both),
                                    environment("sun", 90), 8)
    assert np.isfinite(cmap.values).all()
    assert not cmap.values[..., -1].any()


# -- lookup ------------------------------------------------------------------------------
def random_map(R=8, T=5, seed=1) -> cm.ConvolutionMap:
    rng = np.random.default_rng(seed)
    return cm.ConvolutionMap(cm.LobeSpec("glossy", 0.2), R,
                             rng.random((R, 2 * R, T)).astype(np.float32),
                             rng.random((2, T)).astype(np.float32))


def test_lookup_reproduces_texel_values():
    cmap = random_map()
    R = cmap.map_res
    got = cmap.lookup(cm.texel_directions(R).reshape(-1, 3))
    assert got.dtype == np.float32 and got.shape == (2 * R * R, 5)
    np.testing.assert_allclose(got, cmap.values.reshape(-1, 5), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(cmap.lookup(np.array([[0, 0, 1.0], [0, 0, -1.0]])),
                               cmap.pole_values, rtol=1e-6)


def test_lookup_is_bilinear_between_texel_centres():
    cmap = random_map()
    R = cmap.map_res
    v = cmap.values
    theta = np.pi * (3 + 0.5 + 0.25) / R         # a quarter of the way from row 3 to row 4
    phi = np.pi * (5 + 0.5 + 0.6) / R            # 0.6 of the way from column 5 to column 6
    d = np.array([[np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)]])
    expected = (0.75 * (0.4 * v[3, 5] + 0.6 * v[3, 6]) + 0.25 * (0.4 * v[4, 5] + 0.6 * v[4, 6]))
    np.testing.assert_allclose(cmap.lookup(d)[0], expected, rtol=1e-5)


def test_lookup_is_continuous_across_the_seam_and_the_poles():
    cmap = random_map()
    eps = 1e-7
    for theta in (0.3, 1.5, 2.9):
        # phi = 0 is the seam between the last column and the first
        a = [np.sin(theta) * np.cos(eps), np.sin(theta) * np.sin(eps), np.cos(theta)]
        b = [np.sin(theta) * np.cos(-eps), np.sin(theta) * np.sin(-eps), np.cos(theta)]
        la, lb = cmap.lookup(np.array([a, b]))
        assert np.abs(la - lb).max() < 1e-5
    # the same point approached from opposite sides of each pole
    for z in (1.0, -1.0):
        s = eps
        pts = np.array([[s, 0, z], [-s, 0, z], [0, s, z], [0, -s, z], [0, 0, z]])
        vals = cmap.lookup(unit(pts))
        assert np.abs(vals - vals[-1]).max() < 1e-5, vals
    # and across the first row centre, where the pole blend takes over
    R = cmap.map_res
    t0 = np.pi * 0.5 / R
    d = np.array([[np.sin(t), 0.3, np.cos(t)] for t in (t0 - eps, t0 + eps)])
    la, lb = cmap.lookup(unit(d))
    assert np.abs(la - lb).max() < 1e-4


def test_lookup_never_nan_for_any_unit_direction():
    cmap = random_map(R=4, T=3)
    rng = np.random.default_rng(5)
    specials = np.array([[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, 0], [-1.0, 0, 0], [0, -1.0, 0],
                         [-1.0, -0.0, 0], [-1.0, 1e-300, 0], [0, 0, -0.0 - 1.0],
                         [np.nextafter(0, 1), 0, 1.0]])
    d = np.concatenate([unit(rng.normal(size=(10_000, 3))), specials])
    out = cmap.lookup(d)
    assert out.shape == (len(d), 3) and out.dtype == np.float32
    assert np.isfinite(out).all()
    lo, hi = cmap.values.min(), cmap.values.max()
    assert (out >= min(lo, cmap.pole_values.min()) - 1e-6).all()
    assert (out <= max(hi, cmap.pole_values.max()) + 1e-6).all()


def test_to_arrays_round_trip(tmp_path):
    tris = octahedron(3)
    cmap = cm.build_convolution_map(cm.LobeSpec("glossy", 0.25), tris, solid_angles(tris),
                                    environment("sun", 90), 8)
    path = tmp_path / "map.npz"
    np.savez(path, **cmap.to_arrays())
    with np.load(path, allow_pickle=False) as data:
        back = cm.ConvolutionMap.from_arrays(dict(data))
    assert back.lobe == cmap.lobe and back.map_res == cmap.map_res
    np.testing.assert_array_equal(back.values, cmap.values)
    np.testing.assert_array_equal(back.pole_values, cmap.pole_values)
    d = unit(np.random.default_rng(2).normal(size=(100, 3)))
    np.testing.assert_array_equal(back.lookup(d), cmap.lookup(d))


def test_a_stop_request_ends_the_build_between_chunks():
    from tessera.core.cancel import RenderCancelled
    tris = octahedron(6)                      # 512 triangles: several chunks
    env = environment("sun")
    asked = []
    with pytest.raises(RenderCancelled):
        cm.build_convolution_map(cm.LobeSpec("diffuse"), tris, solid_angles(tris), env, 16,
                                 should_stop=lambda: asked.append(1) or len(asked) > 1)
    assert len(asked) == 2                    # it asked before each chunk, stopped at once
    # never asked to stop: the same call builds the map
    cmap = cm.build_convolution_map(cm.LobeSpec("diffuse"), tris, solid_angles(tris), env, 16,
                                    should_stop=lambda: False)
    assert np.isfinite(cmap.values).all() and cmap.values.max() > 0
