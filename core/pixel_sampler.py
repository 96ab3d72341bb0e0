"""Per-pixel product importance sampling (claims 21-23).

The environment is resampled onto a small latitude-longitude grid in world space (each
cell's radiance is the mean over a few jittered lookups, so the grid is a downsampled
copy of the map whatever its rotation). For every shading point the product
BRDF(cell centre) x radiance(cell) x solid angle(cell) weights the cells; one is chosen
with probability proportional to its weight and a direction is drawn uniformly in solid
angle inside it. Cost grows with cells x points, which is why regions (claims 6-16)
replace it by precomputed convolutions; this strategy is the method's direct form.
"""
from __future__ import annotations

import numpy as np

from . import brdf
from .color import luminance
from .shading import DirectionSamples

_PREPARE_CHUNK = 2048


class LatLongGrid:
    """An equirectangular grid of cells about world +Z: rows in theta, columns in phi."""

    def __init__(self, width: int):
        self.width = max(4, int(width))
        self.height = max(2, self.width // 2)
        theta = np.linspace(0.0, np.pi, self.height + 1)
        self.z_edges = np.cos(theta)                           # decreasing from +1 to -1
        self.phi_edges = np.linspace(0.0, 2 * np.pi, self.width + 1)
        dz = self.z_edges[:-1] - self.z_edges[1:]
        dphi = 2 * np.pi / self.width
        self.solid_angle = np.repeat(dz * dphi, self.width)    # (P,), sums to 4 pi
        zc = 0.5 * (self.z_edges[:-1] + self.z_edges[1:])
        pc = 0.5 * (self.phi_edges[:-1] + self.phi_edges[1:])
        self.centres = self.directions(np.repeat(zc, self.width), np.tile(pc, self.height))

    @property
    def size(self) -> int:
        return self.width * self.height

    @staticmethod
    def directions(z: np.ndarray, phi: np.ndarray) -> np.ndarray:
        r = np.sqrt(np.clip(1.0 - z * z, 0.0, 1.0))
        return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)

    def cell_of(self, wi: np.ndarray) -> np.ndarray:
        z = np.clip(wi[..., 2], -1.0, 1.0)
        theta = np.arccos(z)
        row = np.clip((theta / np.pi * self.height).astype(np.int64), 0, self.height - 1)
        phi = np.arctan2(wi[..., 1], wi[..., 0]) % (2 * np.pi)
        col = np.clip((phi / (2 * np.pi) * self.width).astype(np.int64), 0, self.width - 1)
        return row * self.width + col

    def sample_in_cell(self, cell: np.ndarray, u: np.ndarray) -> np.ndarray:
        row, col = cell // self.width, cell % self.width
        z0, z1 = self.z_edges[row], self.z_edges[row + 1]
        z = z0 + (z1 - z0) * u[..., 0]
        phi = self.phi_edges[col] + (2 * np.pi / self.width) * u[..., 1]
        return self.directions(z, phi)

    def cell_radiance(self, environment, per_cell: int = 8) -> np.ndarray:
        """Mean radiance (P, 3) of each cell from per_cell^2 stratified lookups."""
        g = (np.arange(per_cell) + 0.5) / per_cell
        uu = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        cells = np.arange(self.size)
        dirs = self.sample_in_cell(cells[:, None], uu[None, :, :])
        return environment.radiance(dirs).astype(np.float64).mean(axis=1)


class PixelTechnique:
    name = "pixel"

    def __init__(self, environment, width: int = 32):
        self.grid = LatLongGrid(width)
        self.env_weight = luminance(self.grid.cell_radiance(environment)) * self.grid.solid_angle

    def prepare(self, points) -> None:
        n = len(points)
        cells = self.grid.centres[None, :, :]
        table = np.empty((n, self.grid.size))
        for a in range(0, n, _PREPARE_CHUNK):
            b = min(n, a + _PREPARE_CHUNK)
            p = points.params.take(slice(a, b))
            lobes = brdf.prepare(p, points.ns[a:b, None, :], points.wo[a:b, None, :])
            f, _ = brdf.eval_pdf_prepared(lobes, cells)
            table[a:b] = luminance(f) * self.env_weight[None, :]
        total = table.sum(axis=1, keepdims=True)
        # a point whose product vanishes everywhere falls back to the solid-angle measure,
        # so the technique stays a valid density (its samples then carry f = 0 or tiny)
        flat = (self.grid.solid_angle / (4 * np.pi))[None, :]
        points.scratch[self] = np.where(total > 0, table / np.where(total > 0, total, 1.0), flat)

    def sample(self, points, u: np.ndarray):
        n = u.shape[0]
        probs = points.scratch[self]   # (n, P) cell probabilities of these points
        cdf = np.cumsum(probs, axis=1)
        cdf[:, -1] = 1.0
        # per point, the first cell whose CDF exceeds u (a count, so the choice depends on
        # nothing but the point's own table: same image for any batch layout)
        cell = (cdf[:, None, :] <= u[..., :1]).sum(axis=-1)
        cell = np.minimum(cell, self.grid.size - 1)
        point = np.arange(n)[:, None]
        wi = self.grid.sample_in_cell(cell, u[..., 1:3])
        pdf = probs[point, cell] / self.grid.solid_angle[cell]
        return DirectionSamples(wi, pdf)

    def pdf(self, points, wi: np.ndarray) -> np.ndarray:
        cell = self.grid.cell_of(wi)
        point = np.arange(wi.shape[0]).reshape((-1,) + (1,) * (wi.ndim - 2))
        return points.scratch[self][point, cell] / self.grid.solid_angle[cell]
