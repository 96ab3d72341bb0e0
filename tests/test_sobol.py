"""The Owen-scrambled Sobol' sample pattern: stratified within a pixel, uniform and
decorrelated across pixels and dimension sets, a pure function of its counters."""
import numpy as np
import pytest
from scipy import stats

from support.chi2 import ChiSquareTest, UnitSquareBins
from tessera.core import sobol


def _pixel_samples(seed, pixel, n, first_dim, count):
    return sobol.sample_pattern(seed, np.full(n, pixel), np.arange(n), first_dim, count)


def test_unscrambled_points_are_sobols():
    # the first points of the first two dimensions, as every Sobol' table lists them
    idx = np.arange(8, dtype=np.uint32)
    x = sobol.sobol(idx, 0) / 2.0 ** 32
    y = sobol.sobol(idx, 1) / 2.0 ** 32
    np.testing.assert_array_equal(x, [0, 0.5, 0.25, 0.75, 0.125, 0.625, 0.375, 0.875])
    np.testing.assert_array_equal(y, [0, 0.5, 0.75, 0.25, 0.625, 0.125, 0.375, 0.875])


def test_all_four_dimensions_are_sobols_points():
    # the same first 2^k points as scipy's table (its order is Gray code, ours natural)
    from scipy.stats import qmc
    ref = qmc.Sobol(4, scramble=False).random_base2(6)
    idx = np.arange(64, dtype=np.uint32)
    ours = np.stack([sobol.sobol(idx, d) / 2.0 ** 32 for d in range(4)], axis=1)
    assert sorted(map(tuple, ours)) == sorted(map(tuple, ref))


def test_owen_scramble_is_a_nested_permutation():
    # a bijection of 2^k aligned blocks: points sharing their top k bits still do after it
    rng = np.random.default_rng(1)
    x = rng.integers(0, 2 ** 32, 4096, dtype=np.uint64).astype(np.uint32)
    seed = np.uint32(0x1234567)
    y = sobol.owen_scramble(x, seed)
    for k in (1, 3, 8):
        top_x, top_y = x >> np.uint32(32 - k), y >> np.uint32(32 - k)
        for v in np.unique(top_x)[:20]:
            assert np.unique(top_y[top_x == v]).size == 1
    assert np.unique(sobol.owen_scramble(np.arange(1 << 12, dtype=np.uint32), seed)).size == 1 << 12


def test_every_pixels_first_samples_are_a_net_in_each_set():
    # 16 samples: one point in each of the 16 cells of every 2^a x 2^(4-a) grid, for the
    # pixel jitter's set and for each technique's set (dimensions 4.., 8..)
    for pixel in (0, 17, 123456):
        for first in (0, 4, 8, 12):
            u = _pixel_samples(9, pixel, 16, first, 2)
            for a in range(5):
                cells = (np.floor(u[:, 0] * 2 ** a) * 2 ** (4 - a) + np.floor(u[:, 1] * 2 ** (4 - a)))
                assert np.unique(cells).size == 16, (pixel, first, a)
    # and in one dimension any power-of-two prefix is stratified (light sample choices)
    u = _pixel_samples(2, 5, 64, 6, 1)[:, 0]
    for n in (2, 4, 8, 16, 32, 64):
        assert np.unique(np.floor(u[:n] * n)).size == n


def test_values_are_uniform_and_sets_and_pixels_decorrelated(tmp_path):
    n = 40_000
    pix = np.arange(n)
    first = sobol.sample_pattern(3, pix, np.zeros(n, np.int64), 0, 12)
    assert first.min() >= 0.0 and first.max() < 1.0
    for d in (0, 1, 5, 11):
        assert stats.kstest(first[:, d], "uniform").pvalue > 0.001
    ChiSquareTest(UnitSquareBins(16), first[:, 4:6], lambda p: np.ones(len(p))).check(
        0.001, out_dir=tmp_path)
    c = np.corrcoef(first.T)
    assert np.abs(c - np.eye(12)).max() < 0.05
    # a pixel's own sequence: its sets don't move together either
    u = _pixel_samples(3, 77, 4096, 0, 12)
    c = np.corrcoef(u.T)
    assert np.abs(c - np.eye(12)).max() < 0.08


def test_same_counters_same_numbers_whatever_the_batch():
    pix = np.repeat(np.arange(50), 8)
    idx = np.tile(np.arange(8), 50)
    a = sobol.sample_pattern(4, pix, idx, 2, 9)
    order = np.random.default_rng(0).permutation(pix.size)
    b = sobol.sample_pattern(4, pix[order], idx[order], 2, 9)
    np.testing.assert_array_equal(a[order], b)
    # a range of dimensions is the same numbers as drawing them one by one
    c = np.concatenate([sobol.sample_pattern(4, pix, idx, d, 1) for d in range(2, 11)], axis=1)
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, sobol.sample_pattern(5, pix, idx, 2, 9))


def test_stratified_estimates_beat_independent_ones():
    # the point of the pattern: a smooth 2D integral over 64 samples per pixel has far
    # less error than with independent numbers (expected ~n^-1.5 vs n^-0.5)
    def f(u):
        return np.exp(-((u[:, 0] - 0.3) ** 2 + (u[:, 1] - 0.6) ** 2) * 8) + u[:, 0] * u[:, 1]
    truth_grid = (np.arange(2000) + 0.5) / 2000
    gx, gy = np.meshgrid(truth_grid, truth_grid)
    truth = f(np.stack([gx.ravel(), gy.ravel()], axis=1)).mean()
    pixels, n = 200, 64
    pix, idx = np.repeat(np.arange(pixels), n), np.tile(np.arange(n), pixels)
    u = sobol.sample_pattern(1, pix, idx, 4, 2)
    strat = f(u).reshape(pixels, n).mean(axis=1)
    rand = f(np.random.default_rng(2).random((pixels * n, 2))).reshape(pixels, n).mean(axis=1)
    assert abs(strat.mean() - truth) < 3 * strat.std() / np.sqrt(pixels) + 1e-6   # unbiased
    assert np.mean((strat - truth) ** 2) < 0.1 * np.mean((rand - truth) ** 2)


def test_a_pixels_light_samples_are_points_of_its_one_sequence():
    # an (n, K) index draws, column by column, what (n,) indices draw, with the seeds of
    # each pixel hashed once; the integrator gives light sample j of camera sample s point
    # s * K + j, so K light samples of N camera samples are one net of K * N points
    pix = np.arange(30)
    keys = sobol.pixel_keys(6, pix)
    idx = np.arange(30)[:, None] * 3 + np.arange(3)
    both = sobol.pattern(keys, idx, 4, 6)
    assert both.shape == (30, 3, 6)
    for j in range(3):
        np.testing.assert_array_equal(both[:, j], sobol.pattern(keys, idx[:, j], 4, 6))
    K, N = 4, 4
    one = np.full(N, 11)
    points = np.arange(N)[:, None] * K + np.arange(K)
    u = sobol.pattern(sobol.pixel_keys(2, one), points, 8, 2).reshape(-1, 2)
    for a in range(5):
        cells = np.floor(u[:, 0] * 2 ** a) * 2 ** (4 - a) + np.floor(u[:, 1] * 2 ** (4 - a))
        assert np.unique(cells).size == K * N, a


def test_pattern_is_owen_scrambled_sobol_by_definition():
    # pattern() leaves out the bit reversals that cancel (reversed Sobol' tables, an
    # arithmetic bit reversal); it must give the numbers of the definition exactly
    rng = np.random.default_rng(5)
    x = rng.integers(0, 2 ** 32, 20_000, dtype=np.uint64).astype(np.uint32)
    x[:4] = [0, 1, 2 ** 31, 2 ** 32 - 1]
    by_string = np.array([int(f"{v:032b}"[::-1], 2) for v in x.tolist()], np.uint32)
    np.testing.assert_array_equal(sobol.reverse_bits(x), by_string)
    for dim in range(4):
        np.testing.assert_array_equal(sobol._reversed_sobol(x, dim),
                                      sobol.reverse_bits(sobol.sobol(sobol.reverse_bits(x), dim)))
    keys = sobol.pixel_keys(8, rng.integers(0, 1 << 24, 500))
    index = rng.integers(0, 2 ** 32, (500, 3), dtype=np.uint64)
    got = sobol.pattern(keys, index, 3, 10)
    want = np.empty_like(got)
    for d in range(3, 13):
        set_index, component = divmod(d, sobol.SET_SIZE)
        shuffle, *value_seeds = (s[:, None] for s in sobol._seeds(keys, set_index, 5))
        with np.errstate(over="ignore"):
            shuffled = sobol.owen_scramble(index.astype(np.uint32), shuffle)
            value = sobol.owen_scramble(sobol.sobol(shuffled, component), value_seeds[component])
        want[..., d - 3] = value / 2.0 ** 32
    np.testing.assert_array_equal(got, want)


def test_pattern_values_are_pinned():
    # values of the first implementation (table bit reversal, two scrambles per value)
    u = sobol.sample_pattern(7, np.array([0, 5, 123456, 2 ** 31 + 3]),
                             np.array([0, 3, 1000, 2 ** 32 - 1]), 0, 9)
    np.testing.assert_array_equal(u * 2.0 ** 32, [
        [2421156108, 2461984374, 435268269, 993996307, 439943903, 2389093343, 331271316, 3666825395, 29370672],
        [3273562101, 3143739456, 3373866200, 2515370154, 2789307144, 865305682, 1846796354, 471564830, 1829090795],
        [2388706702, 3083083617, 2706149467, 1321970126, 1101882623, 3252754606, 2108389868, 2148140016, 889985860],
        [3146767290, 1972707539, 2339152611, 238172755, 1594524798, 3139210510, 2209551226, 2571899217, 3275498233]])
    v = sobol.pattern(sobol.pixel_keys(7, np.array([0, 5])), np.array([[0, 1], [6, 7]]), 4, 5)
    np.testing.assert_array_equal(v * 2.0 ** 32, [
        [[439943903, 2389093343, 331271316, 3666825395, 29370672],
         [3411147414, 748898386, 3234008240, 89329961, 3694255529]],
        [[1857339143, 133760753, 2339932426, 4080451246, 1255718922],
         [2473820102, 3630707784, 696095495, 815718561, 3145611958]]])


@pytest.mark.parametrize("pattern", ["sobol", "random"])
def test_a_techniques_block_of_dimensions_does_not_depend_on_what_else_is_drawn(pattern):
    # camera_samples draws only the dimensions each technique reads: they must be the
    # numbers a draw of every technique's whole block gives, for both patterns
    from tessera.core.sample_pattern import SampleNumbers
    pixels = np.repeat(np.arange(40), 3)
    numbers = SampleNumbers(pattern, 7, pixels, np.tile(np.arange(3), 40))
    entries = np.arange(0, pixels.size, 2)
    whole = numbers.draw(entries, 5, 12, 4).reshape(-1, 4, 12)
    blocks = numbers.draw_blocks(entries, 5, 4, [2, 3, 4], 4)
    assert [b.shape for b in blocks] == [(entries.size, 4, d) for d in (2, 3, 4)]
    for i, b in enumerate(blocks):
        np.testing.assert_array_equal(b, whole[..., 4 * i:4 * i + b.shape[-1]])


@pytest.mark.parametrize("pattern", ["sobol", "random"])
def test_each_technique_draws_its_own_count_of_light_samples(pattern):
    # a split of the light samples (Strategy.shares): block i has per_sample[i] rows,
    # each of them numbers of that technique's own dimensions, stratified over the
    # pixel's samples as a draw of that count alone (Sobol') or the first of the most's
    from tessera.core.sample_pattern import SampleNumbers
    pixels = np.repeat(np.arange(40), 4)
    numbers = SampleNumbers(pattern, 7, pixels, np.tile(np.arange(4), 40))
    entries = np.arange(pixels.size)
    blocks = numbers.draw_blocks(entries, 5, 4, [2, 3, 2], [4, 1, 2])
    assert [b.shape for b in blocks] == [(entries.size, 4, 2), (entries.size, 1, 3),
                                         (entries.size, 2, 2)]
    for i, (b, k) in enumerate(zip(blocks, [4, 1, 2])):
        alone = (numbers.draw(entries, 5 + 4 * i, b.shape[-1], k).reshape(b.shape)
                 if pattern == "sobol" else
                 numbers.draw(entries, 5, 12, 4).reshape(-1, 4, 12)[:, :k, 4 * i:4 * i + b.shape[-1]])
        np.testing.assert_array_equal(b, alone)
    # Sobol': a technique's directions over a pixel's 4 samples are one stratified set,
    # each of the k x 4 intervals of its first dimension holding one
    if pattern == "sobol":
        first = blocks[2][:, :, 0].reshape(40, 4 * 2)
        assert all(np.unique(np.floor(row * 8)).size == 8 for row in first)
    # an int count is every block's
    np.testing.assert_array_equal(numbers.draw_blocks(entries, 5, 4, [2, 3], 2)[1],
                                  numbers.draw_blocks(entries, 5, 4, [2, 3], [2, 2])[1])
