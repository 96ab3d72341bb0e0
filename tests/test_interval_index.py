"""IntervalIndex gives exactly NumPy's binary search answer."""
import numpy as np
import pytest

from tessera.core.interval_index import IntervalIndex


def reference(edges, x):
    return np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)


def tables(rng):
    yield "uniform", np.linspace(0.0, 1.0, 4097)
    yield "cosine rows", -np.cos(np.pi * np.arange(2049) / 2048)       # thin rows at the ends
    mass = rng.random(3000) ** 12 + 1e-9                                  # a sun in a dark sky
    mass[1234] = 1e4
    yield "heavy-tailed cdf", np.concatenate([[0.0], np.cumsum(mass)])
    yield "duplicate edges", np.sort(np.round(rng.random(500), 2))
    yield "one interval", np.array([2.0, 5.0])
    yield "tiny span", 1.0 + np.arange(65) * np.finfo(float).eps


@pytest.mark.parametrize("case", range(6))
def test_locate_matches_binary_search(case):
    rng = np.random.default_rng(case)
    name, edges = list(tables(rng))[case]
    lo, hi = edges[0], edges[-1]
    span = hi - lo
    x = np.concatenate([
        lo + rng.random(20000) * span,                    # inside
        edges, np.nextafter(edges, -np.inf), np.nextafter(edges, np.inf),   # on and beside edges
        [lo - span, hi + span, -np.inf, np.inf],          # outside
    ])
    got = IntervalIndex(edges).locate(x)
    np.testing.assert_array_equal(got, reference(edges, x), err_msg=name)


def test_locate_keeps_shape_and_nan_stays_in_range():
    edges = np.linspace(0.0, 1.0, 11)
    x = np.array([[0.05, np.nan], [0.95, 0.5]])
    got = IntervalIndex(edges).locate(x)
    assert got.shape == (2, 2)
    assert got[0, 0] == 0 and got[1, 0] == 9 and got[1, 1] == 5
    assert 0 <= got[0, 1] <= 9
