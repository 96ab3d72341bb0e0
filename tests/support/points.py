"""Shading points and direction samplers built from them, for the sampler tests."""
from __future__ import annotations

import numpy as np

from tessera.core import brdf
from tessera.core.shading import ShadingPoints


def one_point(kind, rough, n, wo, count=1, *, position=(0.0, 0.0, 0.0), metallic=0.0,
              base_color=(0.8, 0.6, 0.4)) -> ShadingPoints:
    """`count` copies of one shading point: normal n (geometric and shading), view wo, one
    material of the given kind and roughness; params shaped (count, 1) for one sample axis."""
    n = np.asarray(n, float) / np.linalg.norm(n)
    wo = np.asarray(wo, float) / np.linalg.norm(wo)
    p = brdf.SurfaceParams(kind=np.full((count, 1), kind),
                           base_color=np.full((count, 1, 3), base_color, np.float64),
                           roughness=np.full((count, 1), rough),
                           metallic=np.full((count, 1), metallic), ior=np.full((count, 1), 1.5))
    nn, ww = np.tile(n, (count, 1)), np.tile(wo, (count, 1))
    pos = np.tile(np.asarray(position, float), (count, 1))
    return ShadingPoints(pos, nn, nn.copy(), ww, p, np.arange(count))


def as_sampler(technique, points):
    """sample(u (n, d)) -> (n, 3) and pdf(dirs (m, 3)) -> (m,) of a technique at a single
    shading point, for ChiSquareTest: a sample the technique fails (pdf 0) comes back as NaN,
    which the test counts as rejected."""
    technique.prepare(points)

    def sample(u):
        s = technique.sample(points, u[None])
        return np.where(s.pdf[0, :, None] > 0, s.wi[0], np.nan)

    def pdf(d):
        return technique.pdf(points, d[None])[0]
    return sample, pdf


def sphere_uniform(u) -> np.ndarray:
    """Directions uniform over the sphere from u (n, 2) in [0, 1)."""
    z = 1.0 - 2.0 * u[:, 0]
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = 2 * np.pi * u[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
