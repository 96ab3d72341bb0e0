"""Small vector helpers shared by the shading code: safe normalisation, reflection, ONBs.

All functions broadcast over leading dimensions; vectors live on the last axis (..., 3).
"""
from __future__ import annotations

import numpy as np


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot product over the last axis, keeping broadcasting (..., 3) x (..., 3) -> (...)."""
    return np.einsum("...i,...i->...", *np.broadcast_arrays(a, b))


# Reductions over the xyz axis as component operations: several times faster than a NumPy
# reduction over a length-3 axis, and the same values. (NumPy's sum and norm add left to
# right from +0.0, which the `0.0 +` below repeats: a sum of -0.0s stays +0.0; max, min,
# any and all do not depend on the order.)

def norm3(v: np.ndarray) -> np.ndarray:
    """np.linalg.norm(v, axis=-1), the same rounding."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return np.sqrt(x * x + y * y + z * z)


def weighted_corners(w: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(w[..., :, None] * corners).sum(axis=-2) for three corners (..., 3, 3), the same
    rounding: a barycentric interpolation."""
    return (0.0 + w[..., 0:1] * corners[..., 0, :] + w[..., 1:2] * corners[..., 1, :]
            + w[..., 2:3] * corners[..., 2, :])


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(a * b).sum(axis=-1), the same rounding (dot's einsum rounds differently)."""
    return 0.0 + a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def any3(v: np.ndarray) -> np.ndarray:
    """v.any(axis=-1): a non-zero (or NaN) component."""
    return (v[..., 0] != 0) | (v[..., 1] != 0) | (v[..., 2] != 0)


def finite3(v: np.ndarray) -> np.ndarray:
    """np.isfinite(v).all(axis=-1)."""
    return np.isfinite(v[..., 0]) & np.isfinite(v[..., 1]) & np.isfinite(v[..., 2])


def max3(v: np.ndarray) -> np.ndarray:
    """v.max(axis=-1) (NaN propagates; of a +0.0 and a -0.0 either may come out)."""
    return np.maximum(np.maximum(v[..., 0], v[..., 1]), v[..., 2])


def min3(v: np.ndarray) -> np.ndarray:
    """v.min(axis=-1) (NaN propagates; of a +0.0 and a -0.0 either may come out)."""
    return np.minimum(np.minimum(v[..., 0], v[..., 1]), v[..., 2])


def det_and_inverse3(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(det (...,), inverse (..., 3, 3)) of 3 x 3 matrices m (..., 3, 3), by cross
    products (the inverse's columns are the rows' pairwise crosses over det): no LAPACK
    call, each of which woke OpenBLAS's threads to spin beside the render's. Singular
    matrices give a non-finite inverse."""
    r0, r1, r2 = m[..., 0, :], m[..., 1, :], m[..., 2, :]
    c0, c1, c2 = np.cross(r1, r2), np.cross(r2, r0), np.cross(r0, r1)
    det = dot3(r0, c0)
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = np.stack([c0, c1, c2], axis=-1) / det[..., None, None]
    return det, inverse


def safe_normalize(v: np.ndarray, fallback=(0.0, 0.0, 1.0)) -> np.ndarray:
    """v / |v|; zero or non-finite vectors become `fallback` (no NaN ever comes out)."""
    v = np.asarray(v, np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        length = norm3(v)
    # the common case, every length finite and not tiny: the plain division, which is what
    # the general path below computes for such vectors, without its masks (a NaN length
    # fails both comparisons)
    if length.size and length.min() >= 1e-150 and length.max() < np.inf:
        return v / length[..., None]
    with np.errstate(over="ignore", invalid="ignore"):
        # the squared length overflows for huge vectors and underflows for tiny ones:
        # rescale just those by their largest component (any finite non-zero v has a direction)
        odd = ((np.isinf(length) | (length < 1e-150)) & np.isfinite(v).all(axis=-1)
               & (v != 0).any(axis=-1))
        if np.any(odd):
            v = np.where(odd[..., None], v / np.abs(v).max(axis=-1, keepdims=True), v)
            length = norm3(v)
    ok = np.isfinite(length) & (length > 0)
    out = v / np.where(ok, length, 1.0)[..., None]
    return np.where(ok[..., None], out, np.asarray(fallback, np.float64))


def reflect(wo: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Mirror direction of wo (pointing away from the surface) about n: 2 (wo.n) n - wo."""
    wo = np.asarray(wo, np.float64)
    n = np.asarray(n, np.float64)
    return 2.0 * dot(wo, n)[..., None] * n - wo


def frame_from_normal(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangent t and bitangent b with (t, b, n) right-handed orthonormal, for unit n.

    Branchless construction of Duff et al. 2017 ("Building an Orthonormal Basis,
    Revisited", JCGT 6(1)); continuous except across n.z = 0 where the sign flips.
    """
    n = np.asarray(n, np.float64)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    # copysign keeps the z = -0.0 case on the -1 branch, where the formula stays finite
    s = np.copysign(1.0, z)
    a = -1.0 / (s + z)
    c = x * y * a
    t = np.stack([1.0 + s * x * x * a, s * c, -s * x], axis=-1)
    b = np.stack([c, s + y * y * a, -y], axis=-1)
    return t, b


def to_local(v: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """World vector -> coordinates in the frame (t, b, n)."""
    return np.stack([dot(v, t), dot(v, b), dot(v, n)], axis=-1)


def to_world(v_local: np.ndarray, t: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Coordinates in the frame (t, b, n) -> world vector."""
    return v_local[..., 0:1] * t + v_local[..., 1:2] * b + v_local[..., 2:3] * n


def valid_specular_normal(ng: np.ndarray, wi: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Cycles' ensure_valid_specular_reflection: n raised toward ng just enough that the
    mirror reflection of the view wi (unit, on ng's side) leaves the surface."""
    with np.errstate(all="ignore"):
        iz = dot(wi, ng)
        r = 2.0 * dot(n, wi)[..., None] * n - wi
        threshold = np.minimum(0.9 * iz, 0.01)
        fine = dot(ng, r) >= threshold
        x = safe_normalize(n - dot(n, ng)[..., None] * ng)
        x = np.where((np.abs(x).sum(-1) > 0)[..., None], x, n)
        ix = dot(wi, x)
        a = ix * ix + iz * iz
        b = 2.0 * (a + iz * threshold)
        c = (threshold + iz) ** 2
        root = np.sqrt(np.maximum(b * b - 4.0 * a * c, 0.0))
        nz2 = np.where(ix < 0, 0.25 * (b + root), 0.25 * (b - root)) / np.where(a > 0, a, 1.0)
        nx, nz = np.sqrt(np.maximum(1.0 - nz2, 0.0)), np.sqrt(np.maximum(nz2, 0.0))
        raised = nx[..., None] * x + nz[..., None] * ng
    return np.where((fine | ~np.isfinite(nz2))[..., None], n, raised)
