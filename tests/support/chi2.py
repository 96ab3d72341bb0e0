"""Chi-square goodness-of-fit of a sampler against its density: the one tool of every sampler test.

Modelled on Mitsuba 3's chi2 tool (python/mitsuba/chi2.py):

* a *domain* cuts the sample space into bins: `bin_of(samples)` places samples in bins (-1: the
  sample is rejected) and `integrate(pdf)` gives each bin's expected share, the integral of the
  pdf over the bin, or exact probabilities the caller knows;
* `ChiSquareTest` draws `n_samples` samples from `sample(u)`, counts them per bin and compares the
  counts with n_samples x share. Samples a domain cannot place (not finite, zero directions,
  outside the square) count in one more bin, "rejected", expected 1 - integral(pdf): a sampler
  may fail exactly where its density does not reach (a delta lobe, reflections below the horizon);
* bins expecting fewer than `min_expected` (5) samples are pooled, smallest first, into cells that
  each expect at least that many, as the chi-square approximation needs;
* `check(significance, test_count)` compares the p-value with the Sidak-corrected level
  1 - (1 - significance)^(1 / test_count) and on failure raises an AssertionError that explains
  itself: the worst cells (observed vs expected, their share of chi2) and three PNG images, the
  observed and the expected histogram on one scale and the residual, in a folder it names.

Domains: `SphericalBins` (cos theta x phi about an axis, optionally warped toward the axis for
narrow lobes, with break points that make the integral of a piecewise-constant density exact),
`DiscreteBins` (exact probabilities, e.g. a tessellation's triangles) and `UnitSquareBins`.
"""
from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np
from scipy import stats

WORST_CELLS = 8          # cells listed by a failure's message
IMAGE_SIZE = 512         # histograms are scaled up (nearest) to about this many pixels across


def sidak(significance: float, test_count: int = 1) -> float:
    """Level for each of `test_count` tests so that all of them pass a correct sampler with
    probability 1 - significance."""
    if test_count == 1:
        return significance
    return 1.0 - (1.0 - significance) ** (1.0 / test_count)


def frame(axis) -> np.ndarray:
    """Rows t, b, n: a right-handed orthonormal basis with n = axis (the identity for +Z; Duff et
    al. 2017's branchless construction)."""
    n = np.asarray(axis, np.float64)
    n = n / np.linalg.norm(n)
    s = 1.0 if n[2] >= 0 else -1.0
    a = -1.0 / (s + n[2])
    k = n[0] * n[1] * a
    return np.array([[1.0 + s * n[0] * n[0] * a, s * k, -s * n[0]],
                     [k, s + n[1] * n[1] * a, -n[1]], n])


def _fmt(v) -> str:
    return "(" + ", ".join(f"{x:+.3f}" for x in np.asarray(v, np.float64)) + ")"


# -- domains ---------------------------------------------------------------------------------
def _theta_coord(z, warp) -> np.ndarray:
    """Polar coordinate in [0, 1] (0 on the axis) whose uniform bins are the theta bins."""
    z = np.asarray(z, np.float64)
    if warp is None:
        return (1.0 - z) * 0.5
    r = np.sqrt(np.maximum(1.0 - z, 0.0))
    return (r / (r + warp)) / (np.sqrt(2.0) / (np.sqrt(2.0) + warp))


def _theta_inverse(t, warp) -> tuple[np.ndarray, np.ndarray]:
    """cos(theta) at coordinate t and |d cos(theta) / dt| (solid angle per dt dphi)."""
    t = np.asarray(t, np.float64)
    if warp is None:
        return 1.0 - 2.0 * t, np.full_like(t, 2.0)
    tmax = np.sqrt(2.0) / (np.sqrt(2.0) + warp)
    tt = t * tmax
    r = warp * tt / (1.0 - tt)
    return 1.0 - r * r, 2.0 * r * warp / (1.0 - tt) ** 2 * tmax


def _nodes(n: int, sub: int, breaks) -> np.ndarray:
    """Integration nodes in [0, 1]: every bin cut into `sub` pieces, and cut at the breaks."""
    b = np.clip(np.asarray(breaks, np.float64).reshape(-1), 0.0, 1.0)
    return np.unique(np.concatenate([np.linspace(0.0, 1.0, n * sub + 1), b]))


class SphericalBins:
    """n_theta x n_phi bins of directions in (cos theta, phi) about `axis` (phi measured in
    `frame(axis)`, so about +Z it is the usual azimuth atan2(y, x)).

    Without `warp` the bins have equal solid angle. With `warp` = c > 0 they are uniform in
    t ~ r / (r + c), r = sqrt(1 - cos theta) ~ theta / sqrt(2): about half the theta bins then lie
    within r < c of the axis, so a narrow lobe about the axis (GGX at low roughness) falls on
    many bins. The pdf is integrated over each bin with the midpoint rule on `sub` x `sub` pieces
    (in t and phi, with the Jacobian). `z_breaks` (cos theta) and `phi_breaks` (radians about the
    axis) cut the pieces further: a density that is constant between breaks (an environment
    sampler's lat-long cells) is then integrated exactly, already with sub=1 (without warp)."""

    exact = False
    flip_rows = False
    layout = "rows: theta from the axis (top) to its antipode; columns: phi from 0 to 360 degrees"

    def __init__(self, axis=(0, 0, 1), n_theta: int = 32, n_phi: int = 64, *, warp=None,
                 sub: int = 8, z_breaks=(), phi_breaks=()):
        self.axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
        self.basis = frame(self.axis)
        self.n_theta, self.n_phi, self.warp, self.sub = int(n_theta), int(n_phi), warp, int(sub)
        self.shape = (self.n_theta, self.n_phi)
        self.size = self.n_theta * self.n_phi
        self._t_nodes = _nodes(self.n_theta, self.sub, _theta_coord(np.clip(z_breaks, -1, 1), warp))
        self._p_nodes = _nodes(self.n_phi, self.sub,
                               np.mod(np.asarray(phi_breaks, np.float64), 2 * np.pi) / (2 * np.pi))

    def __str__(self) -> str:
        kind = f"warped toward the axis (c = {self.warp:g})" if self.warp else "equal-area"
        return f"{self.n_theta} x {self.n_phi} {kind} (cos theta, phi) bins about {_fmt(self.axis)}"

    def bin_of(self, samples) -> np.ndarray:
        d = np.asarray(samples, np.float64).reshape(-1, 3)
        length = np.linalg.norm(d, axis=1)
        ok = np.isfinite(length) & (length > 0.5)
        local = (d[ok] / length[ok, None]) @ self.basis.T
        phi = np.arctan2(local[:, 1], local[:, 0]) % (2 * np.pi)
        it = np.clip((_theta_coord(np.clip(local[:, 2], -1.0, 1.0), self.warp) * self.n_theta)
                     .astype(np.int64), 0, self.n_theta - 1)
        ip = np.clip((phi / (2 * np.pi) * self.n_phi).astype(np.int64), 0, self.n_phi - 1)
        index = np.full(len(d), -1, np.int64)
        index[ok] = it * self.n_phi + ip
        return index

    def integrate(self, pdf, chunk: int = 1 << 18) -> np.ndarray:
        """Integral of pdf(dirs (m, 3)) -> (m,) over each bin (the bins' expected shares)."""
        tn, pn = self._t_nodes, self._p_nodes
        tm, pm = 0.5 * (tn[1:] + tn[:-1]), 0.5 * (pn[1:] + pn[:-1])
        z, jac = _theta_inverse(tm, self.warp)
        weight_t = jac * np.diff(tn)
        weight_p = np.diff(pn) * 2 * np.pi
        row = np.minimum((tm * self.n_theta).astype(np.int64), self.n_theta - 1)
        col = np.minimum((pm * self.n_phi).astype(np.int64), self.n_phi - 1)
        col_start = np.searchsorted(col, np.arange(self.n_phi))
        r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
        cp, sp = np.cos(2 * np.pi * pm), np.sin(2 * np.pi * pm)
        out = np.zeros((self.n_theta, self.n_phi))
        step = max(1, chunk // len(pm))
        for a in range(0, len(tm), step):
            s = slice(a, a + step)
            local = np.stack(np.broadcast_arrays(r[s, None] * cp, r[s, None] * sp, z[s, None]), -1)
            values = np.asarray(pdf(local.reshape(-1, 3) @ self.basis), np.float64)
            values = values.reshape(len(local), len(pm)) * weight_p
            np.add.at(out, row[s], np.add.reduceat(values, col_start, axis=1) * weight_t[s, None])
        return out.reshape(-1)

    def describe(self, i: int) -> str:
        it, ip = divmod(int(i), self.n_phi)
        t = np.array([it, it + 0.5, it + 1.0]) / self.n_theta
        (z_top, z_mid, z_bottom), _ = _theta_inverse(t, self.warp)
        phi = (ip + np.array([0.0, 0.5, 1.0])) / self.n_phi * 2 * np.pi
        r = math.sqrt(max(0.0, 1.0 - z_mid * z_mid))
        centre = np.array([r * math.cos(phi[1]), r * math.sin(phi[1]), z_mid]) @ self.basis
        return (f"bin (theta {it}, phi {ip}): cos theta {z_bottom:.4f}..{z_top:.4f}, "
                f"phi {math.degrees(phi[0]):.1f}..{math.degrees(phi[2]):.1f} deg, "
                f"centre {_fmt(centre)}")


class DiscreteBins:
    """Bins with exact expectations: bin i holds a sample with probability `probabilities[i]`
    (they sum to at most 1; the rest is the rejected share). `locate(samples) -> bin indices`
    places the samples (a tessellation's point location, say); without it the samples are the
    bin indices. Samples that are not finite, or that fall outside [0, len), are rejected. As the
    expectations are exact, a sample in a bin of probability 0 fails the test by itself."""

    exact = True
    flip_rows = False

    def __init__(self, probabilities, locate=None, *, shape=None, labels=None):
        p = np.asarray(probabilities, np.float64).reshape(-1)
        if not (np.isfinite(p).all() and (p >= 0).all()):
            raise ValueError("probabilities must be finite and non-negative")
        self.probabilities, self.locate, self.labels = p, locate, labels
        self.size = len(p)
        width = math.ceil(math.sqrt(self.size))
        self.shape = tuple(shape) if shape is not None else (math.ceil(self.size / width), width)
        self.layout = f"bins in reading order, {self.shape[1]} to a row"

    def __str__(self) -> str:
        return f"{self.size} bins of exact probability"

    def bin_of(self, samples) -> np.ndarray:
        s = np.asarray(samples)
        if self.locate is None:
            index = np.where(np.isfinite(s), s, -1).astype(np.int64).reshape(-1)
        else:
            ok = np.isfinite(s.reshape(len(s), -1)).all(axis=1)
            if ok.all():
                index = np.asarray(self.locate(s), np.int64).reshape(-1)
            else:
                index = np.full(len(s), -1, np.int64)
                if ok.any():
                    index[ok] = np.asarray(self.locate(s[ok]), np.int64).reshape(-1)
        index[(index < 0) | (index >= self.size)] = -1
        return index

    def integrate(self, pdf=None) -> np.ndarray:
        if pdf is not None:
            raise TypeError("DiscreteBins carry their own probabilities: give no pdf")
        return self.probabilities.copy()

    def describe(self, i: int) -> str:
        label = f" {self.labels[i]}" if self.labels is not None else ""
        return f"bin {int(i)}{label} (p = {self.probabilities[i]:.4g})"


class UnitSquareBins:
    """nx x ny bins of the unit square for samples (n, 2); `pdf(points (m, 2)) -> (m,)` is
    integrated with the midpoint rule on `sub` x `sub` points per bin. Samples outside [0, 1]^2
    or not finite are rejected."""

    exact = False
    flip_rows = True          # images show y upward
    layout = "x to the right, y upward"

    def __init__(self, nx: int = 16, ny: int | None = None, *, sub: int = 4):
        self.nx, self.ny, self.sub = int(nx), int(ny or nx), int(sub)
        self.shape = (self.ny, self.nx)
        self.size = self.nx * self.ny

    def __str__(self) -> str:
        return f"{self.nx} x {self.ny} bins of the unit square"

    def bin_of(self, samples) -> np.ndarray:
        p = np.asarray(samples, np.float64).reshape(-1, 2)
        ok = (np.isfinite(p) & (p >= 0.0) & (p <= 1.0)).all(axis=1)
        ix = np.clip((p[ok, 0] * self.nx).astype(np.int64), 0, self.nx - 1)
        iy = np.clip((p[ok, 1] * self.ny).astype(np.int64), 0, self.ny - 1)
        index = np.full(len(p), -1, np.int64)
        index[ok] = iy * self.nx + ix
        return index

    def integrate(self, pdf) -> np.ndarray:
        mx, my = self.nx * self.sub, self.ny * self.sub
        x, y = np.meshgrid((np.arange(mx) + 0.5) / mx, (np.arange(my) + 0.5) / my)
        values = np.asarray(pdf(np.stack([x.ravel(), y.ravel()], -1)), np.float64)
        values = values.reshape(self.ny, self.sub, self.nx, self.sub).sum(axis=(1, 3))
        return values.reshape(-1) / (mx * my)

    def describe(self, i: int) -> str:
        iy, ix = divmod(int(i), self.nx)
        return (f"bin (x {ix}, y {iy}): x {ix / self.nx:.4f}..{(ix + 1) / self.nx:.4f}, "
                f"y {iy / self.ny:.4f}..{(iy + 1) / self.ny:.4f}")


# -- the test -----------------------------------------------------------------------------------
def pool_cells(observed: np.ndarray, expected: np.ndarray, threshold: float) -> list[np.ndarray]:
    """The chi-square test's cells, as arrays of bin ids. A bin expecting `threshold` samples or
    more is a cell of its own; the others, in order of increasing expectation, are pooled into
    cells that each expect `threshold` (a remainder joins the last pool, or else the smallest
    bin that stands alone). Bins expecting nothing and holding nothing are in no cell."""
    live = np.nonzero((expected > 0) | (observed > 0))[0]
    low = live[expected[live] < threshold]
    low = low[np.argsort(expected[low], kind="stable")]
    cells = [np.array([i]) for i in live[expected[live] >= threshold]]
    pools, current, total = [], [], 0.0
    for i in low:
        current.append(i)
        total += expected[i]
        if total >= threshold:
            pools.append(current)
            current, total = [], 0.0
    if current:
        if pools:
            pools[-1].extend(current)
        elif cells:
            j = int(np.argmin([expected[c[0]] for c in cells]))
            cells[j] = np.concatenate([cells[j], current])
        else:
            pools.append(current)
    return cells + [np.array(p) for p in pools]


def _default_name() -> str:
    current = os.environ.get("PYTEST_CURRENT_TEST", "chi2")
    current = current.split("::")[-1].rsplit(" (", 1)[0]
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", current).strip("_")[:120] or "chi2"


def _write_png(path: Path, rgb: np.ndarray) -> None:
    import OpenImageIO as oiio
    pixels = np.ascontiguousarray((np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))
    h, w = pixels.shape[:2]
    buf = oiio.ImageBuf(oiio.ImageSpec(w, h, 3, oiio.UINT8))
    buf.set_pixels(oiio.ROI(), pixels)
    if not buf.write(str(path)):
        raise OSError(buf.geterror())


class ChiSquareTest:
    """Chi-square test of `sample` against its density on `domain`.

    sample(u: (n_samples, u_dim) uniform in [0, 1)) -> the samples the domain places ((n, 3)
    directions, (n, 2) points, or whatever `DiscreteBins.locate` takes); an array instead of a
    function is taken as the samples themselves. pdf(samples) -> density (none for DiscreteBins).
    `run()` computes the statistic; `check()` also asserts the fit. Afterwards: observed and
    expected (per bin), rejected (count) and expected_rejected, cells (pooled bin ids, the
    rejected bin being id domain.size), statistic, dof, p_value, pdf_integral, rejected_fraction.
    """

    def __init__(self, domain, sample, pdf=None, *, n_samples: int = 400_000, u_dim: int = 2,
                 seed: int = 1, min_expected: float = 5.0, name: str | None = None):
        self.domain, self.sample, self.pdf = domain, sample, pdf
        self.n_samples = len(sample) if isinstance(sample, np.ndarray) else int(n_samples)
        self.u_dim, self.seed, self.min_expected = u_dim, seed, min_expected
        self.name = name or _default_name()
        self.p_value = None

    # -- statistics
    def run(self) -> "ChiSquareTest":
        if self.p_value is not None:
            return self
        d, n = self.domain, self.n_samples
        if self.pdf is None and not d.exact:
            raise TypeError(f"{type(d).__name__} integrates a pdf: give one")
        if callable(self.sample):
            samples = self.sample(np.random.default_rng(self.seed).random((n, self.u_dim)))
        else:
            samples = self.sample
        index = d.bin_of(samples)
        if len(index) != n:
            raise ValueError(f"{len(index)} samples for {n} uniform points")
        self.observed = np.bincount(index[index >= 0], minlength=d.size).astype(np.float64)
        self.rejected = float((index < 0).sum())
        share = np.asarray(d.integrate() if self.pdf is None else d.integrate(self.pdf), np.float64)
        self.pdf_integral = float(share.sum())
        self.expected = share * n
        self.expected_rejected = max(0.0, 1.0 - self.pdf_integral) * n
        obs = np.append(self.observed, self.rejected)
        exp = np.append(self.expected, self.expected_rejected)
        # exact expectations: a sample where there can be none fails the test by itself
        self.impossible = np.nonzero((exp <= 0) & (obs > 0))[0] if d.exact else np.zeros(0, int)
        self.cells = pool_cells(obs, exp, self.min_expected)
        self.cell_observed = np.array([obs[c].sum() for c in self.cells])
        self.cell_expected = np.array([exp[c].sum() for c in self.cells])
        with np.errstate(divide="ignore", invalid="ignore"):
            self.contribution = np.where(
                self.cell_expected > 0,
                (self.cell_observed - self.cell_expected) ** 2 / self.cell_expected,
                np.where(self.cell_observed > 0, np.inf, 0.0))
        self.statistic = float(self.contribution.sum()) if not len(self.impossible) else np.inf
        self.dof = len(self.cells) - 1
        self.p_value = float(stats.chi2.sf(self.statistic, self.dof)) if self.dof > 0 else np.nan
        return self

    @property
    def rejected_fraction(self) -> float:
        return self.run().rejected / self.n_samples

    def __str__(self) -> str:
        self.run()
        return (f"{self.name}: p={self.p_value:.4g} chi2={self.statistic:.1f} dof={self.dof} "
                f"samples={self.n_samples} integral(pdf)={self.pdf_integral:.6f} "
                f"rejected={self.rejected_fraction:.5f} (expected "
                f"{self.expected_rejected / self.n_samples:.5f})")

    def check(self, significance: float = 0.01, test_count: int = 1,
              out_dir=None) -> "ChiSquareTest":
        """Assert that the samples follow the pdf: p-value above sidak(significance, test_count).
        A failure's message explains it and names the images written to `out_dir` (a fresh
        temporary folder if none is given; tests pass pytest's tmp_path)."""
        self.run()
        level = sidak(significance, test_count)
        if not self.p_value > level:
            raise AssertionError(self.explain(level, out_dir, significance, test_count))
        return self

    # -- explanation
    def _count(self, i: int) -> float:
        return self.rejected if i == self.domain.size else float(self.observed[i])

    def _cell_text(self, cell: np.ndarray) -> str:
        size = self.domain.size
        if len(cell) == 1:
            i = int(cell[0])
            return "rejected samples (no bin takes them)" if i == size else self.domain.describe(i)
        ids = ", ".join("rejected" if i == size else str(int(i)) for i in cell[:6])
        return f"pool of {len(cell)} low-expectation bins ({ids}{', ...' if len(cell) > 6 else ''})"

    def explain(self, level: float | None = None, out_dir=None, significance=None,
                test_count: int = 1) -> str:
        """Why the samples do not fit: the summary, the worst cells, the images' paths."""
        self.run()
        level = 0.01 if level is None else level
        corrected = (f" (significance {significance:g} over {test_count} tests, Sidak)"
                     if test_count > 1 else "")
        lines = [f"chi-square test {self.name!r}: samples do not follow the pdf: "
                 f"p = {self.p_value:.3g}, level {level:.3g}{corrected}",
                 f"  {self.domain}; {self.n_samples} samples, chi2 = {self.statistic:.1f} on "
                 f"{self.dof} dof; integral(pdf) = {self.pdf_integral:.6f}; rejected "
                 f"{self.rejected:.0f} vs {self.expected_rejected:.1f} expected"]
        if self.dof < 1:
            lines.append("  fewer than two cells: the test needs more bins or more samples")
        if len(self.impossible):
            shown = ", ".join(f"{self._cell_text(np.array([i]))}: {self._count(i):.0f}"
                              for i in self.impossible[:5])
            lines.append(f"  {len(self.impossible)} bins of probability 0 hold samples: {shown}")
        pooled = [c for c in self.cells if len(c) > 1]
        if pooled:
            lines.append(f"  {sum(len(c) for c in pooled)} bins expecting fewer than "
                         f"{self.min_expected:g} samples pooled into {len(pooled)} cells")
        total = self.statistic
        lines.append("  worst cells: observed vs expected, (o - e) / sqrt(e), share of chi2:")
        for k in np.argsort(-self.contribution, kind="stable")[:WORST_CELLS]:
            o, e, c = self.cell_observed[k], self.cell_expected[k], self.contribution[k]
            z = (o - e) / math.sqrt(e) if e > 0 else math.inf
            share = (f"{c / total:6.1%}" if 0 < total < math.inf
                     else "   inf" if c == math.inf else "     -")
            lines.append(f"    {o:9.0f} vs {e:11.1f}  {z:+8.1f}  {share}  "
                         f"{self._cell_text(self.cells[k])}")
        try:
            paths = self.write_images(out_dir)
            lines.append(f"  histograms ({self.domain.layout}; observed and expected on one scale, "
                         f"brightness ~ sqrt(count); residual red where samples are too many, "
                         f"blue where too few):")
            lines += [f"    {kind}: {path}" for kind, path in paths.items()]
        except Exception as error:        # the statistics above must reach the reader regardless
            lines.append(f"  (histogram images not written: {error!r})")
        return "\n".join(lines)

    def _grid(self, values: np.ndarray) -> np.ndarray:
        rows, cols = self.domain.shape
        grid = np.full(rows * cols, np.nan)
        grid[:len(values)] = values
        grid = grid.reshape(rows, cols)
        return grid[::-1] if self.domain.flip_rows else grid

    def write_images(self, out_dir=None) -> dict[str, Path]:
        """PNGs of the observed and expected histograms (one scale) and of the residual."""
        self.run()
        folder = Path(out_dir) if out_dir is not None else Path(tempfile.mkdtemp(prefix="chi2-"))
        folder.mkdir(parents=True, exist_ok=True)
        stem, k = self.name, 1
        while any((folder / f"{stem}-{kind}.png").exists() for kind in ("observed", "expected")):
            k += 1
            stem = f"{self.name}-{k}"
        obs, exp = self._grid(self.observed), self._grid(self.expected)
        pad = np.isnan(obs)
        scale = max(np.nanmax(obs), np.nanmax(exp), 1e-300)
        with np.errstate(invalid="ignore", divide="ignore"):
            z = (obs - exp) / np.sqrt(np.maximum(exp, 1.0))
        z_full = max(3.0, float(np.nanmax(np.abs(np.where(np.isfinite(z), z, 0.0)))))
        images = {
            "observed": np.repeat(np.sqrt(np.clip(obs / scale, 0, 1))[..., None], 3, -1),
            "expected": np.repeat(np.sqrt(np.clip(exp / scale, 0, 1))[..., None], 3, -1),
            "residual": np.stack([np.clip(z / z_full, 0, 1), np.zeros_like(z),
                                  np.clip(-z / z_full, 0, 1)], -1),
        }
        f = max(1, IMAGE_SIZE // max(self.domain.shape))
        paths = {}
        for kind, rgb in images.items():
            rgb = np.where(pad[..., None], (0.0, 0.25, 0.0), np.nan_to_num(rgb))   # padding green
            path = folder / f"{stem}-{kind}.png"
            _write_png(path, np.repeat(np.repeat(rgb, f, axis=0), f, axis=1))
            paths[kind] = path
        return paths
