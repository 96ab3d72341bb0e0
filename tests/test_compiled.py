"""The compiled kernels (core/jit.py) against their NumPy twins, which stay the reference
and the fallback: the same numbers, to rounding, on inputs that reach every branch
(mixed materials, mirrors, normal maps, rotated and offset world mappings, degenerate
and extreme vectors). Without numba the kernels run as plain Python, slower and the same.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from tessera.core import brdf, jit, sobol
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED

from test_environment import ROT, env_of, sun_map


@pytest.fixture
def both(monkeypatch):
    """Call f with the kernels on, then off: (compiled result, NumPy result)."""
    def run(f):
        monkeypatch.setattr(jit, "enabled", True)
        on = f()
        monkeypatch.setattr(jit, "enabled", False)
        off = f()
        monkeypatch.setattr(jit, "enabled", True)
        return on, off
    return run


# -- Sobol' pattern: bit for bit ---------------------------------------------------------
@pytest.mark.parametrize("first_dim,count", [(0, 2), (1, 6), (4, 8), (3, 13)])
def test_sobol_pattern_is_bit_identical(both, first_dim, count):
    rng = np.random.default_rng(first_dim * 31 + count)
    keys = sobol.pixel_keys(7, rng.integers(0, 10 ** 6, 2000))
    for shape in [(2000,), (2000, 3)]:
        index = rng.integers(0, 2 ** 32, shape, dtype=np.uint64)
        on, off = both(lambda: sobol.pattern(keys, index, first_dim, count))
        assert on.shape == off.shape == shape + (count,)
        assert np.array_equal(on, off)


# -- BSDF --------------------------------------------------------------------------------
def _views(n: int, seed: int, bent: bool):
    rng = np.random.default_rng(seed)
    kind = rng.choice([DIFFUSE, GLOSSY, PRINCIPLED], n)
    rough = rng.random(n) * rng.choice([0.0, 1.0, 1.0, 1.0], n)    # a quarter mirrors
    rough[:20] = [0.0, 1e-3, 3.7e-3, 3.8e-3, 1.0] * 4              # about the singular threshold
    params = brdf.SurfaceParams(kind=kind, base_color=rng.random((n, 3)) * 1.2, roughness=rough,
                                metallic=rng.random(n) * rng.choice([0.0, 1.0], n),
                                ior=1.0 + rng.random(n) * rng.choice([0.0, 1.0, 1.0], n)).expand()
    ns = rng.normal(size=(n, 1, 3))
    ns /= np.linalg.norm(ns, axis=-1, keepdims=True)
    wo = rng.normal(size=(n, 1, 3))
    wo[:n // 2] = np.where((wo[:n // 2] * ns[:n // 2]).sum(-1, keepdims=True) < 0,
                           -wo[:n // 2], wo[:n // 2])         # half the views may be below n
    unbent = ns + 0.4 * rng.normal(size=(n, 1, 3)) if bent else None
    return params, ns, wo, unbent, rng


@pytest.mark.parametrize("bent", [False, True])
def test_bsdf_eval_pdf_matches_numpy(both, bent):
    params, ns, wo, unbent, rng = _views(3000, 1, bent)
    wi = rng.normal(size=(3000, 4, 3))
    wi[0, 0] = 0.0
    wi[1, 0] = [1e-320, 0.0, 0.0]
    wi[2, 0] = [1e300, 1e300, -1e300]
    wi[3, 0] = [np.nan, 0.0, 1.0]
    (f1, p1), (f0, p0) = both(lambda: brdf.eval_pdf_prepared(brdf.prepare(params, ns, wo, unbent), wi))
    assert np.isfinite(f1).all() and np.isfinite(p1).all()
    assert (p0 > 0).sum() > 3000 and (f0 > 0).sum() > 3000      # the lobes are exercised
    np.testing.assert_allclose(f1, f0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(p1, p0, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("bent", [False, True])
def test_bsdf_sample_matches_numpy(both, bent):
    params, ns, wo, unbent, rng = _views(3000, 2, bent)
    u = rng.random((3000, 3, 3))
    s1, s0 = both(lambda: brdf.sample_prepared(brdf.prepare(params, ns, wo, unbent), u))
    assert np.array_equal(s1.valid, s0.valid) and np.array_equal(s1.delta, s0.delta)
    assert s0.delta.sum() > 100 and s0.valid.sum() > 4000
    np.testing.assert_allclose(s1.wi, s0.wi, atol=1e-12)
    # near-mirror GGX densities reach 1e9, where the last bits of the half vector matter
    np.testing.assert_allclose(s1.pdf, s0.pdf, rtol=1e-5, atol=1e-12)
    np.testing.assert_allclose(s1.weight, s0.weight, rtol=1e-9, atol=1e-12)


def test_bsdf_other_shapes_use_numpy(both):
    """Views that are not one per point (broadcast scalars, no sample axis) give the same
    answer on either path: the compiled one is only taken where it applies."""
    p = brdf.SurfaceParams(kind=np.int64(PRINCIPLED), base_color=np.array([0.8, 0.5, 0.2]),
                           roughness=np.float64(0.3), metallic=np.float64(0.5), ior=np.float64(1.45))
    n = np.array([0.0, 0.0, 1.0])
    wo = np.array([0.3, 0.0, 1.0])
    wi = np.random.default_rng(3).normal(size=(50, 3)) + [0, 0, 1]
    on, off = both(lambda: brdf.bsdf_eval_pdf(p, n, wo, wi))
    np.testing.assert_allclose(on[0], off[0], rtol=1e-12)


# -- environment ---------------------------------------------------------------------------
ENVIRONMENTS = {
    "identity": lambda img: env_of(img, strength=2.0),
    "rotated": lambda img: env_of(img, rotation=ROT),
    "location": lambda img: env_of(img, scale=(1, 0.5, 2), location=(0.5, 0, 0.2)),
}


def _directions(seed: int, n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    d[:8] = [[0, 0, 0], [0, 0, 1], [0, 0, -1], [-1, -0.0, 0], [1e-320, 0, 0],
             [1e308, 1e308, 1e308], [5e-324, -5e-324, 5e-324], [np.inf, 0, 0]]
    return d


@pytest.mark.parametrize("mapping", sorted(ENVIRONMENTS))
def test_environment_radiance_matches_numpy(both, mapping):
    env = ENVIRONMENTS[mapping](sun_map())
    d = _directions(4)
    on, off = both(lambda: env.radiance(d.reshape(-1, 2, 3)))
    assert on.dtype == np.float32 and on.shape == (2000, 2, 3)
    np.testing.assert_allclose(on, off, rtol=1e-6, atol=0)


@pytest.mark.parametrize("mapping", sorted(ENVIRONMENTS))
def test_environment_sampler_matches_numpy(both, mapping):
    env = ENVIRONMENTS[mapping](sun_map())
    sampler = env.sampler
    u = np.random.default_rng(5).random((4000, 2))
    u[:4] = [[0, 0], [1, 1], [np.nan, 0.5], [0.5, 1 - 1e-17]]
    (wi1, pdf1), (wi0, pdf0) = both(lambda: sampler.sample(u))
    np.testing.assert_allclose(wi1, wi0, atol=1e-12)
    np.testing.assert_allclose(pdf1, pdf0, rtol=1e-12)
    d = np.concatenate([_directions(6), wi0])
    on, off = both(lambda: sampler.pdf(d))
    np.testing.assert_allclose(on, off, rtol=1e-12)
    # zero and infinite vectors have no direction (density 0); every other one has some
    assert on[0] == on[7] == 0.0 and (np.delete(on, [0, 7]) > 0).all() and np.isfinite(on).all()
    # the density of the sampler's own draws is the one its pdf gives back
    np.testing.assert_allclose(sampler.pdf(wi1), pdf1, rtol=1e-6)


@pytest.mark.parametrize("mapping", sorted(ENVIRONMENTS))
def test_environment_radiance_and_pdf_in_one_pass_match_numpy(both, mapping):
    """Another technique's directions take the radiance and the environment's density
    from one compiled pass: the same as radiance() and pdf() apart, on the sampler's own
    draws, on cell edges and on degenerate vectors (a location in the mapping takes the
    two calls)."""
    env = ENVIRONMENTS[mapping](sun_map())
    sampler = env.sampler
    draws, _ = sampler.sample(np.random.default_rng(8).random((2000, 2)))
    d = np.concatenate([_directions(9), draws]).reshape(-1, 2, 3)
    (rad1, pdf1), (rad0, pdf0) = both(lambda: env.radiance_and_pdf(d, sampler))
    assert rad1.dtype == np.float32 and rad1.shape == d.shape and pdf1.shape == d.shape[:2]
    np.testing.assert_allclose(rad1, rad0, rtol=1e-6, atol=0)
    np.testing.assert_allclose(pdf1, pdf0, rtol=1e-9, atol=0)
    assert pdf1.reshape(-1)[0] == 0.0 and (pdf1.reshape(-1)[8:] > 0).all()
    # another sampler's density is that sampler's own
    other = ENVIRONMENTS["identity"](sun_map() * 0 + 1).sampler
    _, pdf = env.radiance_and_pdf(d, other)
    np.testing.assert_array_equal(pdf, other.pdf(d))


@pytest.mark.parametrize("mapping", sorted(ENVIRONMENTS))
def test_environment_draws_with_their_radiance_match_numpy(both, mapping):
    """Environment sampling's draws with the radiance along them, from the draws' own map
    coordinates: the draws of sample() and the lookups of radiance()."""
    env = ENVIRONMENTS[mapping](sun_map())
    u = np.random.default_rng(12).random((3000, 2))
    u[:4] = [[0, 0], [1, 1], [np.nan, 0.5], [0.5, 1 - 1e-17]]
    u = u.reshape(-1, 3, 2)
    (wi1, pdf1, rad1), (wi0, pdf0, rad0) = both(lambda: env.sample_and_radiance(env.sampler, u))
    assert wi1.shape == (1000, 3, 3) and pdf1.shape == (1000, 3) and rad1.dtype == np.float32
    np.testing.assert_allclose(wi1, wi0, atol=1e-12)
    np.testing.assert_allclose(pdf1, pdf0, rtol=1e-12)
    np.testing.assert_allclose(rad1, rad0, rtol=2e-6, atol=1e-30)
    assert rad1.max() > 1000 * rad1.min()           # the draws found the sun and the sky


@pytest.mark.parametrize("floor", [1e-3, 0.0])
def test_environment_sampler_cut_points_change_no_draw(floor):
    # the sampler's searches start from cut-point tables: every draw is the one the
    # whole-row searches give, bit for bit, on a map with a sun, black stripes (runs of
    # equal sums) and numbers on and beside the tables' bin edges
    from tessera.core import environment_compiled
    from tessera.core.environment_sampler import EnvironmentSampler, _first_above
    image = sun_map(48, 96, row=10, col=70, k=1e6)
    image[:, 20:45] = 0.0
    image[30:34] = 0.0
    sampler = EnvironmentSampler(env_of(image), floor=floor)
    edges = np.arange(sampler.column_guide.shape[1]) / (sampler.column_guide.shape[1] - 1)
    rows = np.arange(sampler.row_guide.size) / (sampler.row_guide.size - 1)
    u = np.random.default_rng(3).random((6000, 2))
    u[:edges.size, 0] = edges
    u[edges.size:2 * edges.size, 0] = np.nextafter(edges, -1).clip(0)
    u[:rows.size, 1] = rows
    u[rows.size:2 * rows.size, 1] = np.nextafter(rows, 2).clip(0, 1)

    def draw(row_guide, column_guide):
        wi, pdf = np.empty((u.shape[0], 3)), np.empty(u.shape[0])
        environment_compiled.sample_kernel(
            u, sampler.nodes, sampler.prefix, sampler.row_cdf, row_guide, column_guide,
            sampler.z_edges, sampler.norm, sampler._rotation, False, wi, pdf,
            np.zeros((1, 1, 3), np.float32), np.float32(1), np.empty((0, 3), np.float32))
        return wi, pdf
    guided = draw(sampler.row_guide, sampler.column_guide)
    whole = draw(_first_above(sampler.row_cdf[None], 1)[0], _first_above(sampler.prefix, 1))
    assert np.array_equal(guided[0], whole[0]) and np.array_equal(guided[1], whole[1])


@pytest.mark.parametrize("width, max_cells", [(64, 4096 * 2048), (96, 24 * 12), (50, 4096 * 2048)])
def test_environment_pdf_matches_numpy_on_and_beside_its_cell_edges(both, width, max_cells):
    # the kernel finds a direction's cell from its angles: on every cell edge, and a hair
    # either side, it gives what NumPy gives (grids of even rows, of block-merged rows,
    # and of a height that does not halve evenly). The density is continuous across the
    # edges, so a last-bit difference of arccos or atan2 (NumPy may use SIMD ones) that
    # moves a direction into the neighbouring cell changes it only in the last bits too
    from tessera.core.environment_sampler import EnvironmentSampler
    env = env_of(sun_map(width // 2, width, row=width // 6, col=width // 3))
    sampler = EnvironmentSampler(env, max_cells=max_cells)
    z = np.concatenate([sampler.z_edges, np.nextafter(sampler.z_edges, 2),
                        np.nextafter(sampler.z_edges, -2)])
    u = np.concatenate([sampler.u_edges, np.nextafter(sampler.u_edges, 2),
                        np.nextafter(sampler.u_edges, -2)]) % 1.0
    zz, uu = (a.reshape(-1) for a in np.meshgrid(np.clip(z, -1, 1), u))
    phi = np.pi - 2 * np.pi * uu
    s = np.sqrt(np.maximum(0.0, 1 - zz * zz))
    d = np.stack([s * np.cos(phi), s * np.sin(phi), zz], axis=-1)
    on, off = both(lambda: sampler.pdf(d))
    np.testing.assert_allclose(on, off, rtol=1e-9, atol=0)


# -- the switch ----------------------------------------------------------------------------
def test_tessera_jit_0_turns_the_kernels_off():
    code = "from tessera.core import jit; print(jit.enabled, jit.UNAVAILABLE)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env=dict(os.environ, TESSERA_JIT="0")).stdout
    assert out.startswith("False") and "TESSERA_JIT" in out


def test_a_render_never_waits_for_the_compiler(tmp_path):
    """On a machine without cached kernels, the first render shades with NumPy at once,
    and once it is done a background process compiles them; once its marker is written,
    the next process shades with the kernels, loaded from the cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    env.pop("TESSERA_JIT", None)
    code = ("import time; t = time.perf_counter(); from tessera.core import jit; "
            "on = jit.prepare_render(); print(on, round(time.perf_counter() - t, 2)); "
            "print(jit.marker_path()); jit.after_render()")
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           check=True, env=env).stdout.split()
    assert first[0] == "False" and float(first[1]) < 5.0     # no compiling in the caller
    marker = first[2]
    assert os.path.dirname(marker) == str(tmp_path / "numba")
    deadline = time.monotonic() + 240
    while not os.path.exists(marker) and time.monotonic() < deadline:
        time.sleep(0.5)
    assert os.path.exists(marker), "the background compile wrote no marker"
    assert not os.path.exists(marker + ".lock")
    second = subprocess.run([sys.executable, "-c", code + "; from tessera.core import brdf, jit_warmup; "
                             "t = time.perf_counter(); jit_warmup.compile_all(); "
                             "print(round(time.perf_counter() - t, 2))"],
                            capture_output=True, text=True, check=True, env=env).stdout.split()
    assert second[0] == "True"
    assert float(second[3]) < 3.0       # every kernel read back, none compiled again


# -- region tables -------------------------------------------------------------------------
class _Shadows:
    """A visibility cache's factors: fixed random ones per point and triangle."""
    def __init__(self, T):
        self.T = T

    def factors(self, position, ng):
        rng = np.random.default_rng(len(position))
        return (0.05 + 0.95 * rng.random((len(position), self.T))).astype(np.float32)


@pytest.mark.parametrize("split", [True, False], ids=["split", "whole"])
@pytest.mark.parametrize("shadows", [False, True], ids=["open", "shadowed"])
def test_region_table_matches_numpy(both, split, shadows):
    from test_region_sampler import mixed_plan, mixed_points
    from tessera.core.region_sampler import RegionTechnique
    plan = mixed_plan()
    visibility = _Shadows(plan.tessellation.triangles.shape[0]) if shadows else None
    tech = RegionTechnique(plan, horizon_split=split, visibility=visibility)
    points = mixed_points(count=300, seed=11)
    (cdf1, active1), (cdf0, active0) = both(lambda: tech._table(points))
    assert np.array_equal(active1, active0) and active0.sum() > 100
    assert (np.diff(cdf1, axis=1) >= 0).all() and (cdf1[:, -1] == 1.0).all()
    # the sums' order differs (pairwise in NumPy): the same table to float32 rounding
    np.testing.assert_allclose(cdf1, cdf0, rtol=2e-6, atol=1e-9)
    p1, p0 = np.diff(cdf1, axis=1), np.diff(cdf0, axis=1)
    big = p0 > 1e-4
    np.testing.assert_allclose(p1[big], p0[big], rtol=1e-3)


def test_tessellation_locate_matches_numpy(both):
    from test_region_sampler import mixed_plan
    tess = mixed_plan().tessellation
    d = np.concatenate([_directions(8, 20000), tess.triangles.mean(axis=1),
                        tess.vertices, [[np.nan, 1.0, 0.0], [-0.0, -0.0, -0.0]]])
    on, off = both(lambda: tess.locate(d.reshape(2, -1, 3) if len(d) % 2 == 0 else d))
    assert np.array_equal(on, off)
    # a triangle's centroid lies in that triangle
    centroid = tess.locate(tess.triangles.mean(axis=1))
    assert np.array_equal(centroid, np.arange(tess.triangles.shape[0]))


@pytest.mark.parametrize("split", [True, False], ids=["split", "whole"])
def test_region_sample_and_pdf_match_numpy(both, split):
    from test_region_sampler import mixed_plan, mixed_points
    from tessera.core.region_sampler import RegionTechnique
    tech = RegionTechnique(mixed_plan(), horizon_split=split)
    points = mixed_points(count=400, seed=12)
    rng = np.random.default_rng(13)
    u = rng.random((400, 3, 2))
    directions = rng.normal(size=(400, 3, 3))
    directions[0, 0] = 0.0
    directions[1, 0] = [np.inf, 0.0, 0.0]

    def run():
        tech.prepare(points)
        s = tech.sample(points, u)
        return s.wi, s.pdf, tech.pdf(points, s.wi), tech.pdf(points, directions)
    (wi1, p1, back1, d1), (wi0, p0, back0, d0) = both(run)
    assert (p0 > 0).sum() > 600 and (d0 > 0).sum() > 500
    np.testing.assert_allclose(wi1, wi0, atol=1e-12)
    np.testing.assert_allclose(p1, p0, rtol=1e-9)
    np.testing.assert_allclose(back1, back0, rtol=1e-9)
    np.testing.assert_allclose(d1, d0, rtol=1e-9)
    # the density of the draws is the density pdf() gives them back
    np.testing.assert_allclose(back1[p1 > 0], p1[p1 > 0], rtol=1e-6)


@pytest.mark.parametrize("bent", [False, True])
def test_bsdf_lobes_match_numpy(both, bent):
    params, ns, wo, unbent, _ = _views(3000, 3, bent)
    params.roughness[:4, 0] = [np.nan, np.inf, -1.0, 2.0]
    params.base_color[4:8, 0] = [[np.nan, 1, 1], [np.inf, 0, 0], [-1, 2, 0.5], [0, 0, 0]]
    params.ior[8:12, 0] = [np.nan, 0.5, 1.0, np.inf]
    params.metallic[12:14, 0] = [np.nan, 1e-6]
    ns[14] = 0.0
    wo[15] = 0.0
    on, off = both(lambda: brdf.prepare(params, ns, wo, unbent))
    for field in ("n", "v", "cos_v", "alpha2", "singular", "diffuse", "f_const", "w_diel", "ior",
                  "w_metal", "f0_metal", "spec_albedo", "diffuse_on", "spec_on", "p_diffuse",
                  "p_spec"):
        a, b = np.broadcast_arrays(getattr(on, field), getattr(off, field))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15, err_msg=field)
    assert off.singular.sum() > 300 and off.spec_on.sum() > 1000 and (off.w_diel > 0).sum() > 300
    # and what is evaluated from them
    wi = np.random.default_rng(4).normal(size=(3000, 2, 3))
    f1, p1 = brdf.eval_pdf_prepared(on, wi)
    f0, p0 = brdf.eval_pdf_prepared(off, wi)
    np.testing.assert_allclose(f1, f0, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(p1, p0, rtol=1e-9, atol=1e-12)


def test_cli_compiles_the_kernels():
    from tessera.addon import cli
    from tessera.core import jit
    assert cli.main(["compile-kernels"]) == 0
    assert jit.compiled()


def test_an_unwritable_kernel_cache_is_reported_and_numpy_renders(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(blocker / "numba"))
    env.pop("TESSERA_JIT", None)
    code = ("from tessera.core import jit; print(jit.prepare_render()); jit.after_render(); "
            "print(jit.status())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env=env).stdout.splitlines()
    assert out[0] == "False"
    assert "not writable" in out[1] and "NUMBA_CACHE_DIR" in out[1] and "NumPy" in out[1]


# -- convolution maps ----------------------------------------------------------------------
@pytest.mark.parametrize("world", ["sun", "sun rotated and offset", "constant"])
def test_convolution_maps_match_numpy(both, world):
    """The compiled cell moments and lobe sums against the NumPy build, on triangles from
    an octant down to slivers small enough for the chord fill-in, for diffuse and glossy
    lobes: with a sun (which sends triangles back to full resolution), a rotated and offset
    mapping, and a constant world."""
    from test_convolution_maps import octahedron, small_triangle, solid_angles, unit
    from tessera.core import convolution_maps as cm
    from tessera.core.environment import Environment
    from tessera.core.scene import World
    rng = np.random.default_rng(11)
    tris = np.concatenate([octahedron(0)[:3], octahedron(3)[::5],
                           np.stack([small_triangle(unit(rng.normal(size=3)), r)
                                     for r in (1e-2, 1e-4, 1e-6)])])
    if world == "constant":
        env = Environment(World(color=np.array([0.3, 0.5, 0.7], np.float32)))
    else:
        rotated = world != "sun"
        env = Environment(World(image=sun_map(64, 128), strength=2.0,
                                rotation=ROT if rotated else np.eye(3),
                                mapping_location=np.array([0.1, -0.2, 0.05] if rotated else [0.0] * 3)))
    omega = solid_angles(tris)
    for lobe in (cm.LobeSpec("diffuse"), cm.LobeSpec("glossy", 0.08), cm.LobeSpec("glossy", 0.6)):
        on, off = both(lambda: cm.build_convolution_map(lobe, tris, omega, env, 16))
        scale = np.abs(off.values).max(axis=(0, 1))
        assert scale.min() > 0
        np.testing.assert_allclose(on.values, off.values, rtol=1e-4, atol=1e-6 * scale.max())
        np.testing.assert_allclose(on.pole_values, off.pole_values, rtol=1e-4,
                                   atol=1e-6 * scale.max())


def test_visibility_prepass_rays_match_numpy(both):
    """The compiled hemisphere rays against _directions and texel_index: the same texels
    (but for directions within rounding of a texel edge) and directions to float32, and
    the same images cast through them, for normals along every axis and at random."""
    from tessera.core import visibility_prepass as vp
    from tessera.core.tracing import Tracer
    from tessera.core.visibility_cache import texel_index
    rng = np.random.default_rng(5)
    normal = np.concatenate([np.eye(3), -np.eye(3), rng.normal(size=(200, 3))])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    n, rays, res = normal.shape[0], 64, 16
    want = vp._directions(normal, 7, rays)
    got = np.empty((n * rays, 3), np.float32)
    texel = np.empty(n * rays, np.int64)
    vp.visibility_prepass_compiled.hemisphere_rays_kernel(
        normal, *(np.ascontiguousarray(v) for v in vp.frame_from_normal(normal)),
        vp._shifts(n, 7), rays, res, vp._GOLDEN, got, texel)
    np.testing.assert_allclose(got, want.reshape(-1, 3), rtol=0, atol=1e-6)
    assert np.mean(texel != texel_index(want, res).reshape(-1)) < 1e-3
    # a ground plane with a wall: every image the same along both paths (or a texel off)
    walls = np.array([[[-5.0, -5.0, 0.0], [5.0, -5.0, 0.0], [5.0, 5.0, 0.0]],
                      [[0.5, -5.0, 0.0], [0.5, 5.0, 0.0], [0.5, 0.0, 5.0]]])
    tracer = Tracer(walls)
    pts = vp._Points(np.c_[rng.uniform(-1, 0.4, (50, 2)), np.zeros(50)],
                     np.tile([0.0, 0.0, 1.0], (50, 1)), np.ones(50))
    on, off = both(lambda: vp._cast(tracer, pts, 0, res, 256))
    assert (on == 0).any() and np.mean(on != off) < 1e-3     # the wall blocks some texels


@pytest.mark.parametrize("strategy", ["mis", "regions"])
def test_the_warm_up_compiles_what_renders_call(strategy):
    """A render finds every kernel it calls compiled for its argument types: none is
    compiled again mid-render (numba compiles a new signature for, e.g., a read-only
    array), which would stall a render for seconds on a new machine."""
    import dataclasses
    from pathlib import Path
    from tessera.addon import export
    from tessera.core import (brdf_compiled, convolution_maps_compiled, environment_compiled,
                              film_compiled, irradiance_compiled, jit_warmup,
                              light_samples_compiled,
                              region_sampler_compiled, sobol_compiled, tessellation_compiled,
                              visibility_prepass_compiled)
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    if jit.UNAVAILABLE:
        pytest.skip(jit.UNAVAILABLE)
    jit_warmup.compile_all()
    kernels = [getattr(m, n) for m in (brdf_compiled, environment_compiled, sobol_compiled,
                                       region_sampler_compiled, tessellation_compiled,
                                       light_samples_compiled, convolution_maps_compiled,
                                       visibility_prepass_compiled, irradiance_compiled,
                                       film_compiled)
               for n in dir(m) if n.endswith("_kernel")]
    before = {k: len(k.signatures) for k in kernels}
    blend = Path(__file__).resolve().parent.parent / "sample_blends" / "window_room.blend"
    scene = export.export_file(str(blend))
    scene.camera = dataclasses.replace(scene.camera, resolution_x=48, resolution_y=32,
                                       resolution_percentage=100)
    Renderer(plan_render(scene, RenderSettings(samples=2, strategy=strategy,
                                               use_precompute_cache=False))).render()
    grew = {f"{k.__module__}.{k.__name__}": k.signatures for k in kernels
            if len(k.signatures) != before[k]}
    assert not grew, grew


# -- a camera sample's light samples -------------------------------------------------------
@pytest.mark.parametrize("heuristic", ["balance", "power"])
@pytest.mark.parametrize("techniques", [1, 2, 3])
def test_mis_contributions_match_numpy(both, heuristic, techniques):
    # estimate()'s f * L * w / p: zero densities, a zero weight against an infinite
    # radiance, NaN and overflowing values, one technique alone
    from tessera.core.strategies import Strategy, _contribution_compiled
    rng = np.random.default_rng(7)
    n, k = 300, 3
    f = rng.random((n, k, 3)) * (rng.random((n, k, 1)) > 0.2)
    radiance = (rng.random((n, k, 3)) * 10).astype(np.float32)
    radiance[0, 0] = np.inf
    radiance[1, 0, 1] = np.nan
    radiance[2, 0] = 3e38
    f[2, 0] = 1e300
    pdfs = [rng.random((n, k)) * (rng.random((n, k)) > 0.3) for _ in range(techniques)]
    pdfs[0][3, 0] = 0.0
    strategy = Strategy("test", [None] * techniques, heuristic)
    for own in range(techniques):
        on = _contribution_compiled(strategy, f, radiance, pdfs, own)
        w = strategy.mis_weight(pdfs[own], pdfs)
        scale = np.where(pdfs[own] > 0, w / np.where(pdfs[own] > 0, pdfs[own], 1.0), 0.0)
        with np.errstate(invalid="ignore", over="ignore"):
            c = np.where((scale > 0)[..., None], f * radiance * scale[..., None], 0.0)
        off = np.where(np.isfinite(c), c, 0.0)
        np.testing.assert_allclose(on, off, rtol=1e-14, atol=0)
        assert np.isfinite(on).all() and (on[0, 0] == 0).all() and on[1, 0, 1] == 0


def test_shadow_rays_and_their_sum_match_numpy():
    # the compiled rays of the lit samples and their unblocked mean against _visible():
    # the same rays (origins offset on the sample's side), the same sum, the same count
    from support.scenes import make_scene, plane, uv_sphere
    from tessera.core.camera_samples import CameraSampleShader
    from tessera.core.scene import World
    from tessera.core.tracing import Tracer
    scene = make_scene([(*uv_sphere(center=(0, 0, 1), radius=1.0, rings=12, segments=24), 0),
                        (*plane(size=8), 0)], [dict(name="w", kind=DIFFUSE)],
                       World(color=np.ones(3, np.float32)), res=(4, 4))
    tracer = Tracer(scene.positions, scene.extent())
    shader = CameraSampleShader.__new__(CameraSampleShader)
    shader.tracer, shader.cutouts = tracer, None
    rng = np.random.default_rng(9)
    n, k = 400, 5
    position = np.c_[rng.uniform(-3, 3, (n, 2)), np.zeros(n)]      # on the ground
    ng = np.tile([0.0, 0.0, 1.0], (n, 1))
    wi = rng.normal(size=(n, k, 3))
    wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    contrib = rng.random((n, k, 3)) * (rng.random((n, k, 1)) > 0.25)
    total = np.zeros((n, 3))
    rays = shader._add_visible_compiled(total, position, ng, wi, contrib)
    seen = shader._visible(np.repeat(position, k, axis=0), np.repeat(ng, k, axis=0),
                           wi.reshape(-1, 3), contrib.reshape(-1, 3))
    np.testing.assert_allclose(total, seen.reshape(n, k, 3).mean(axis=1), rtol=1e-12, atol=1e-15)
    assert rays == np.count_nonzero(contrib.any(axis=-1))
    # with the irradiance control variate on some points: minus the blocked ones there,
    # and the blocked ones' mean everywhere
    from tessera.core.camera_samples import _light
    control = rng.random(n) < 0.5
    total, lost = np.zeros((n, 3)), np.zeros((n, 3))
    shader._add_visible_compiled(total, position, ng, wi, contrib, (), control, lost)
    np.testing.assert_allclose(total, _light(seen, contrib, control), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lost, (contrib - seen.reshape(n, k, 3)).mean(axis=1),
                               rtol=1e-12, atol=1e-15)
    # some rays were blocked by the sphere and some escaped: both branches were taken
    blocked = contrib.any(axis=-1).reshape(-1) & ~seen.any(axis=-1)
    assert blocked.any() and seen.any()


# -- procedural noise --------------------------------------------------------------------
@pytest.mark.parametrize("dimensions", [1, 2, 3, 4])
def test_noise_texture_matches_numpy(both, dimensions):
    # every fractal, a fractional detail, distortion and the colour; points on both sides
    # of zero, far out (the 1e5 wrap) and not finite
    from tessera.core.procedural import NOISE_TYPES, NoiseTexture
    rng = np.random.default_rng(dimensions)
    points = rng.normal(scale=3.0, size=(3000, 3))
    points[:5] = [[1e7, -3e6, 0.5], [0.0, 0.0, 0.0], [-1.0, -2.0, -3.0], [np.inf, 0, 0],
                  [np.nan, 1.0, 2.0]]
    for kind in sorted(NOISE_TYPES):
        for detail, distortion in ((0.0, 0.0), (3.6, 0.8)):
            texture = NoiseTexture(dimensions=dimensions, noise_type=kind, detail=detail,
                                   distortion=distortion, w=0.7, offset=0.6, gain=1.4,
                                   normalize=kind == "FBM" and detail > 0)
            for lookup in (texture.lookup_value, texture.lookup):
                on, off = both(lambda: lookup(points))
                finite = np.isfinite(off).all(axis=-1) if off.ndim == 2 else np.isfinite(off)
                assert finite[5:].all()
                np.testing.assert_allclose(on[finite], off[finite], rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("dimensions", [2, 3])
def test_voronoi_matches_numpy(both, dimensions):
    # every feature and metric, octaves with a fractional detail, normalised or not;
    # points on both sides of zero and far out (large cell numbers wrap the hashes)
    from tessera.core.voronoi import FEATURES, METRICS, voronoi
    rng = np.random.default_rng(dimensions)
    points = rng.normal(scale=4.0, size=(800, dimensions))
    points[:3] = [[3e6, -7e5, 11.5][:dimensions], [0.0] * dimensions, [-1.0] * dimensions]
    for feature in FEATURES:
        for metric, detail in zip(METRICS, (0.0, 2.5, 1.0, 0.0)):
            args = (feature, metric, detail, 0.6, 2.1, 0.7, 1.7, 0.8, feature != "F2")
            (on_d, on_c), (off_d, off_c) = both(lambda: voronoi(points, *args))
            np.testing.assert_allclose(on_d, off_d, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(on_c, off_c, rtol=1e-9, atol=1e-12)


# -- the film ------------------------------------------------------------------------------
@pytest.mark.parametrize("passes", [(), ("Diffuse Direct", "Debug Sample Count")])
def test_film_accumulation_matches_numpy(both, passes):
    """Batches of 1 and of several samples, into pixels that have samples and pixels that
    have none, with extreme values: the means, variances, counts and passes agree."""
    from tessera.core.film import Film
    from tessera.core.render_passes import PASSES, SHADED, requested

    def accumulate():
        rng = np.random.default_rng(5)
        film = Film(6, 7, (slice(1, 6), slice(0, 7)), passes=passes)
        names = [n for n in requested(passes) if n in SHADED]
        for batch, m in enumerate((1, 3, 1, 4)):
            rows, cols = np.nonzero(rng.random((6, 7)) < 0.7)
            n = rows.size
            values = rng.random((n, m, 3)) * 10.0 ** rng.integers(-30, 30, (n, m, 1))
            extra = {k: rng.random((n, m, PASSES[k].width)) for k in names}
            film.add(rows, cols, values, rng.random((n, m, 3)), rng.normal(size=(n, m, 3)),
                     rng.random((n, m)), extra, batch == 0)
        return (film.count, film.mean, film.m2, film.albedo, film.normal, film.coverage,
                film.variance_of_mean(), *(film.passes.values.values() if passes else ()))
    on, off = both(accumulate)
    assert np.array_equal(on[0], off[0]) and on[0].max() > 4
    for a, b in zip(on[1:], off[1:]):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=0)
