import numpy as np
from scipy import stats

from support.chi2 import ChiSquareTest, UnitSquareBins
from tessera.core import rng


def test_same_counters_same_numbers_whatever_the_batch():
    pix = np.arange(1000)
    a = rng.uniforms(rng.stream_keys(3, pix, 5), 2, 4)
    b = np.concatenate([rng.uniforms(rng.stream_keys(3, pix[i:i + 7], 5), 2, 4)
                        for i in range(0, 1000, 7)])
    assert np.array_equal(a, b)
    # a range of dimensions is the same numbers as drawing them one by one
    c = np.concatenate([rng.uniforms(rng.stream_keys(3, pix, 5), 2 + d, 1) for d in range(4)], 1)
    assert np.array_equal(a, c)


def test_seed_pixel_sample_and_dimension_all_change_the_numbers():
    pix = np.arange(4096)
    base = rng.uniforms(rng.stream_keys(0, pix, 0), 0, 2)
    for other in (rng.uniforms(rng.stream_keys(1, pix, 0), 0, 2),
                  rng.uniforms(rng.stream_keys(0, pix, 1), 0, 2),
                  rng.uniforms(rng.stream_keys(0, pix + 1, 0), 0, 2),
                  rng.uniforms(rng.stream_keys(0, pix, 0), 2, 2)):
        assert np.mean(base == other) < 1e-3
        # and they are not correlated
        assert abs(np.corrcoef(base[:, 0], other[:, 0])[0, 1]) < 0.06


def test_uniform_in_unit_interval(tmp_path):
    x = rng.uniforms(rng.stream_keys(11, np.arange(200_000), 0), 0, 3)
    assert x.min() >= 0.0 and x.max() < 1.0
    for d in range(3):
        assert stats.kstest(x[:, d], "uniform").pvalue > 0.001
    # neighbouring pixels and samples are independent in 2D: a chi2 on a 16x16 grid
    ChiSquareTest(UnitSquareBins(16), x[:, :2], lambda p: np.ones(len(p))).check(
        0.001, out_dir=tmp_path)
