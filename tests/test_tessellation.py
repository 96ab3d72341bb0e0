"""Adaptive spherical-triangle tessellation: partition, point location, adaptivity, cache."""
import io

import numpy as np
import pytest

from tessera.core import spherical_triangle as st
from tessera.core.environment import Environment
from tessera.core.scene import World
from tessera.core.tessellation import MAX_REGIONS, Tessellation, build_tessellation

from support.chi2 import ChiSquareTest, DiscreteBins
from support.points import sphere_uniform
from support.scenes import sun_sky_image

SUN = np.array([0.3, -0.4, 0.85]) / np.linalg.norm([0.3, -0.4, 0.85])   # sun_sky_image's


def sun_env(width=64, height=32, **mapping) -> Environment:
    return Environment(World(image=sun_sky_image(width, height), **mapping))


def uniform_directions(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def rotation(axis, angle):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def closed_contains(tris, w, tol=1e-12):
    """(T, 3, 3) x (N, 3) -> (N, T): w in the closed triangle, rounding tolerated."""
    a, b, c = (tris[None, :, k] for k in range(3))
    w = w[:, None]
    return ((st.det3(a, b, w) >= -tol) & (st.det3(b, c, w) >= -tol)
            & (st.det3(c, a, w) >= -tol))


@pytest.fixture(scope="module")
def sun_tess():
    return build_tessellation(sun_env(128, 64), 500)


@pytest.mark.parametrize("m", [1, 2, 3, 5, 8, 9, 64, 1000, 4096])
def test_partition_invariants(m):
    tess = build_tessellation(sun_env(), m)
    T = max(m, 8)
    assert tess.regions == m
    assert tess.triangles.shape == (T, 3, 3) and tess.triangles.dtype == np.float64
    assert tess.solid_angles.shape == (T,) and tess.region.shape == (T,)
    assert tess.region.dtype == np.int64
    np.testing.assert_array_equal(np.unique(tess.region), np.arange(m))
    if m >= 8:
        np.testing.assert_array_equal(tess.region, np.arange(T))
    a, b, c = tess.triangles[:, 0], tess.triangles[:, 1], tess.triangles[:, 2]
    assert (st.det3(a, b, c) > 0).all()
    np.testing.assert_allclose(np.linalg.norm(tess.triangles, axis=-1), 1.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tess.solid_angles, st.solid_angle(a, b, c), rtol=1e-14)
    assert abs(tess.solid_angles.sum() - 4 * np.pi) <= 1e-12 * 4 * np.pi
    assert tess.region_solid_angles.shape == (m,)
    np.testing.assert_allclose(tess.region_solid_angles,
                               np.bincount(tess.region, tess.solid_angles, minlength=m),
                               rtol=1e-14)
    # shared vertices: unique, and they rebuild the triangles exactly
    assert len(np.unique(tess.vertices, axis=0)) == len(tess.vertices)
    assert tess.tri_vertices.dtype == np.int64
    np.testing.assert_array_equal(tess.vertices[tess.tri_vertices], tess.triangles)
    assert tess.depth >= (0 if m <= 8 else int(np.ceil(np.log2(m / 8))))


@pytest.mark.parametrize("m", [5, 500])
def test_locate_matches_brute_force(m, sun_tess):
    tess = sun_tess if m == 500 else build_tessellation(sun_env(128, 64), m)
    dirs = uniform_directions(20000, seed=3)
    found = tess.locate(dirs)
    assert found.shape == (20000,) and found.dtype == np.int64
    a, b, c = (tess.triangles[None, :, k] for k in range(3))
    for s in range(0, len(dirs), 2000):
        inside = st.contains(a, b, c, dirs[s:s + 2000, None])
        # a partition: every random direction lies in exactly one triangle, locate's
        assert (inside.sum(axis=1) == 1).all()
        np.testing.assert_array_equal(np.argmax(inside, axis=1), found[s:s + 2000])
    # vectorised over any leading shape
    np.testing.assert_array_equal(tess.locate(dirs.reshape(100, 200, 3)),
                                  found.reshape(100, 200))


def test_locate_on_vertices_and_edges(sun_tess):
    tess = sun_tess
    tris = tess.triangles
    edges = np.concatenate([tris[:, 0] + tris[:, 1], tris[:, 1] + tris[:, 2],
                            tris[:, 2] + tris[:, 0]])
    edges /= np.linalg.norm(edges, axis=1, keepdims=True)
    axis_planes = np.array([[0.0, 0.0, 1.0], [-0.0, 0.0, -1.0], [1.0, -0.0, -0.0],
                            [0.6, 0.8, 0.0], [0.6, -0.0, -0.8], [-0.0, -0.6, 0.8]])
    dirs = np.concatenate([tess.vertices, edges, axis_planes])
    found = tess.locate(dirs)
    assert ((found >= 0) & (found < len(tris))).all()
    hits = closed_contains(tris[found], dirs)        # (N, N): take the diagonal
    assert np.diagonal(hits).all()
    # ties do not depend on the vector's length (powers of two scale every test exactly)
    np.testing.assert_array_equal(tess.locate(0.25 * dirs), found)
    np.testing.assert_array_equal(tess.locate(1024.0 * dirs), found)


@pytest.mark.parametrize("image", ["sun", "constant"])
def test_locate_frequencies_match_solid_angles(image, tmp_path):
    if image == "sun":
        tess = build_tessellation(sun_env(), 64)
    else:
        tess = build_tessellation(Environment(World(color=np.ones(3))), 64)
    share = tess.solid_angles / (4 * np.pi)
    test = ChiSquareTest(DiscreteBins(share, locate=tess.locate), sphere_uniform,
                         n_samples=400_000, seed=11).run()
    # per-triangle binomial bound, then the chi-square
    counts, expected = test.observed, test.expected
    sd = np.sqrt(expected * (1 - share))
    assert (np.abs(counts - expected) <= 5 * sd + 3).all()
    test.check(1e-4, out_dir=tmp_path)


def test_sun_ends_in_small_triangles(sun_tess):
    sa = sun_tess.solid_angles
    sun_area = sa[sun_tess.locate(SUN)]
    assert sun_area < np.median(sa) / 15
    # down to about one pixel of the 128 x 64 map, not below a quarter of one
    pixel = 4 * np.pi / (128 * 64)
    assert 0.25 * pixel < sun_area < 4 * pixel
    # the opposite direction sees flat sky: a triangle of the common size
    assert sa[sun_tess.locate(-SUN)] > 0.5 * np.median(sa)


@pytest.mark.parametrize("world", [World(image=np.full((32, 64, 3), 0.7, np.float32)),
                                   World(color=np.array([0.2, 0.3, 0.4]))],
                         ids=["flat_image", "constant_world"])
@pytest.mark.parametrize("m", [9, 100, 1000])
def test_flat_sky_gives_near_equal_areas(world, m):
    sa = build_tessellation(Environment(world), m).solid_angles
    assert sa.max() / sa.min() < 4
    assert sa.max() < 3 * 4 * np.pi / m


def test_small_counts_group_octants_toward_the_sun():
    env = sun_env(128, 64)
    # the sun is in the z > 0 hemisphere, x > 0 quarter, y < 0 octant
    quarter = build_tessellation(env, 3)
    assert quarter.region_solid_angles[quarter.region[quarter.locate(SUN)]] == \
        pytest.approx(np.pi, rel=1e-12)
    assert sorted(np.round(quarter.region_solid_angles / np.pi, 12)) == [1, 1, 2]
    octant = build_tessellation(env, 4)
    assert octant.region_solid_angles[octant.region[octant.locate(SUN)]] == \
        pytest.approx(np.pi / 2, rel=1e-12)
    # a constant world splits the largest group first, lowest face index on ties
    flat = build_tessellation(Environment(World(color=np.ones(3))), 6)
    np.testing.assert_allclose(flat.region_solid_angles / np.pi, [0.5, 0.5, 0.5, 0.5, 1, 1],
                               rtol=1e-12)
    np.testing.assert_array_equal(flat.region, [0, 1, 2, 3, 4, 4, 5, 5])


def test_follows_the_mapping():
    r = rotation((1.0, 2.0, -0.5), 2.0)
    rotated = sun_env(128, 64, rotation=r)
    assert rotated.is_rotation_only
    tess = build_tessellation(rotated, 64)
    world_sun = rotated.to_world(SUN)
    assert tess.solid_angles[tess.locate(world_sun)] < np.median(tess.solid_angles) / 20
    assert tess.solid_angles[tess.locate(SUN)] > np.median(tess.solid_angles) / 4
    # non-uniform scale: p = v * (1, 1, 2), so world direction v looks up normalize(p)
    scaled = sun_env(128, 64, mapping_scale=np.array([1.0, 1.0, 2.0]))
    assert not scaled.is_rotation_only
    tess = build_tessellation(scaled, 64, max_pixels=1 << 14)
    world_sun = SUN * [1.0, 1.0, 0.5]
    world_sun /= np.linalg.norm(world_sun)
    np.testing.assert_allclose(scaled.to_map(world_sun), SUN, atol=1e-12)
    assert tess.solid_angles[tess.locate(world_sun)] < np.median(tess.solid_angles) / 10


def test_max_pixels_downsamples_first():
    env = sun_env(256, 128)
    capped = build_tessellation(env, 200, max_pixels=64 * 32)
    direct = build_tessellation(env.downsample(target_width=64), 200)
    for key, value in capped.to_arrays().items():
        np.testing.assert_array_equal(value, direct.to_arrays()[key], err_msg=key)
    full = build_tessellation(env, 200)
    assert full.solid_angles[full.locate(SUN)] < capped.solid_angles[capped.locate(SUN)]


def test_deterministic():
    first = build_tessellation(sun_env(), 300).to_arrays()
    second = build_tessellation(sun_env(), 300).to_arrays()
    assert first.keys() == second.keys()
    for key in first:
        np.testing.assert_array_equal(first[key], second[key], err_msg=key)


@pytest.mark.parametrize("m", [3, 300])
def test_round_trip_through_plain_arrays(m):
    tess = build_tessellation(sun_env(), m)
    arrays = tess.to_arrays()
    for key, value in arrays.items():
        assert isinstance(value, np.ndarray) and value.dtype.kind in "fiu", key
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as loaded:
        back = Tessellation.from_arrays(loaded)
    for name in ("triangles", "solid_angles", "region", "region_solid_angles", "vertices",
                 "tri_vertices"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tess, name), err_msg=name)
    assert (back.regions, back.depth) == (tess.regions, tess.depth)
    dirs = uniform_directions(5000, seed=5)
    np.testing.assert_array_equal(back.locate(dirs), tess.locate(dirs))
    broken = dict(arrays, region=arrays["region"][:-1])
    with pytest.raises(ValueError):
        Tessellation.from_arrays(broken)


@pytest.mark.parametrize("m", [0, -3, MAX_REGIONS + 1])
def test_region_count_out_of_range(m):
    with pytest.raises(ValueError, match=str(MAX_REGIONS)):
        build_tessellation(sun_env(), m)


def test_more_regions_than_pixels():
    tess = build_tessellation(sun_env(8, 4), 512)
    assert len(tess.triangles) == 512
    np.testing.assert_array_equal(tess.region, np.arange(512))
    assert abs(tess.solid_angles.sum() - 4 * np.pi) <= 1e-12 * 4 * np.pi
    assert tess.solid_angles.max() / tess.solid_angles.min() < 8
