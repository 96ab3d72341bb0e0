"""Environment radiance (Cycles conventions) and environment importance sampling."""
from __future__ import annotations

import functools
import os

import numpy as np
import pytest

from tessera.core import environment as envmod
from tessera.core.environment import Environment, luminance
from tessera.core.environment_sampler import EnvironmentSampler
from tessera.core.scene import World, clean_world

from support.chi2 import ChiSquareTest, SphericalBins
from support.scenes import sun_sky_image

P_MIN = 1e-3


# -- fixtures and helpers ------------------------------------------------------------
def euler_xyz(rx, ry, rz) -> np.ndarray:
    """Blender's Euler XYZ as a matrix: Rz @ Ry @ Rx (mathutils / Cycles euler_to_transform)."""
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


ROT = euler_xyz(0.3, -0.5, 1.2)


def sun_map(H=64, W=128, row=21, col=37, k=1e5) -> np.ndarray:
    """A smooth sky and one pixel 10^5 times brighter than the sky around it."""
    theta = (np.arange(H) + 0.5) / H * np.pi
    sky = (0.2 + 0.8 * np.clip(np.cos(theta), 0, None))[:, None, None] * np.array([0.6, 0.8, 1.0])
    img = np.broadcast_to(sky, (H, W, 3)).astype(np.float32).copy()
    img[row, col] *= np.float32(k)
    return img


@functools.lru_cache(maxsize=None)
def blender_hdri(name: str = "courtyard.exr") -> np.ndarray:
    bpy = pytest.importorskip("bpy")
    oiio = pytest.importorskip("OpenImageIO")
    path = os.path.join(bpy.utils.system_resource("DATAFILES", path="studiolights/world"), name)
    if not os.path.exists(path):
        pytest.skip(f"Blender HDRI {name} not found")
    img = oiio.ImageBuf(path).get_pixels(oiio.FLOAT)
    return np.ascontiguousarray(img[..., :3], dtype=np.float32)


def sphere_grid(n_z: int, n_phi: int):
    """Midpoints of an equal-area (z, phi) grid: directions and the solid angle of each."""
    z = 1.0 - (np.arange(n_z) + 0.5) / n_z * 2.0
    phi = (np.arange(n_phi) + 0.5) / n_phi * 2 * np.pi
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(1 - zz ** 2)
    d = np.stack([r * np.cos(pp), r * np.sin(pp), zz], -1).reshape(-1, 3)
    return d, 4 * np.pi / (n_z * n_phi)


def pixel_quadrature(env: Environment, sub: int = 4):
    """Directions and weights: sub x sub points per map pixel, uniform in phi and cos(theta)
    inside it (so every point carries an equal share of the pixel's solid angle)."""
    z_e, phi_e = env.pixel_edges()
    s = (np.arange(sub) + 0.5) / sub
    z = (z_e[:-1, None] + (z_e[1:] - z_e[:-1])[:, None] * s).reshape(-1)
    phi = (phi_e[:-1, None] + (phi_e[1:] - phi_e[:-1])[:, None] * s).reshape(-1)
    dz = np.repeat((z_e[:-1] - z_e[1:]) / sub, sub)
    w = dz[:, None] * np.full(len(phi), 2 * np.pi / len(phi))
    d = envmod.equirect_to_direction(phi[None, :], z[:, None])
    return d.reshape(-1, 3), w.reshape(-1)


def integrate_radiance(env: Environment, sub: int = 4, chunk: int = 1 << 20) -> np.ndarray:
    """Brute-force quadrature of the (bilinear) radiance over the sphere, in map space."""
    d, w = pixel_quadrature(env, sub)
    total = np.zeros(3)
    for a in range(0, len(w), chunk):
        m = d[a:a + chunk]
        world = env.to_world(m) if env.is_rotation_only else m
        total += (env.radiance(world).astype(np.float64) * w[a:a + chunk, None]).sum(0)
    return total


def exact_bins(sampler: EnvironmentSampler, n_theta: int = 32, n_phi: int = 64) -> SphericalBins:
    """Bins about +Z in the sampler's own (map or world) space whose integration breaks at the
    sampler's cells: its pdf is bilinear in (cos theta, phi) on each piece, which the midpoint
    rule integrates exactly, so one point a piece makes the expectations exact (a midpoint
    grid cannot resolve one-pixel features of a 1k map)."""
    return SphericalBins((0, 0, 1), n_theta, n_phi, sub=1, z_breaks=sampler.z_edges,
                         phi_breaks=np.pi - 2 * np.pi * sampler.u_edges)


def own_space(sampler: EnvironmentSampler):
    """sample(u) and pdf(dirs) of a sampler in its own space (map space, if it samples there)."""
    return (lambda u: sampler.to_own(sampler.sample(u)[0]),
            lambda m: sampler.pdf(sampler.to_world(m)))


def exact_chi2(sampler: EnvironmentSampler, n_theta: int = 32, n_phi: int = 64, **kw):
    """ChiSquareTest of a sampler in its own space, on exact bins."""
    if sampler.uniform:
        bins = SphericalBins((0, 0, 1), n_theta, n_phi)
        return ChiSquareTest(bins, lambda u: sampler.sample(u)[0], sampler.pdf, **kw)
    return ChiSquareTest(exact_bins(sampler, n_theta, n_phi), *own_space(sampler), **kw)


def env_of(image=None, color=(0, 0, 0), strength=1.0, rotation=None, scale=None, location=None):
    w = World(color=np.asarray(color, np.float32), image=image, strength=strength)
    if rotation is not None:
        w.rotation = rotation
    if scale is not None:
        w.mapping_scale = np.asarray(scale, np.float64)
    if location is not None:
        w.mapping_location = np.asarray(location, np.float64)
    return Environment(w)


# -- radiance: Cycles' conventions -----------------------------------------------------
def test_equirect_orientation_and_texel_centres():
    H, W = 8, 16
    img = np.random.default_rng(3).random((H, W, 3)).astype(np.float32)
    env = env_of(img, strength=2.0)
    # +X looks at the image centre column boundary (u = 0.5), +Y at u = 0.25, +Z at the top
    u, v = envmod.direction_to_equirect(np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]))
    assert np.allclose(u, [0.5, 0.25, 0.5]) and np.allclose(v, [0.5, 0.5, 1.0])
    # a texel centre returns exactly that texel (row 0 = top, column 0 = u in [0, 1/W])
    d = env.pixel_directions("map")
    assert np.allclose(env.radiance(d), 2.0 * img, rtol=1e-6, atol=0)
    # the pixel centre direction of row 0 / column 0 points up and toward phi ~ +pi
    assert d[0, 0, 2] > 0.9 and d[0, 0, 0] < 0 and d[0, 0, 1] > 0


def test_bilinear_wraps_seam_and_poles_like_cycles_repeat():
    H, W = 6, 12
    img = np.random.default_rng(4).random((H, W, 3)).astype(np.float32)
    env = env_of(img)
    # -X is u = 0 (or 1): halfway between the last and the first column
    row = 2
    theta = np.pi * (row + 0.5) / H
    d = np.array([-np.sin(theta), 0.0, np.cos(theta)])
    assert np.allclose(env.radiance(d), 0.5 * (img[row, 0] + img[row, -1]), rtol=1e-6)
    # +Z is v = 1 and u = 0.5: EXTENSION_REPEAT blends the top row with the bottom row
    mid = W // 2 - 1
    expect = 0.25 * (img[0, mid] + img[0, mid + 1] + img[-1, mid] + img[-1, mid + 1])
    assert np.allclose(env.radiance([0.0, 0.0, 1.0]), expect, rtol=1e-6)
    # -Z likewise (v = 0)
    assert np.allclose(env.radiance([0.0, 0.0, -1.0]), expect, rtol=1e-6)
    # bilinear halfway between two texel centres of a row
    phi = np.pi - 2 * np.pi * 4.0 / W      # u = 4 / W: between columns 3 and 4
    d = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    assert np.allclose(env.radiance(d), 0.5 * (img[row, 3] + img[row, 4]), rtol=1e-5)


@pytest.mark.parametrize("patches", [True, False])
def test_lookup_is_plain_bilinear_bit_for_bit(patches, monkeypatch):
    """The lookup (a patch table of each cell's 2 x 2 texels, or for maps over
    PATCH_TABLE_BYTES four gathers) is the plain REPEAT bilinear formula exactly, wrap at
    the seam and both poles included."""
    if not patches:
        monkeypatch.setattr(envmod, "PATCH_TABLE_BYTES", 0)
    for H, W in [(6, 12), (1, 5), (3, 1), (37, 80)]:
        rng = np.random.default_rng(H * W)
        img = (rng.random((H, W, 3)) * 10.0 ** rng.uniform(-3, 4, (H, W, 1))).astype(np.float32)
        env = env_of(img)
        # texel centres and edges, the seam (u = 0, 1), the poles (v = 0, 1), random points,
        # and (u, v) outside [0, 1] (periodic)
        edges = np.concatenate([np.arange(2 * W + 1) / (2 * W), [-1e-12, 1 + 1e-12]])
        u = np.concatenate([np.repeat(edges, 5), rng.random(4000), rng.uniform(-2, 3, 500)])
        v = np.concatenate([np.tile([0.0, 1e-9, 0.5 / H, 1 - 1e-9, 1.0], edges.size),
                            rng.random(4000), rng.uniform(-2, 3, 500)])
        x, y = u * W - 0.5, v * H - 0.5
        # the blend is float32, as the texels (the weights rounded to float32 first)
        tx = (x - np.floor(x)).astype(np.float32)[:, None]
        ty = (y - np.floor(y)).astype(np.float32)[:, None]
        ix, iy = np.mod(np.floor(x).astype(np.int64), W), np.mod(np.floor(y).astype(np.int64), H)
        r0, r1 = H - 1 - iy, H - 1 - np.mod(iy + 1, H)
        nix = np.mod(ix + 1, W)
        one = np.float32(1)
        want = ((one - ty) * ((one - tx) * img[r0, ix] + tx * img[r0, nix])
                + ty * ((one - tx) * img[r1, ix] + tx * img[r1, nix]))
        assert want.dtype == np.float32
        np.testing.assert_array_equal(env.lookup(u, v), want)
        np.testing.assert_array_equal(env.lookup(u.reshape(-1, 5), v.reshape(-1, 5)),
                                      want.reshape(-1, 5, 3))
        assert (env._patches is not None) == patches


def test_zero_vector_reads_uv_origin_like_cycles():
    img = np.random.default_rng(5).random((4, 8, 3)).astype(np.float32)
    env = env_of(img)
    # (u, v) = (0, 0): the four corners' texels (bottom-left/right, and wrapped top row)
    expect = 0.25 * (img[-1, 0] + img[-1, -1] + img[0, 0] + img[0, -1])
    assert np.allclose(env.radiance(np.zeros(3)), expect, rtol=1e-6)


def test_mapping_rotation_scale_location():
    img = np.random.default_rng(6).random((16, 32, 3)).astype(np.float32)
    base = env_of(img)
    d = np.random.default_rng(7).normal(size=(1000, 3))
    rot = env_of(img, rotation=ROT)
    # POINT mapping: lookup = R @ d
    assert np.allclose(rot.radiance(d), base.radiance(d @ ROT.T), rtol=1e-5, atol=1e-6)
    assert not np.allclose(rot.radiance(d), base.radiance(d @ ROT), rtol=1e-3)
    scale, loc = np.array([1.0, 2.0, 0.5]), np.array([0.3, -0.2, 0.1])
    full = env_of(img, rotation=ROT, scale=scale, location=loc)
    dn = d / np.linalg.norm(d, axis=1, keepdims=True)
    ref = base.radiance((dn * scale) @ ROT.T + loc)
    assert np.allclose(full.radiance(d), ref, rtol=1e-5, atol=1e-6)
    assert rot.is_rotation_only and not full.is_rotation_only
    # the inverse used by the sampler
    assert np.allclose(rot.to_world(rot.to_map(dn)), dn)


def test_constant_world_and_batch_shapes():
    env = env_of(None, color=(0.2, 0.5, 0.8), strength=2.0)
    d = np.random.default_rng(8).normal(size=(2, 3, 5, 3))
    L = env.radiance(d)
    assert L.shape == (2, 3, 5, 3) and L.dtype == np.float32
    assert np.allclose(L, [0.4, 1.0, 1.6])
    img_env = env_of(sun_map())
    assert img_env.radiance(d).shape == (2, 3, 5, 3)
    assert img_env.radiance(np.array([1.0, 0, 0])).shape == (3,)


@pytest.mark.parametrize("kind", ["image", "rotated", "location", "constant"])
def test_no_nan_for_any_finite_direction(kind):
    img = sun_map()
    env = {"image": env_of(img), "rotated": env_of(img, rotation=ROT),
           "location": env_of(img, scale=(1, 0, 2), location=(0.5, 0, 0)),
           "constant": env_of(None, color=(1, 1, 1))}[kind]
    rng = np.random.default_rng(9)
    d = np.concatenate([
        rng.normal(size=(1000, 3)) * 10.0 ** rng.integers(-300, 300, (1000, 1)),
        np.zeros((1, 3)), [[0, 0, 1], [0, 0, -1], [-1, 0, 0], [-1, -0.0, 0], [1e-320, 0, 0],
                           [1e308, 1e308, 1e308], [0, 0, 1e-310], [5e-324, -5e-324, 5e-324]]])
    L = env.radiance(d)
    assert np.isfinite(L).all() and (L >= 0).all()
    p = env.pdf(d)
    assert np.isfinite(p).all() and p[1000] == 0.0
    assert (np.delete(p, 1000) > 0).all()


# -- sampling ------------------------------------------------------------------------
def test_chi2_sun_map(tmp_path):
    env = env_of(sun_map(), strength=3.0)
    r = exact_chi2(env.sampler, n_samples=400_000, seed=11).check(P_MIN, out_dir=tmp_path)
    assert abs(r.pdf_integral - 1) < 1e-9, r


def test_chi2_blender_hdri(tmp_path):
    env = env_of(blender_hdri("courtyard.exr"), strength=2.0)
    r = exact_chi2(env.sampler, 48, 96, n_samples=400_000, seed=12).check(P_MIN, out_dir=tmp_path)
    assert abs(r.pdf_integral - 1) < 1e-9, r


def test_chi2_rotated_mapping(tmp_path):
    env = env_of(blender_hdri("sunset.exr"), rotation=ROT)
    exact_chi2(env.sampler, n_samples=400_000, seed=13).check(P_MIN, out_dir=tmp_path)


def test_chi2_rotated_mapping_plain_bins_in_world_space(tmp_path):
    # a smooth map: the bins' midpoint integration is accurate, bins about a tilted axis
    H, W = 32, 64
    theta = (np.arange(H) + 0.5) / H * np.pi
    phi = (np.arange(W) + 0.5) / W * 2 * np.pi
    img = (1.2 + np.cos(theta)[:, None] + 0.5 * np.sin(phi)[None, :])[..., None] * np.ones(3)
    env = env_of(img.astype(np.float32), rotation=ROT)
    ChiSquareTest(SphericalBins((1, 2, 3), 16, 32), lambda u: env.sample(u)[0], env.pdf,
                  n_samples=200_000, seed=14).check(P_MIN, out_dir=tmp_path)


def test_chi2_coarse_map_inside_its_cells(tmp_path):
    # 45 degree pixels: bins much finer than a pixel see how samples spread inside it
    img = np.random.default_rng(24).random((4, 8, 3)).astype(np.float32) + 0.05
    env = env_of(img)
    exact_chi2(env.sampler, 40, 80, n_samples=400_000, seed=25).check(P_MIN, out_dir=tmp_path)


def test_chi2_block_grid_for_large_maps(tmp_path):
    # the block-merged grid used above max_cells, exercised on a small map
    s = EnvironmentSampler(env_of(sun_map(64, 128)), max_cells=32 * 64)
    assert s.shape == (32, 64)
    exact_chi2(s, n_samples=200_000, seed=15).check(P_MIN, out_dir=tmp_path)


def test_chi2_location_mapping_world_grid(tmp_path):
    env = env_of(sun_map(k=1e3), scale=(1, 1, 2), location=(0.2, 0, 0))
    s = env.sampler
    assert not s.in_map_space and not s.uniform
    exact_chi2(s, n_samples=200_000, seed=16).check(P_MIN, out_dir=tmp_path)


@pytest.mark.parametrize("world", ["constant", "black_image", "black_constant", "zero_strength"])
def test_chi2_uniform_worlds(world, tmp_path):
    env = {"constant": env_of(None, color=(0.3, 0.2, 0.1)),
           "black_image": env_of(np.zeros((32, 64, 3), np.float32)),
           "black_constant": env_of(None),
           "zero_strength": env_of(sun_map(), strength=0.0)}[world]
    s = env.sampler
    assert s.uniform
    exact_chi2(s, n_samples=200_000, seed=17).check(P_MIN, out_dir=tmp_path)
    wi, pdf = s.sample(np.random.default_rng(0).random((1000, 2)))
    assert np.allclose(pdf, 1 / (4 * np.pi)) and np.allclose(s.pdf(wi), 1 / (4 * np.pi))


@pytest.mark.parametrize("case", ["sun", "hdri", "rotated", "location"])
def test_pdf_integrates_to_one_and_matches_samples(case):
    env = {"sun": lambda: env_of(sun_map()),
           "hdri": lambda: env_of(blender_hdri("courtyard.exr")),
           "rotated": lambda: env_of(blender_hdri("courtyard.exr"), rotation=ROT),
           "location": lambda: env_of(sun_map(k=1e3), location=(0.1, 0.2, 0.0))}[case]()
    s = env.sampler
    # exactly, piece by piece over the sampler's cells (in its own space)
    _, pdf_own = own_space(s)
    assert abs(exact_bins(s, 8, 16).integrate(pdf_own).sum() - 1.0) < 1e-9
    # independent of the cells: a fine midpoint grid in world space
    d, dw = sphere_grid(1024, 2048)
    assert abs(s.pdf(d).sum() * dw - 1.0) < 1e-2
    wi, pdf = s.sample(np.random.default_rng(18).random((200_000, 2)))
    assert np.allclose(np.linalg.norm(wi, axis=-1), 1.0, atol=1e-12)
    assert np.allclose(pdf, s.pdf(wi), rtol=1e-9, atol=0)
    assert (pdf > 0).all()


def test_radiance_positive_implies_pdf_positive_without_floor():
    # isolated bright texels on the seam, at the poles and in corners of a black map:
    # bilinear radiance leaks into neighbouring pixels (across u = 0/1 and, by Cycles'
    # REPEAT, across the poles), and the sampler must cover all of it even with no floor
    H, W = 16, 32
    img = np.zeros((H, W, 3), np.float32)
    for r, c in [(0, 0), (0, 17), (H - 1, W - 1), (7, 0), (9, W - 1), (H - 1, 5), (5, 12)]:
        img[r, c] = (1.0, 0.5, 0.25)
    env = env_of(img, rotation=ROT)
    s = EnvironmentSampler(env, floor=0.0)
    n = 600
    eps = [0.0, 1e-12, 1e-7, 1e-4]
    theta = np.concatenate([np.linspace(0, np.pi, n), eps, np.pi - np.array(eps)])
    phi = np.concatenate([np.linspace(-np.pi, np.pi, 2 * n), [np.pi, -np.pi],
                          np.pi - np.array(eps[1:]), -np.pi + np.array(eps[1:])])
    m = envmod.equirect_to_direction(phi[None, :], np.cos(theta)[:, None]).reshape(-1, 3)
    wi = env.to_world(m)                  # dense in map space, where the seam and poles are
    L = luminance(env.radiance(wi))
    p = s.pdf(wi)
    assert (L > 0).any() and (p == 0).any()       # the test means something
    assert not ((L > 0) & (p <= 0)).any()
    # and with the default floor, pdf > 0 everywhere
    assert (env.sampler.pdf(wi) > 0).all()


@pytest.mark.parametrize("case", ["random", "sun_sky", "rotated"])
def test_density_follows_the_bilinear_radiance_inside_texels(case):
    """Samples are drawn in proportion to the radiance the renderer reads, texel interiors
    included, so luminance(L) / pdf is nearly constant: an environment-sampled estimate
    of the world's luminance has almost no variance. A piecewise-constant table gave each
    texel one density while the bilinear radiance across it spans its neighbours' values
    (a relative spread of 60-70 % here; it tripled a diffuse ground's variance under a sun)."""
    rng = np.random.default_rng(31)
    img = {"random": lambda: rng.random((64, 128, 3)) * 10.0 ** rng.uniform(-2, 2, (64, 128, 1)),
           "sun_sky": lambda: sun_sky_image(256, 128, sun_ratio=1e5),
           "rotated": lambda: sun_map(k=1e4)}[case]().astype(np.float32)
    env = env_of(img, rotation=ROT if case == "rotated" else None)
    s = EnvironmentSampler(env, floor=0.0)
    wi, pdf = s.sample(rng.random((200_000, 2)))
    ratio = luminance(env.radiance(wi).astype(np.float64)) / pdf
    ratio /= ratio.mean()
    # the density is bilinear in cos(theta), the radiance in theta: they part only
    # slightly, and most near the poles
    assert ratio.std() < 0.03
    away = np.abs(s.to_own(wi)[:, 2]) < 0.9
    assert 0.93 < ratio[away].min() and ratio[away].max() < 1.07


def test_sampler_follows_rotated_sun():
    img = sun_map(k=1e5)
    env = env_of(img, rotation=ROT)
    wi, pdf = env.sample(np.random.default_rng(19).random((20_000, 2)))
    # the sun holds most of the power: most samples must land where the sun is in world space
    sun_world = env.to_world(env.pixel_directions("map")[21, 37])
    frac = (wi @ sun_world > np.cos(0.1)).mean()
    assert frac > 0.6


@pytest.mark.parametrize("case", ["hdri", "sun", "rotated_sun", "location_sun"])
def test_estimator_matches_quadrature(case):
    env = {"hdri": lambda: env_of(blender_hdri("forest.exr"), strength=2.0),
           "sun": lambda: env_of(sun_map(128, 256, row=40, col=100)),
           "rotated_sun": lambda: env_of(sun_map(128, 256, row=40, col=100), rotation=ROT),
           "location_sun": lambda: env_of(sun_map(k=1e3), location=(0.2, 0.1, 0.0))}[case]()
    if env.is_rotation_only:
        ref = integrate_radiance(env, sub=8 if case != "hdri" else 4)
    else:
        d, dw = sphere_grid(1024, 2048)
        ref = np.zeros(3)
        for a in range(0, len(d), 1 << 20):
            ref += env.radiance(d[a:a + (1 << 20)]).astype(np.float64).sum(0) * dw
    n = 1_000_000
    wi, pdf = env.sample(np.random.default_rng(20).random((n, 2)))
    f = env.radiance(wi).astype(np.float64) / pdf[:, None]
    mean, se = f.mean(0), f.std(0) / np.sqrt(n)
    assert (np.abs(mean - ref) < 4 * se + 1e-4 * ref).all(), (mean, ref, se)
    assert (np.abs(mean - ref) < 0.01 * ref).all(), (mean, ref)


def test_clean_world_keeps_radiance_and_sampling_finite():
    img = sun_map()
    img[3, 4] = np.nan
    img[10, 0, 1] = np.inf
    img[0, 5] = -np.inf
    img[20, 20] = -3.0
    img[30, 127, 2] = np.nan
    msgs = []
    w = clean_world(World(image=img, strength=1.5), msgs.append)
    assert msgs
    env = Environment(w)
    d, _ = sphere_grid(256, 512)
    L = env.radiance(d)
    assert np.isfinite(L).all() and (L >= 0).all()
    wi, pdf = env.sample(np.random.default_rng(21).random((100_000, 2)))
    assert np.isfinite(wi).all() and np.isfinite(pdf).all() and (pdf > 0).all()
    assert np.isfinite(env.pdf(d)).all()
    # a world that is all NaN becomes black and samples uniformly
    w2 = clean_world(World(image=np.full((8, 16, 3), np.nan, np.float32)), msgs.append)
    e2 = Environment(w2)
    assert e2.sampler.uniform and np.isfinite(e2.sample(np.random.random((10, 2)))[1]).all()


@pytest.mark.parametrize("how", [dict(factor=4), dict(factor=8), dict(target_width=300)])
def test_downsample_keeps_integral(how):
    env = env_of(blender_hdri("forest.exr"), strength=2.0)
    small = env.downsample(**how)
    assert small.width == {4: 256, 8: 128}.get(how.get("factor"), how.get("target_width"))
    assert small.height == small.width // 2
    # the piecewise-constant integral is kept exactly, the bilinear one within 1%
    assert np.allclose(small.integral(), env.integral(), rtol=1e-6)
    big_q, small_q = integrate_radiance(env, sub=2), integrate_radiance(small, sub=8)
    assert np.allclose(small_q, big_q, rtol=0.01), (small_q, big_q)


def test_downsample_is_area_weighted_block_mean():
    img = np.random.default_rng(22).random((16, 32, 3)).astype(np.float32)
    env = env_of(img)
    small = env.downsample(factor=4)
    omega = env.pixel_solid_angles()[:, 0]
    w = omega.reshape(4, 4)                                   # (bi, row)
    blocks = img.reshape(4, 4, 8, 4, 3).astype(np.float64)   # (bi, row, bj, col, c)
    expect = np.einsum("abcde,ab->ace", blocks, w) / (w.sum(axis=1)[:, None, None] * 4)
    assert np.allclose(small.image, expect, rtol=1e-5)


def test_pixel_helpers():
    env = env_of(sun_map(), rotation=ROT)
    om = env.pixel_solid_angles()
    assert om.shape == (64, 128) and abs(om.sum() - 4 * np.pi) < 1e-9
    dm, dw = env.pixel_directions("map"), env.pixel_directions("world")
    assert np.allclose(dw, dm @ ROT)          # world = R^T map
    assert np.allclose(env.to_map(dw.reshape(-1, 3)), dm.reshape(-1, 3))
    assert np.allclose(luminance(np.array([1.0, 1.0, 1.0])), 1.0)
    assert np.allclose(luminance(np.eye(3)), [0.2126, 0.7152, 0.0722])
    lum = env.luminance_image()
    assert lum.shape == (64, 128) and lum.dtype == np.float32


def test_large_map_sampler():
    # 8k x 4k: the sampling grid is merged to max_cells; must build, sample and stay exact
    H, W = 4096, 8192
    img = np.full((H, W, 3), 0.5, np.float32)
    img[1000, 6000] = 1e8
    env = env_of(img)
    s = env.sampler
    assert s.shape[0] * s.shape[1] <= 4096 * 2048
    wi, pdf = s.sample(np.random.default_rng(23).random((100_000, 2)))
    assert np.allclose(pdf, s.pdf(wi), rtol=1e-9)
    sun = envmod.equirect_to_direction(np.pi - 2 * np.pi * 6000.5 / W, np.cos(np.pi * 1000.5 / H))
    assert (wi @ sun > np.cos(0.01)).mean() > 0.3


def test_float32_rotation_from_blender_is_sampled_in_map_space():
    # mathutils hands over float32 matrices; their rounding must not push the sampler onto
    # its slow, blurrier world-space fallback
    import math
    c, s = math.cos(2.0944), math.sin(2.0944)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], np.float32).astype(np.float64)
    env = Environment(World(image=np.random.default_rng(0).random((16, 32, 3)).astype(np.float32),
                            rotation=rot))
    assert env.is_rotation_only and env.sampler.in_map_space
    q = env._matrix
    np.testing.assert_allclose(q.T @ q, np.eye(3), atol=1e-12)
