"""The up-facing diffuse weights Show Tessellation tints its triangles by
(core/region_weights.py): the region sampler's own probabilities, no Blender needed."""
import numpy as np
import pytest

from tessera.core.environment import Environment
from tessera.core.precompute_cache import PrecomputeCache
from tessera.core.region_weights import diffuse_plan, up_facing_probabilities
from tessera.core.scene import World
from support.scenes import sun_sky_image


def sun_sky(width=128, height=64):
    return Environment(World(color=np.zeros(3, np.float32), image=sun_sky_image(width, height)))


@pytest.mark.parametrize("regions", [4, 8, 64])
def test_up_facing_weights_are_the_region_samplers_probabilities(regions):
    plan = diffuse_plan(sun_sky(), regions, 16, PrecomputeCache(None, enabled=False))
    p = up_facing_probabilities(plan)
    tess = plan.tessellation
    assert tess.regions == regions
    assert p.shape == (tess.triangles.shape[0],) and np.all(p >= 0)
    assert abs(p.sum() - 1.0) < 1e-9
    z = tess.triangles[..., 2]
    if regions >= 8:
        assert np.all(p[np.all(z <= 0, axis=1)] == 0)       # never below the horizon
        assert np.all(p[np.any(z > 1e-9, axis=1)] > 0)      # everything above reachable


def test_diffuse_plan_reads_back_what_it_cached(tmp_path):
    env = sun_sky()
    first = diffuse_plan(env, 16, 16, PrecomputeCache(tmp_path))
    cache = PrecomputeCache(tmp_path)
    again = diffuse_plan(env, 16, 16, cache)
    assert cache.stats["hits"] > 0 and cache.stats["misses"] == 0
    np.testing.assert_array_equal(up_facing_probabilities(first), up_facing_probabilities(again))
