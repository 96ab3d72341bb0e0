"""The region sampler's triangle probabilities for one reference surface: diffuse, facing
up (+Z), unshadowed. What Show Tessellation (operators/show_tessellation.py) tints each
triangle by.

The plan comes from the renderer's own builder and precompute cache, as a scene with a
diffuse material would build it, so showing a tessellation warms the cache for the
render (and a render's entries are reused here).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from . import brdf
from .precompute_cache import PrecomputeCache
from .region_plan import build_region_plan
from .region_sampler import RegionTechnique
from .scene import Materials, default_material
from .shading import ShadingPoints

if TYPE_CHECKING:
    from .region_plan import RegionPlan

UP = np.array([0.0, 0.0, 1.0])


def diffuse_plan(environment, regions: int, map_res: int, cache: PrecomputeCache) -> RegionPlan:
    """The tessellation into `regions` triangles and its diffuse convolution map (`map_res`
    rows), read from or written to `cache`."""
    return build_region_plan(environment, Materials.from_list([default_material()]),
                             np.zeros(1, np.int32), regions, map_res, cache)


def up_facing_point() -> ShadingPoints:
    """One grey diffuse point at the origin facing +Z, seen from straight above."""
    params = brdf.SurfaceParams.from_materials(Materials.from_list([default_material()]),
                                               np.zeros(1, np.int64)).expand()
    n = UP[None, :].copy()
    return ShadingPoints(np.zeros((1, 3)), n, n.copy(), n.copy(), params, np.zeros(1, np.int64))


def up_facing_probabilities(plan: RegionPlan, horizon_split: bool = True) -> np.ndarray:
    """(T,) float64 probability the region sampler picks each triangle for the up-facing
    diffuse point: it sums to 1, and is 0 for triangles wholly below the horizon."""
    technique = RegionTechnique(plan, horizon_split=horizon_split)
    point = up_facing_point()
    technique.prepare(point)
    return technique.triangle_probabilities(point)[0]
