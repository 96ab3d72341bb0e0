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


def test_xyz_reductions_equal_numpys_bit_for_bit():
    # the component forms replace NumPy reductions over the xyz axis in the hot path:
    # the same values, zero signs included, for any leading shape, zeros, -0.0, NaN, inf,
    # subnormals and huge values
    rng = np.random.default_rng(8)
    v = rng.normal(size=(6000, 3)) * 10.0 ** rng.uniform(-310, 300, (6000, 3))
    special = np.array([0.0, -0.0, np.nan, np.inf, -np.inf, 5e-324, 1e308, -1.0])
    v[:512] = special[rng.integers(0, special.size, (512, 3))]
    v[512:1024] = np.where(rng.random((512, 3)) < 0.5, -0.0, v[512:1024])
    w = rng.normal(size=v.shape)
    w[:256] = special[rng.integers(0, special.size, (256, 3))]

    def same(a, b):     # equal, and zeros of the same sign (a NaN's sign may differ)
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(np.signbit(a) & ~np.isnan(a), np.signbit(b) & ~np.isnan(b))
    with np.errstate(all="ignore"):
        for shape in [(6000, 3), (1000, 6, 3), (3,)]:
            a, b = v[:int(np.prod(shape)) // 3].reshape(shape), w[:int(np.prod(shape)) // 3].reshape(shape)
            same(frames.norm3(a), np.linalg.norm(a, axis=-1))
            same(frames.dot3(a, b), (a * b).sum(axis=-1))
            same(frames.any3(a), a.any(axis=-1))
            same(frames.any3(a > 0), (a > 0).any(axis=-1))
            same(frames.finite3(a), np.isfinite(a).all(axis=-1))
            np.testing.assert_array_equal(frames.max3(a), a.max(axis=-1))
            np.testing.assert_array_equal(frames.min3(a), a.min(axis=-1))
        bary = rng.random((2000, 3))
        bary[:100] = 0.0
        corners = v[:6000].reshape(2000, 3, 3)
        same(frames.weighted_corners(bary, corners), (bary[:, :, None] * corners).sum(axis=1))
        corners32 = np.where(np.isfinite(corners), corners, 0.0).astype(np.float32).astype(np.float64)
        same(frames.weighted_corners(bary, corners32), (bary[:, :, None] * corners32).sum(axis=1))


def test_det_and_inverse3_match_lapack_and_flag_singular_matrices():
    # the export's transforms, inverted without LAPACK (whose calls woke OpenBLAS's threads)
    from tessera.core.frames import det_and_inverse3
    rng = np.random.default_rng(4)
    m = rng.normal(size=(200, 3, 3)) * 10.0 ** rng.integers(-4, 5, (200, 1, 1))
    m[0] = np.diag([1.0, -2.0, 3.0])                      # a mirror
    m[1] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]   # singular
    det, inverse = det_and_inverse3(m)
    np.testing.assert_allclose(det[2:], np.linalg.det(m[2:]), rtol=1e-9)
    np.testing.assert_allclose(inverse[2:], np.linalg.inv(m[2:]), rtol=1e-7,
                               atol=1e-9 * np.abs(np.linalg.inv(m[2:])).max())
    assert det[0] == -6.0 and det[1] == 0.0 and not np.isfinite(inverse[1]).all()
    np.testing.assert_allclose(inverse[0], np.diag([1.0, -0.5, 1 / 3]))
