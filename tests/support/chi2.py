"""Chi-square goodness-of-fit for direction samplers (the way Mitsuba 3 and pbrt test theirs).

The sphere is cut into equal-area bins (uniform in cos(theta) and phi about an axis), or,
with `warp=c`, into bins uniform in the warped polar coordinate t ~ r / (r + c) with
r = sqrt(1 - cos(theta)) ~ theta / sqrt(2): about half the theta bins then lie within
r < c of the axis, which gives narrow lobes (GGX at low roughness) real power. Observed
counts come from `sample`; expected counts integrate `pdf` over each bin with a midpoint
rule on a finer grid (in the warped coordinate, with its Jacobian). Bins with low
expectation are pooled, and samples the sampler rejects (non-finite or zero directions)
form a bin of their own whose expected share is 1 - integral of pdf.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy import stats


@dataclasses.dataclass
class Chi2Result:
    p_value: float
    statistic: float
    dof: int
    pdf_integral: float
    rejected_fraction: float

    def __str__(self) -> str:
        return (f"p={self.p_value:.4g} chi2={self.statistic:.1f} dof={self.dof} "
                f"integral(pdf)={self.pdf_integral:.5f} rejected={self.rejected_fraction:.4f}")


def frame(axis) -> np.ndarray:
    """Rows t, b, n: an orthonormal basis with n = axis."""
    n = np.asarray(axis, np.float64)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0, 0]) if abs(n[0]) < 0.9 else np.array([0, 1.0, 0])
    t = np.cross(a, n)
    t /= np.linalg.norm(t)
    return np.stack([t, np.cross(n, t), n])


def _theta_coord(z: np.ndarray, warp) -> np.ndarray:
    """Polar coordinate in [0, 1] (0 on the axis) whose uniform bins are the theta bins."""
    if warp is None:
        return (1.0 - z) * 0.5
    r = np.sqrt(np.maximum(1.0 - z, 0.0))
    return (r / (r + warp)) / (np.sqrt(2.0) / (np.sqrt(2.0) + warp))


def _theta_inverse(t: np.ndarray, warp) -> tuple[np.ndarray, np.ndarray]:
    """cos(theta) at coordinate t and |d cos(theta) / dt| (solid angle per dt dphi)."""
    if warp is None:
        return 1.0 - 2.0 * t, np.full_like(t, 2.0)
    tmax = np.sqrt(2.0) / (np.sqrt(2.0) + warp)
    tt = t * tmax
    r = warp * tt / (1.0 - tt)
    return 1.0 - r * r, 2.0 * r * warp / (1.0 - tt) ** 2 * tmax


def bin_index(dirs: np.ndarray, basis: np.ndarray, n_theta: int, n_phi: int,
              warp=None) -> np.ndarray:
    local = dirs @ basis.T
    z = np.clip(local[:, 2], -1.0, 1.0)
    phi = np.arctan2(local[:, 1], local[:, 0]) % (2 * np.pi)
    it = np.clip((_theta_coord(z, warp) * n_theta).astype(np.int64), 0, n_theta - 1)
    ip = np.clip((phi / (2 * np.pi) * n_phi).astype(np.int64), 0, n_phi - 1)
    return it * n_phi + ip


def integrate_pdf_bins(pdf, basis: np.ndarray, n_theta: int, n_phi: int, sub: int = 8,
                       chunk: int = 1 << 18, warp=None) -> np.ndarray:
    """Integral of pdf over each bin (midpoint rule, sub x sub points per bin)."""
    nt, nphi = n_theta * sub, n_phi * sub
    t = (np.arange(nt) + 0.5) / nt
    z, jac = _theta_inverse(t, warp)
    phi = (np.arange(nphi) + 0.5) / nphi * 2 * np.pi
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    r = np.sqrt(np.maximum(0.0, 1 - zz ** 2))
    local = np.stack([r * np.cos(pp), r * np.sin(pp), zz], axis=-1).reshape(-1, 3)
    world = local @ basis
    values = np.concatenate([np.asarray(pdf(world[i:i + chunk]), np.float64).reshape(-1)
                             for i in range(0, len(world), chunk)])
    cell = (jac[:, None] * (2 * np.pi / (nt * nphi))).repeat(nphi, axis=1).reshape(-1)
    values = (values * cell).reshape(n_theta, sub, n_phi, sub)
    return values.sum(axis=(1, 3)).reshape(-1)


def chi2_test(sample, pdf, n_samples: int = 400_000, axis=(0, 0, 1), n_theta: int = 32,
              n_phi: int = 64, seed: int = 1, min_expected: float = 5.0, *, warp=None,
              u_dim: int = 2, sub: int = 8) -> Chi2Result:
    """sample(u: (n, u_dim) float64 in [0,1)) -> (n, 3) unit directions (or NaN/zero to
    reject); pdf(dirs: (m, 3)) -> (m,) solid-angle density. `warp` (> 0) concentrates the
    theta bins near `axis` (see module doc); `sub` sets the integration resolution."""
    rng = np.random.default_rng(seed)
    u = rng.random((n_samples, u_dim))
    dirs = np.asarray(sample(u), np.float64).reshape(-1, 3)
    length = np.linalg.norm(dirs, axis=1)
    ok = np.isfinite(length) & (length > 0.5)
    basis = frame(axis)
    observed = np.bincount(bin_index(dirs[ok] / length[ok, None], basis, n_theta, n_phi, warp),
                           minlength=n_theta * n_phi).astype(np.float64)
    expected_share = integrate_pdf_bins(pdf, basis, n_theta, n_phi, sub=sub, warp=warp)
    integral = float(expected_share.sum())
    observed = np.append(observed, float((~ok).sum()))
    expected = np.append(expected_share, max(0.0, 1.0 - integral)) * n_samples

    # pool low-expectation bins (sorted by expectation) into one
    order = np.argsort(expected)
    cum = np.cumsum(expected[order])
    low = order[cum < min_expected * 4] if cum[-1] > 0 else order
    low = low[expected[low] < min_expected]
    keep = np.ones(len(expected), bool)
    keep[low] = False
    obs_k, exp_k = list(observed[keep]), list(expected[keep])
    if len(low):
        obs_k.append(observed[low].sum())
        exp_k.append(expected[low].sum())
    obs_k, exp_k = np.array(obs_k), np.array(exp_k)
    if (exp_k == 0).any() and (obs_k[exp_k == 0] > 0).any():
        return Chi2Result(0.0, np.inf, len(obs_k) - 1, integral, float((~ok).mean()))
    nz = exp_k > 0
    stat = float((((obs_k - exp_k) ** 2)[nz] / exp_k[nz]).sum())
    dof = int(nz.sum()) - 1
    p = float(stats.chi2.sf(stat, dof)) if dof > 0 else 1.0
    return Chi2Result(p, stat, dof, integral, float((~ok).mean()))
