"""What region sampling needs for one scene, built once (or read from the on-disk cache).

Only what the scene's materials use is built: a diffuse map if any material has a
diffuse lobe, one glossy map per roughness level in use (nearby levels merged, at most
MAX_GLOSSY_LEVELS); lobes narrower than the map resolution represents get no map.
The tessellation depends on the environment and M only, each map on the environment,
the tessellation, its lobe and its resolution: each is a separate cache entry, so a new
roughness in the scene builds one map and reuses the rest.
"""
from __future__ import annotations

import time
import warnings

import numpy as np

from . import brdf
from . import convolution_maps, tessellation
from .convolution_maps import ConvolutionMap, LobeSpec, build_convolution_map, minimum_alpha
from .precompute_cache import (PrecomputeCache, PrecomputeCacheWarning, content_key,
                               environment_fingerprint)
from .region_sampler import RegionPlan
from .scene import GLOSSY, Materials
from .tessellation import MAX_REGIONS, Tessellation, build_tessellation

MAX_GLOSSY_LEVELS = 8
# glossy levels closer than this factor in alpha share one map
LEVEL_MERGE_RATIO = 1.1


def lobes_in_use(materials: Materials, material_ids: np.ndarray, alpha_min: float):
    """(needs a diffuse map, sorted alpha levels) for the materials the triangles use."""
    used = np.unique(np.asarray(material_ids, np.int64))
    if used.size == 0:
        return False, np.zeros(0)
    p = brdf.SurfaceParams.from_materials(materials, used)
    kind = np.asarray(p.kind)
    metallic = np.nan_to_num(np.asarray(p.metallic, np.float64))
    diffuse = bool(np.any((kind != GLOSSY) & (metallic < 1.0 - brdf.WEIGHT_CUTOFF)))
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


def build_region_plan(environment, materials: Materials, material_ids: np.ndarray,
                      regions: int, map_res: int, cache: PrecomputeCache,
                      should_stop=None) -> tuple[RegionPlan, dict]:
    """The plan plus a report: {"timings": {stage: s}, "built": [...], "cache": [...]}.
    `should_stop` is asked as the maps are computed (RenderCancelled: nothing is cached
    of the map being built)."""
    if not 1 <= int(regions) <= MAX_REGIONS:
        raise ValueError(f"regions must be in [1, {MAX_REGIONS}], got {regions}")
    alpha_min = minimum_alpha(map_res)
    need_diffuse, levels = lobes_in_use(materials, material_ids, alpha_min)
    report = {"timings": {}, "built": [], "cache": []}
    env_key = environment_fingerprint(environment)

    def cached(stage: str, kind: str, key: str, build, parse):
        t0 = time.perf_counter()
        before = len(cache.stats["calls"])
        arrays = cache.get_or_build(kind, key, build)
        try:
            value = parse(arrays)
        except (ValueError, KeyError, TypeError) as e:
            # readable but not what this version expects: rebuild, replace the entry
            warnings.warn(f"precompute cache: {kind} entry {key[:12]} unusable ({e}); "
                          "rebuilding it", PrecomputeCacheWarning, stacklevel=3)
            arrays = build()
            cache.store(kind, key, arrays)
            value = parse(arrays)
            calls = cache.stats["calls"]
            if len(calls) > before and calls[-1]["hit"]:
                calls[-1].update(hit=False, rebuilt=f"unusable: {e}")
                cache.stats["hits"] -= 1
                cache.stats["misses"] += 1
        report["timings"][stage] = report["timings"].get(stage, 0.0) + time.perf_counter() - t0
        for entry in cache.stats["calls"][before:]:
            report["cache"].append({"stage": stage, "hit": bool(entry["hit"]),
                                    "seconds": float(entry["seconds"]),
                                    "rebuilt": entry.get("rebuilt")})
        return value

    tess_key = content_key("tessellation", environment=env_key, regions=int(regions),
                           format=tessellation.FORMAT_VERSION)
    def parse_tessellation(arrays) -> Tessellation:
        t = Tessellation.from_arrays(arrays)
        V = t.vertices.shape[0]
        if (t.regions != int(regions) or t.tri_vertices.min() < 0 or t.tri_vertices.max() >= V
                or not np.all(np.isfinite(t.triangles))
                or abs(t.solid_angles.sum() - 4 * np.pi) > 1e-6):
            raise ValueError("tessellation does not match its key")
        return t

    tess = cached("tessellation", "tessellation", tess_key,
                  lambda: build_tessellation(environment, int(regions)).to_arrays(),
                  parse_tessellation)
    report["built"].append(f"tessellation: {tess.regions} regions ({tess.triangles.shape[0]} "
                           f"spherical triangles, depth {tess.depth})")

    def parse_map(lobe: LobeSpec):
        def parse(arrays) -> ConvolutionMap:
            m = ConvolutionMap.from_arrays(arrays)
            # an entry must be the map that was asked for, and usable as weights
            if (m.lobe != lobe or m.map_res != int(map_res)
                    or m.values.shape != (int(map_res), 2 * int(map_res), tess.triangles.shape[0])
                    or not np.all(np.isfinite(m.values)) or np.any(m.values < 0)):
                raise ValueError("map does not match its key")
            return m
        return parse

    def conv_map(lobe: LobeSpec) -> ConvolutionMap:
        # keyed by the triangles themselves: maps never pair with another tessellation
        key = content_key("convolution_map", environment=env_key, triangles=tess.triangles,
                          lobe=lobe.key(), map_res=int(map_res),
                          format=convolution_maps.FORMAT_VERSION)
        return cached("convolution_maps", "convolution_map", key,
                      lambda: build_convolution_map(lobe, tess.triangles, tess.solid_angles,
                                                    environment, int(map_res),
                                                    should_stop=should_stop).to_arrays(),
                      parse_map(lobe))

    diffuse = conv_map(LobeSpec("diffuse")) if need_diffuse else None
    glossy = [conv_map(LobeSpec("glossy", float(a))) for a in levels]
    lobes = (["diffuse"] if diffuse is not None else []) + [f"glossy alpha {a:.3g}" for a in levels]
    res = f"{2 * int(map_res)}x{int(map_res)}"
    report["built"].append(f"convolution maps {res}: " + (", ".join(lobes) if lobes else "none"))
    if not lobes:
        report["skipped"] = ["convolution maps: no material has a lobe the regions can sample"]
    return RegionPlan(tess, diffuse, glossy, alpha_min), report
