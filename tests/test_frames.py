"""core/frames.py: safe normalisation."""
import numpy as np

from tessera.core import frames


def test_safe_normalize_fast_path_equals_the_general_path():
    # a batch of ordinary vectors takes the plain division; one odd vector (zero, tiny,
    # huge, non-finite) sends the whole batch through the general path: the ordinary
    # vectors' results must not depend on which path they took
    rng = np.random.default_rng(7)
    v = rng.normal(size=(5000, 3)) * 10.0 ** rng.uniform(-140, 140, (5000, 1))
    v[:3] = [[1e-150, 0, 0], [0, 3e-151, 1e-150], [1e150, 1e150, 0]]
    fast = frames.safe_normalize(v)
    for odd in ([0.0, 0.0, 0.0], [1e-300, 0, 0], [1e300, 1e300, 0], [np.nan, 0, 1], [np.inf, 0, 0]):
        general = frames.safe_normalize(np.concatenate([v, [odd]]))
        np.testing.assert_array_equal(general[:-1], fast)
        assert np.isfinite(general).all()
    np.testing.assert_array_equal(frames.safe_normalize(v.reshape(100, 50, 3)), fast.reshape(100, 50, 3))
    np.testing.assert_array_equal(frames.safe_normalize(v[7]), fast[7])
    np.testing.assert_allclose(np.linalg.norm(fast, axis=-1), 1.0, rtol=1e-15)
    # the general path's own cases: zero and non-finite give the fallback, tiny is rescaled
    out = frames.safe_normalize([[0.0, 0, 0], [0, -1e-300, 0], [np.nan, 1, 0]], fallback=(1.0, 0, 0))
    np.testing.assert_array_equal(out, [[1, 0, 0], [0, -1, 0], [1, 0, 0]])
    assert frames.safe_normalize(np.zeros((0, 3))).shape == (0, 3)
