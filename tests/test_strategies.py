"""Samplers of the strategies (pixel product sampler, mixtures) against their pdfs."""
import numpy as np
import pytest

from scipy import stats

from support.scenes import sun_sky_image
from tessera.core import brdf
from tessera.core.environment import Environment, EnvironmentSampler
from tessera.core.integrator import RenderSettings
from tessera.core.pixel_sampler import LatLongGrid, PixelTechnique
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, World
from tessera.core.strategies import BsdfTechnique, Mixture, ShadingPoints, make_strategy


def one_point(kind, rough, n, wo, metallic=0.0):
    n = np.asarray(n, float) / np.linalg.norm(n)
    wo = np.asarray(wo, float) / np.linalg.norm(wo)
    p = brdf.SurfaceParams(kind=np.array([kind]), base_color=np.array([[0.8, 0.7, 0.6]]),
                           roughness=np.array([rough]), metallic=np.array([metallic]),
                           ior=np.array([1.5])).expand()
    return ShadingPoints(np.zeros((1, 3)), n[None], n[None], wo[None], p, np.zeros(1, int))


def env_sun():
    return Environment(World(image=sun_sky_image(128, 64, sun_dir=(0.2, 0.5, 0.8), sun_ratio=1e3)))


def as_sampler(technique, points):
    technique.prepare(points)

    def sample(u):
        s = technique.sample(points, u[None, :, :])
        return np.where(s.pdf[0, :, None] > 0, s.wi[0], np.nan)   # failures are rejected

    def pdf(d):
        return technique.pdf(points, d[None])[0]
    return sample, pdf


CASES = [
    ("diffuse", DIFFUSE, 1.0, (0, 0, 1), (0.3, 0.1, 0.9)),
    ("glossy-0.3", GLOSSY, 0.3, (0, 0.3, 0.95), (0.5, -0.2, 0.8)),
    ("principled-grazing", PRINCIPLED, 0.5, (0, 0, 1), (0.99, 0, 0.1)),
]


def grid_chi2(sample, pdf, n_samples=200_000, width=64, sub=4, seed=0):
    """Chi-square with the bins of a lat-long grid that refines the technique's own cells,
    so a piecewise-constant pdf is integrated exactly (sub x sub points per bin)."""
    g = LatLongGrid(width)
    u = np.random.default_rng(seed).random((n_samples, 4))
    wi = sample(u)
    ok = np.isfinite(wi).all(axis=1)
    observed = np.bincount(g.cell_of(wi[ok]), minlength=g.size).astype(float)
    q = (np.arange(sub) + 0.5) / sub
    uu = np.stack(np.meshgrid(q, q, indexing="ij"), -1).reshape(-1, 2)
    cells = np.repeat(np.arange(g.size), len(uu))
    dirs = g.sample_in_cell(cells, np.tile(uu, (g.size, 1)))
    expected_share = pdf(dirs).reshape(g.size, -1).mean(axis=1) * g.solid_angle
    # rejected samples form a bin of their own, expected 1 - integral of the pdf
    observed = np.append(observed, (~ok).sum())
    expected = np.append(expected_share, max(0.0, 1 - expected_share.sum())) * n_samples
    low = expected < 5
    obs = np.append(observed[~low], observed[low].sum())
    exp = np.append(expected[~low], expected[low].sum())
    keep = exp > 0
    assert not (obs[~keep] > 0).any(), "samples where the pdf is zero"
    stat = ((obs[keep] - exp[keep]) ** 2 / exp[keep]).sum()
    return stats.chi2.sf(stat, keep.sum() - 1), expected_share.sum()


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_pixel_technique_chi2(case):
    _, kind, rough, n, wo = case
    points = one_point(kind, rough, n, wo)
    sample, pdf = as_sampler(PixelTechnique(env_sun(), 16), points)
    p_value, integral = grid_chi2(sample, pdf)
    assert p_value > 0.01
    assert abs(integral - 1.0) < 1e-9


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_mixture_of_pixel_and_bsdf_chi2(case):
    _, kind, rough, n, wo = case
    points = one_point(kind, rough, n, wo)
    mix = Mixture([PixelTechnique(env_sun(), 16), BsdfTechnique()], [0.7, 0.3])
    sample, pdf = as_sampler(mix, points)
    p_value, integral = grid_chi2(sample, pdf, sub=8)
    assert p_value > 0.01
    assert abs(integral - 1.0) < 5e-3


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
    s = make_strategy("mis", None, None, RenderSettings(mis_heuristic=heuristic))
    rng = np.random.default_rng(2)
    p1, p2 = rng.random(1000) * 5, rng.random(1000) * 5
    p2[:10] = 0.0
    w = s.mis_weight(p1, [p1, p2]) + s.mis_weight(p2, [p1, p2])
    np.testing.assert_allclose(w, 1.0, rtol=1e-12)
