"""The camera's view of a baked world in latitude bands finer than its map
(core/fine_bands.py): what a band covers it reads, bilinear, and nothing else changes."""
from __future__ import annotations

import numpy as np
import pytest

from tessera.core import jit
from tessera.core.environment import Environment
from tessera.core.scene import FineBand, SceneError, World, clean_world

H, W = 16, 32


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def lookup_path(request, monkeypatch):
    """Each test on both of Environment.radiance's paths (the bands overlay either)."""
    if request.param == "compiled" and not jit.enabled:
        pytest.skip("compiled kernels unavailable")
    monkeypatch.setattr(jit, "enabled", request.param == "compiled")


def direction(u, v) -> np.ndarray:
    """The world direction at Cycles' (u, v) (core/environment.py's layout)."""
    phi, theta = np.pi - 2 * np.pi * np.asarray(u), np.pi * (1 - np.asarray(v))
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                     np.cos(theta)], axis=-1)


def maps(seed=5):
    rng = np.random.default_rng(seed)
    image = rng.random((H, W, 3)).astype(np.float32)
    band = FineBand(v_min=1 - 9 / H, v_max=1 - 6 / H,          # the map's rows 6 to 8
                    image=rng.random((3 * 8, W, 3)).astype(np.float32))
    return image, band


def test_a_band_is_read_where_it_lies_and_the_map_elsewhere():
    image, band = maps()
    plain = Environment(World(image=image, strength=2.0))
    banded = Environment(World(image=image, strength=2.0), [band])
    h = band.image.shape[0]
    # the band's texel centres read its texels, strength included
    rows, cols = np.meshgrid(np.arange(h), np.arange(W), indexing="ij")
    v = band.v_max - (rows + 0.5) / h * (band.v_max - band.v_min)
    got = banded.radiance(direction((cols + 0.5) / W, v))
    np.testing.assert_allclose(got, 2.0 * band.image, rtol=1e-5)
    # outside it, the map exactly as without the band
    u, v = np.random.default_rng(1).random((2, 5000))
    outside = (v < band.v_min) | (v >= band.v_max)
    d = direction(u, v)
    np.testing.assert_array_equal(banded.radiance(d[outside]), plain.radiance(d[outside]))
    assert not np.allclose(banded.radiance(d[~outside]), plain.radiance(d[~outside]))


def test_a_band_wraps_its_columns_and_extends_its_edge_rows():
    image, band = maps()
    env = Environment(World(image=image), [band])
    h = band.image.shape[0]
    dv = (band.v_max - band.v_min) / h
    # halfway between the last and the first column of the band's row 5
    v = band.v_max - 5.5 * dv
    np.testing.assert_allclose(env.radiance(direction(0.0, v)),
                               0.5 * (band.image[5, 0] + band.image[5, -1]), rtol=1e-5)
    # within half a fine row of the band's top and bottom edges: the edge row alone, not
    # blended with the map's rows beyond
    col = 7
    u = (col + 0.5) / W
    np.testing.assert_allclose(env.radiance(direction(u, band.v_max - 0.2 * dv)),
                               band.image[0, col], rtol=1e-5)
    np.testing.assert_allclose(env.radiance(direction(u, band.v_min + 0.2 * dv)),
                               band.image[-1, col], rtol=1e-5)


def test_a_band_keeps_a_step_that_the_map_spreads_over_a_row():
    # a sky over a dark ground, stepping at a v that is no texel edge of the map: the
    # map's texel averages, read bilinear, spread the step over a map row; with a band of
    # 16 rows per map row over rows 6-9, directions a fine row from the step read as the
    # side they are on
    step = 1 - 7.4 / H

    def world(v):
        return np.where(v >= step, 10.0, 1.0)
    fine = 64                                      # exact texel averages of the step
    tops = 1 - np.arange(H) / H
    cover = np.clip((tops - step) * H, 0, 1)       # the share of each map row above it
    image = np.repeat((1.0 + 9.0 * cover)[:, None, None], W, axis=1).repeat(3, axis=2)
    v_rows = 1 - 6 / H - (np.arange(4 * fine) + 0.5) / (4 * fine) * 4 / H
    band = FineBand(1 - 10 / H, 1 - 6 / H, np.repeat(
        world(v_rows)[:, None, None], W, axis=1).repeat(3, axis=2).astype(np.float32))
    plain = Environment(World(image=image.astype(np.float32)))
    banded = Environment(World(image=image.astype(np.float32)), [band])
    v = step + np.array([-1.5, 1.5]) / (H * fine)
    d = direction(np.full(2, 0.3), v)
    np.testing.assert_allclose(banded.radiance(d)[:, 0], world(v), rtol=1e-5)
    assert np.abs(plain.radiance(d)[:, 0] - world(v)).max() > 1.0


def test_clean_world_zeroes_bad_band_pixels_and_refuses_a_malformed_band():
    image, band = maps()
    band.image[2, 3] = np.nan
    band.image[4, 5, 1] = -1.0
    msgs = []
    w = clean_world(World(image=image, camera_bands=(band,)), msgs.append)
    assert len(msgs) == 1 and "2 NaN/Inf/negative fine-band pixels" in msgs[0]
    assert np.isfinite(w.camera_bands[0].image).all() and (w.camera_bands[0].image >= 0).all()
    for bad in (FineBand(0.6, 0.4, band.image), FineBand(0.4, 1.2, band.image),
                FineBand(0.4, 0.6, band.image[..., :2])):
        with pytest.raises(SceneError, match="fine band"):
            clean_world(World(image=image, camera_bands=(bad,)), msgs.append)
    # a constant world has no map for a band to refine
    assert clean_world(World(camera_bands=(band,)), msgs.append).camera_bands == ()
