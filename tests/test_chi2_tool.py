"""The chi-square tool of the sampler tests (support/chi2.py): for every domain it passes a
sampler against its own pdf and fails a wrong pdf with a message that explains the failure (the
worst cells, observed vs expected) and histogram images it names; exact bins, rejected samples,
pooling and the Sidak correction."""
import re
from pathlib import Path

import numpy as np
import pytest

from support.chi2 import (ChiSquareTest, DiscreteBins, SphericalBins, UnitSquareBins, frame,
                          pool_cells, sidak)
from support.points import sphere_uniform

AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def cosine_about(axis):
    """Cosine-weighted directions about `axis` and their density."""
    basis = frame(axis)

    def sample(u):
        r, phi = np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
        local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1 - u[:, 0])], -1)
        return local @ basis

    return sample, lambda d: np.maximum(d @ axis, 0.0) / np.pi


def assert_fails_and_explains(test, tmp_path) -> str:
    """The test fails; its message lists the worst cells and names three PNGs in tmp_path,
    one histogram pixel block per bin, the observed and the expected image different."""
    import OpenImageIO as oiio
    with pytest.raises(AssertionError) as failure:
        test.check(0.01, out_dir=tmp_path)
    message = str(failure.value)
    assert "samples do not follow the pdf" in message
    worst = message.split("worst cells")[1].splitlines()[1:4]
    assert all(re.match(r"\s+\d+ vs\s+[\d.]+ ", line) for line in worst), message
    named = re.findall(r"(?m)^\s+(observed|expected|residual): (\S+\.png)$", message)
    assert [kind for kind, _ in named] == ["observed", "expected", "residual"], message
    rows, cols = test.domain.shape
    images = {}
    for kind, path in named:
        assert Path(path).parent == tmp_path and Path(path).is_file()
        img = oiio.ImageBuf(path).get_pixels(oiio.FLOAT)
        assert img.shape[0] % rows == 0 and img.shape[0] // rows == img.shape[1] // cols
        images[kind] = img
    assert not np.array_equal(images["observed"], images["expected"])
    assert images["residual"].max() > 0
    return message


# -- spherical bins -------------------------------------------------------------------------
def test_frame_is_right_handed_and_the_identity_about_z():
    assert np.array_equal(frame((0, 0, 1)), np.eye(3))
    for axis in [(0, 0, -1), AXIS, (1, 0, 0), (0, 1e-9, -1)]:
        b = frame(axis)
        np.testing.assert_allclose(b @ b.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(np.cross(b[0], b[1]), b[2], atol=1e-12)


@pytest.mark.parametrize("warp", [None, 0.3])
def test_spherical_bins_pass_a_sampler_and_fail_a_wrong_pdf(warp, tmp_path):
    sample, pdf = cosine_about(AXIS)
    bins = SphericalBins(AXIS, 16, 32, warp=warp)
    good = ChiSquareTest(bins, sample, pdf, n_samples=100_000).check(0.01, out_dir=tmp_path)
    assert abs(good.pdf_integral - 1) < 1e-3 and good.rejected == 0
    assert list(tmp_path.iterdir()) == []           # a pass writes nothing

    def cos_squared(d):                             # normalised, but not the sampler's
        return 3 * np.maximum(d @ AXIS, 0.0) ** 2 / (2 * np.pi)
    message = assert_fails_and_explains(
        ChiSquareTest(bins, sample, cos_squared, n_samples=100_000, name="cos2"), tmp_path)
    assert "bin (theta" in message and "cos2-observed.png" in message


def lat_long_cells(rng, n_z=4, n_phi=6):
    """A density constant on the cells of a coarse grid in (cos theta, phi) about +Z, whose
    edges fall inside the chi-square bins, and a sampler of it."""
    z_edges = np.sort(np.concatenate([[-1, 1], rng.uniform(-0.9, 0.9, n_z - 1)]))[::-1]
    phi_edges = np.sort(np.concatenate([[0, 2 * np.pi], rng.uniform(0.2, 6.0, n_phi - 1)]))
    prob = rng.random((n_z, n_phi)) + 0.05
    prob /= prob.sum()
    area = np.outer(z_edges[:-1] - z_edges[1:], np.diff(phi_edges))

    def cell_of(d):
        i = np.clip(np.searchsorted(-z_edges, -d[:, 2]) - 1, 0, n_z - 1)
        j = np.clip(np.searchsorted(phi_edges, np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi)) - 1,
                    0, n_phi - 1)
        return i, j

    def pdf_of(p):
        return lambda d: (p / area)[cell_of(d)]

    def sample(u):
        cell = np.minimum(np.searchsorted(np.cumsum(prob), u[:, 0]), prob.size - 1)
        i, j = np.divmod(cell, n_phi)
        z = z_edges[i] + (z_edges[i + 1] - z_edges[i]) * u[:, 1]
        phi = phi_edges[j] + (phi_edges[j + 1] - phi_edges[j]) * u[:, 2]
        r = np.sqrt(1 - z * z)
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)

    return z_edges, phi_edges, prob, area, pdf_of, sample


def test_break_points_make_the_integral_of_a_piecewise_constant_pdf_exact(tmp_path):
    z_edges, phi_edges, prob, area, pdf_of, sample = lat_long_cells(np.random.default_rng(3))
    exact = SphericalBins((0, 0, 1), 8, 16, sub=1, z_breaks=z_edges, phi_breaks=phi_edges)
    plain = SphericalBins((0, 0, 1), 8, 16, sub=1)
    # the reference: each bin's overlap with each cell, times the cell's density
    bz = 1 - 2 * np.arange(9) / 8
    bp = np.arange(17) / 16 * 2 * np.pi

    def overlap(lo_a, hi_a, lo_b, hi_b):
        top = np.minimum(hi_a[:, None], hi_b[None])
        return np.clip(top - np.maximum(lo_a[:, None], lo_b[None]), 0, None)
    oz = overlap(bz[1:], bz[:-1], z_edges[1:], z_edges[:-1])            # (bins, cells)
    op = overlap(bp[:-1], bp[1:], phi_edges[:-1], phi_edges[1:])
    reference = np.einsum("ia,jb,ab->ij", oz, op, prob / area).reshape(-1)
    np.testing.assert_allclose(exact.integrate(pdf_of(prob)), reference, rtol=1e-12, atol=1e-15)
    assert np.abs(plain.integrate(pdf_of(prob)) - reference).max() > 1e-3    # midpoints miss
    ChiSquareTest(exact, sample, pdf_of(prob), u_dim=3,
                  n_samples=100_000).check(0.01, out_dir=tmp_path)
    wrong = prob.copy().reshape(-1)
    wrong[[0, -1]] = wrong[[-1, 0]]                                      # two cells swapped
    assert_fails_and_explains(ChiSquareTest(exact, sample, pdf_of(wrong.reshape(prob.shape)),
                                            u_dim=3, n_samples=100_000), tmp_path)


def test_rejected_samples_are_the_share_the_pdf_leaves(tmp_path):
    sample, pdf = cosine_about(AXIS)

    def sometimes_fails(u):
        d = sample(u[:, :2])
        return np.where(u[:, 2:] < 0.3, np.nan, d)
    bins = SphericalBins(AXIS, 16, 32)
    good = ChiSquareTest(bins, sometimes_fails, lambda d: 0.7 * pdf(d), u_dim=3,
                         n_samples=100_000).check(0.01, out_dir=tmp_path)
    assert abs(good.rejected_fraction - 0.3) < 0.01
    message = assert_fails_and_explains(
        ChiSquareTest(bins, sometimes_fails, pdf, u_dim=3, n_samples=100_000), tmp_path)
    assert "rejected" in message.split("worst cells")[1].splitlines()[1]     # the worst cell


# -- discrete bins ------------------------------------------------------------------------------
PROB = np.array([0.3, 0.2, 0.15, 0.1, 0.1, 0.05, 0.05, 0.03, 0.015, 0.005, 0.0, 0.0])


def categorical(p):
    return lambda u: np.minimum(np.searchsorted(np.cumsum(p), u[:, 0], side="right"), len(p) - 1)


def test_discrete_bins_pass_exact_probabilities_and_fail_wrong_ones(tmp_path):
    ChiSquareTest(DiscreteBins(PROB), categorical(PROB),
                  n_samples=50_000).check(0.01, out_dir=tmp_path)
    wrong = PROB.copy()
    wrong[[2, 3]] = [0.13, 0.12]
    message = assert_fails_and_explains(
        ChiSquareTest(DiscreteBins(wrong), categorical(PROB), n_samples=50_000), tmp_path)
    assert "bin 2 (p = 0.13)" in message or "bin 3 (p = 0.12)" in message


def test_discrete_bins_with_a_locate_function(tmp_path):
    # directions located in the 8 octants, uniform over the sphere
    def octant(d):
        return (d[:, 0] > 0) * 4 + (d[:, 1] > 0) * 2 + (d[:, 2] > 0)
    bins = DiscreteBins(np.full(8, 1 / 8), locate=octant)
    ChiSquareTest(bins, sphere_uniform, n_samples=20_000).check(0.01, out_dir=tmp_path)
    assert_fails_and_explains(ChiSquareTest(bins, lambda u: np.abs(sphere_uniform(u)),
                                            n_samples=20_000), tmp_path)


def test_a_sample_in_a_bin_of_probability_zero_fails_by_itself(tmp_path):
    def one_stray(u):
        k = categorical(PROB)(u)
        k[0] = 11                                   # one sample where none can be
        return k
    message = assert_fails_and_explains(
        ChiSquareTest(DiscreteBins(PROB), one_stray, n_samples=50_000), tmp_path)
    assert "1 bins of probability 0 hold samples: bin 11 (p = 0): 1" in message


# -- unit-square bins ---------------------------------------------------------------------------
def test_unit_square_bins_pass_a_sampler_and_fail_a_wrong_pdf(tmp_path):
    def sample(u):                                   # density 2x in x, uniform in y
        return np.stack([np.sqrt(u[:, 0]), u[:, 1]], -1)
    bins = UnitSquareBins(8, 4)
    good = ChiSquareTest(bins, sample, lambda p: 2 * p[:, 0], n_samples=50_000)
    good.check(0.01, out_dir=tmp_path)
    assert abs(good.pdf_integral - 1) < 1e-12
    message = assert_fails_and_explains(
        ChiSquareTest(bins, sample, lambda p: np.ones(len(p)), n_samples=50_000), tmp_path)
    assert "bin (x 0, y" in message                 # too few samples near x = 0
    # samples given as an array
    points = sample(np.random.default_rng(5).random((50_000, 2)))
    assert ChiSquareTest(bins, points, lambda p: 2 * p[:, 0]).check(0.01).n_samples == 50_000


# -- pooling and the Sidak correction -------------------------------------------------------------
def test_pooling_keeps_every_live_bin_once_and_every_cell_at_the_threshold():
    rng = np.random.default_rng(2)
    expected = np.concatenate([rng.uniform(0, 4, 300), rng.uniform(5, 50, 40), np.zeros(20)])
    observed = rng.poisson(expected).astype(float)
    observed[-20:-10] = 0                            # empty and impossible: in no cell
    cells = pool_cells(observed, expected, 5.0)
    members = np.concatenate(cells)
    live = np.nonzero((expected > 0) | (observed > 0))[0]
    assert np.array_equal(np.sort(members), live)
    assert all(expected[c].sum() >= 5.0 for c in cells)
    assert all(len(c) == 1 for c in cells if expected[c[0]] >= 5)
    assert sum(len(c) > 1 for c in cells) > 10


def test_sidak_level_corrects_for_the_number_of_tests(tmp_path):
    assert sidak(0.01) == 0.01
    assert sidak(0.01, 10) == pytest.approx(1 - 0.99 ** 0.1)
    assert 1 - (1 - sidak(0.05, 7)) ** 7 == pytest.approx(0.05)
    sample, pdf = cosine_about(AXIS)
    test = ChiSquareTest(SphericalBins(AXIS, 8, 16), sample, pdf, n_samples=20_000).run()
    significance = min(0.999, 1.5 * test.p_value)    # above p, but not once split ten ways
    test.check(significance, test_count=10)
    with pytest.raises(AssertionError, match=f"level {significance:.3g}"):
        test.check(significance, out_dir=tmp_path)
    level = sidak(significance, 10)
    assert f"(significance {significance:g} over 10 tests, Sidak)" in test.explain(
        level, tmp_path, significance, 10)
