"""What region sampling needs for one scene, built once (or read from the on-disk cache).

Only what the scene's materials use is built: a diffuse map if any material has a
diffuse lobe, one glossy map per roughness level in use (nearby levels merged, at most
MAX_GLOSSY_LEVELS); lobes narrower than the map resolution represents get no map.
The tessellation depends on the environment and M only, each map on the environment,
the tessellation, its lobe and its resolution: each is a separate cache entry, so a new
roughness in the scene builds one map and reuses the rest.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from . import brdf
from . import convolution_maps, tessellation
from .convolution_maps import ConvolutionMap, LobeSpec, build_convolution_map, minimum_alpha
from .build_log import BuildLog
from .precompute_cache import PrecomputeCache, content_key, environment_fingerprint
from .scene import GLOSSY, Materials
from .shader_graph import MaterialInputs
from .tessellation import Tessellation, build_tessellation

MAX_GLOSSY_LEVELS = 8
# glossy levels closer than this factor in alpha share one map
LEVEL_MERGE_RATIO = 1.1
# a roughness texture adds the levels at these quantiles of its values
TEXTURE_QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def diffuse_in_use(materials: Materials, material_ids: np.ndarray) -> bool:
    """Whether any material the triangles use can have a Lambert lobe (lobes_in_use's
    test, without its roughness levels)."""
    used = np.unique(np.asarray(material_ids, np.int64))
    return bool(used.size) and _has_diffuse(brdf.SurfaceParams.from_materials(materials, used))


def _has_diffuse(p) -> bool:
    kind = np.asarray(p.kind)
    metallic = np.nan_to_num(np.asarray(p.metallic, np.float64))
    return bool(np.any((kind != GLOSSY) & (metallic < 1.0 - brdf.WEIGHT_CUTOFF)))


def lobes_in_use(materials: Materials, material_ids: np.ndarray, alpha_min: float,
                 textures: list = (), surfaces=None):
    """(needs a diffuse map, sorted alpha levels) for the materials the triangles use
    (and the roughness their textures hold, on `surfaces`, the scene, when given)."""
    used = np.unique(np.asarray(material_ids, np.int64))
    if used.size == 0:
        return False, np.zeros(0)
    p = brdf.SurfaceParams.from_materials(materials, used)
    # a roughness texture: the levels its values spread over (five quantiles of the
    # texture over the material's surfaces), as extra rows of the same material
    inputs = MaterialInputs(materials.graphs, textures)
    extra = []
    for i, m in enumerate(used):
        values = inputs.roughness_samples(int(m), surfaces)
        if values.size:
            extra += [(i, r) for r in np.unique(np.quantile(values, TEXTURE_QUANTILES))]
    if extra:
        q = p.take(np.array([i for i, _ in extra]))
        q.roughness = np.array([r for _, r in extra], np.float32)
        p = brdf.SurfaceParams(*(np.concatenate([a, b]) for a, b in
                                 zip(dataclasses.astuple(p), dataclasses.astuple(q))))
    diffuse = _has_diffuse(p)
    # lobes sharper than the maps resolve are left to BSDF sampling (region_sampler)
    glossy = (np.asarray(p.has_specular) & ~np.asarray(p.is_delta)
              & (np.sqrt(p.alpha2) >= alpha_min))
    alphas = np.sqrt(p.alpha2[glossy])
    if alphas.size == 0:
        return diffuse, np.zeros(0)
    alphas = np.unique(alphas)
    # merge levels within LEVEL_MERGE_RATIO of the previous kept one
    kept = [alphas[0]]
    for a in alphas[1:]:
        if a > kept[-1] * LEVEL_MERGE_RATIO:
            kept.append(a)
    levels = np.array(kept)
    if levels.size > MAX_GLOSSY_LEVELS:
        levels = np.geomspace(levels[0], levels[-1], MAX_GLOSSY_LEVELS)
    return diffuse, levels


@dataclasses.dataclass
class RegionPlan:
    """What region sampling needs for a scene: built once before rendering (and cached)."""
    tessellation: Tessellation
    diffuse: ConvolutionMap | None
    glossy: list[ConvolutionMap]            # sorted by alpha
    alpha_min: float                        # narrowest lobe the maps resolve

    @property
    def glossy_alphas(self) -> np.ndarray:
        return np.array([m.lobe.alpha for m in self.glossy], np.float64)

    @property
    def lobes(self) -> list[str]:
        return ((["diffuse"] if self.diffuse is not None else [])
                + [f"glossy alpha {a:.3g}" for a in self.glossy_alphas])

    @property
    def nbytes(self) -> int:
        maps = ([self.diffuse] if self.diffuse is not None else []) + list(self.glossy)
        tess_bytes = sum(a.nbytes for a in self.tessellation.to_arrays().values())
        return int(sum(m.values.nbytes for m in maps) + tess_bytes)


def build_region_plan(environment, materials: Materials, material_ids: np.ndarray,
                      regions: int, map_res: int, cache: PrecomputeCache,
                      log: BuildLog | None = None, should_stop=None,
                      textures: list = (), surfaces=None, lobes=None) -> RegionPlan:
    """The plan, its stages (tessellation, convolution maps) recorded in `log`;
    `textures` are the scene's, which roughness graphs read on `surfaces` (the scene);
    `lobes`: lobes_in_use's answer, when the caller has it already.
    `should_stop` is asked as the maps are computed (RenderCancelled: nothing is cached
    of the map being built)."""
    log = log if log is not None else BuildLog()
    alpha_min = minimum_alpha(map_res)
    need_diffuse, levels = lobes or lobes_in_use(materials, material_ids, alpha_min, textures,
                                                 surfaces)
    env_key = environment_fingerprint(environment)

    tess_key = content_key("tessellation", environment=env_key, regions=int(regions),
                           format=tessellation.FORMAT_VERSION)

    def parse_tessellation(arrays) -> Tessellation:
        t = Tessellation.from_arrays(arrays)        # checks every member's contents
        if t.regions != int(regions):
            raise ValueError("tessellation does not match its key")
        return t

    with log.stage("tessellation", cache) as stage:
        tess = cache.get_or_build(
            "tessellation", tess_key,
            lambda: build_tessellation(environment, int(regions)).to_arrays(),
            parse_tessellation)
        stage.built = (f"tessellation: {tess.regions} regions ({tess.triangles.shape[0]} "
                       f"spherical triangles, depth {tess.depth})")

    def parse_map(lobe: LobeSpec):
        def parse(arrays) -> ConvolutionMap:
            T = tess.triangles.shape[0]
            alpha = np.asarray(arrays["alpha"])
            if (np.shape(arrays.get("pole_values")) != (2, T) or alpha.shape != ()
                    or float(alpha) != lobe.alpha):
                raise ValueError("map's pole values or alpha do not fit")
            m = ConvolutionMap.from_arrays(arrays)
            # an entry must be the map that was asked for, and usable as weights
            if (m.lobe != lobe or m.map_res != int(map_res)
                    or m.values.shape != (int(map_res), 2 * int(map_res), T)):
                raise ValueError("map does not match its key")
            if not m.usable_as_weights():
                raise ValueError("map has NaN, infinite or negative values")
            return m
        return parse

    def conv_map(lobe: LobeSpec) -> ConvolutionMap:
        # keyed by the triangles themselves: maps never pair with another tessellation
        key = content_key("convolution_map", environment=env_key, triangles=tess.triangles,
                          lobe=lobe.key(), map_res=int(map_res),
                          format=convolution_maps.FORMAT_VERSION)
        return cache.get_or_build(
            "convolution_map", key,
            lambda: build_convolution_map(lobe, tess.triangles, tess.solid_angles,
                                          environment, int(map_res),
                                          should_stop=should_stop).to_arrays(),
            parse_map(lobe))

    with log.stage("convolution_maps", cache) as stage:
        diffuse = conv_map(LobeSpec("diffuse")) if need_diffuse else None
        glossy = [conv_map(LobeSpec("glossy", float(a))) for a in levels]
        plan = RegionPlan(tess, diffuse, glossy, alpha_min)
        stage.built = (f"convolution maps {2 * int(map_res)}x{int(map_res)}: "
                       + (", ".join(plan.lobes) if plan.lobes else "none"))
        if not plan.lobes:
            stage.skipped = "convolution maps: no material has a lobe the regions can sample"
        stage.details = {"bytes": plan.nbytes}
    return plan
