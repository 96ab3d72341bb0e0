"""Samplers of the strategies (pixel product sampler, mixtures) against their pdfs."""
import numpy as np
import pytest

from support.chi2 import ChiSquareTest, SphericalBins
from support.points import as_sampler, one_point
from support.scenes import sun_sky_image
from tessera.core.environment import Environment
from tessera.core.settings import RenderSettings
from tessera.core.pixel_sampler import LatLongGrid, PixelTechnique
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, World
from tessera.core.strategies import BsdfTechnique, Mixture, make_strategy

PIXEL_WIDTH = 16


def env_sun():
    return Environment(World(image=sun_sky_image(128, 64, sun_dir=(0.2, 0.5, 0.8), sun_ratio=1e3)))


CASES = [
    ("diffuse", DIFFUSE, 1.0, (0, 0, 1), (0.3, 0.1, 0.9)),
    ("glossy-0.3", GLOSSY, 0.3, (0, 0.3, 0.95), (0.5, -0.2, 0.8)),
    ("principled-grazing", PRINCIPLED, 0.5, (0, 0, 1), (0.99, 0, 0.1)),
]


def grid_chi2(sample, pdf, sub=4, seed=0):
    """ChiSquareTest on bins about +Z whose integration breaks at the pixel technique's own
    cells, so its piecewise-constant pdf is integrated exactly (sub x sub points a piece)."""
    g = LatLongGrid(PIXEL_WIDTH)
    bins = SphericalBins((0, 0, 1), 32, 64, sub=sub, z_breaks=g.z_edges, phi_breaks=g.phi_edges)
    return ChiSquareTest(bins, sample, pdf, n_samples=200_000, u_dim=4, seed=seed)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_pixel_technique_chi2(case, tmp_path):
    _, kind, rough, n, wo = case
    points = one_point(kind, rough, n, wo)
    sample, pdf = as_sampler(PixelTechnique(env_sun(), PIXEL_WIDTH), points)
    res = grid_chi2(sample, pdf, sub=1).check(0.01, out_dir=tmp_path)
    assert abs(res.pdf_integral - 1.0) < 1e-9, str(res)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_mixture_of_pixel_and_bsdf_chi2(case, tmp_path):
    _, kind, rough, n, wo = case
    points = one_point(kind, rough, n, wo)
    mix = Mixture([PixelTechnique(env_sun(), PIXEL_WIDTH), BsdfTechnique()], [0.7, 0.3])
    sample, pdf = as_sampler(mix, points)
    res = grid_chi2(sample, pdf, sub=8).check(0.01, out_dir=tmp_path)
    assert abs(res.pdf_integral - 1.0) < 5e-3, str(res)


def test_pixel_technique_prefers_the_bright_product():
    # a diffuse lobe under a small sun: the product sends far more samples toward the
    # sun than cosine-weighted BSDF sampling does
    env = env_sun()
    lum = env.luminance_image()
    sun = env.pixel_directions("world")[np.unravel_index(np.argmax(lum), lum.shape)]
    n = np.array([0, 0, 1.0])
    wo = 2 * sun[2] * n - sun
    points = one_point(DIFFUSE, 1.0, n, wo)
    u = np.random.default_rng(0).random((1, 20_000, 4))
    near = []
    for tech in (PixelTechnique(env, 32), BsdfTechnique()):
        tech.prepare(points)
        near.append(np.mean(tech.sample(points, u).wi[0] @ sun > 0.97))
    assert near[0] > 2 * near[1], near


def test_grid_cells_cover_the_sphere_and_locate_their_own_samples():
    g = LatLongGrid(24)
    assert abs(g.solid_angle.sum() - 4 * np.pi) < 1e-12
    cells = np.repeat(np.arange(g.size), 50)
    u = np.random.default_rng(1).random((cells.size, 2))
    assert np.array_equal(g.cell_of(g.sample_in_cell(cells, u)), cells)


@pytest.mark.parametrize("heuristic", ["power", "balance"])
def test_mis_weights_sum_to_one(heuristic):
    s = make_strategy("mis", Environment(World(color=np.ones(3, np.float32))),
                      RenderSettings(mis_heuristic=heuristic))
    rng = np.random.default_rng(2)
    p1, p2 = rng.random(1000) * 5, rng.random(1000) * 5
    p2[:10] = 0.0
    w = s.mis_weight(p1, [p1, p2]) + s.mis_weight(p2, [p1, p2])
    np.testing.assert_allclose(w, 1.0, rtol=1e-12)
