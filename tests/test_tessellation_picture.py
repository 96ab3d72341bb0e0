"""The picture of a tessellation that Show Tessellation shows (core/tessellation_picture.py):
pure NumPy, tested without Blender."""
import numpy as np
import pytest

from tessera.core.environment import Environment
from tessera.core.scene import World
from tessera.core.tessellation import build_tessellation
from tessera.core.tessellation_picture import (pixel_directions, tessellation_picture,
                                               weight_shade)
from support.scenes import sun_sky_image


def sun_sky(width, height, **kwargs):
    return Environment(World(color=np.zeros(3, np.float32),
                             image=sun_sky_image(width, height, **kwargs)))


def test_picture_uses_the_environment_equirect_convention():
    d = pixel_directions(8, 4)
    np.testing.assert_allclose(d[:, 3:5].mean(axis=(0, 1)) / np.linalg.norm(
        d[:, 3:5].mean(axis=(0, 1))), [1, 0, 0], atol=1e-12)      # +X at the centre
    assert d[0, :, 2].min() > 0.9 and d[-1, :, 2].max() < -0.9   # +Z on top
    assert d[1, 2, 1] > 0.9 * np.hypot(*d[1, 2, :2])             # +Y at u = 0.25

    sun = np.array([0.3, -0.4, 0.85]) / np.linalg.norm([0.3, -0.4, 0.85])
    env = sun_sky(256, 128, sun_dir=sun)
    tess = build_tessellation(env, 8)
    picture = tessellation_picture(env, tess, np.full(8, 1 / 8), width=256)
    assert picture.rgba.shape == (128, 256, 4) and picture.rgba.dtype == np.float32
    lum = picture.rgba[..., :3].sum(axis=2)
    lum[picture.edges] = 0
    row, col = np.unravel_index(np.argmax(lum), lum.shape)
    assert np.degrees(np.arccos(pixel_directions(256, 128)[row, col] @ sun)) < 2.0
    np.testing.assert_array_equal(picture.triangle, tess.locate(pixel_directions(256, 128)))


@pytest.mark.parametrize("regions", [4, 8, 64])
def test_picture_outlines_regions_not_triangles(regions):
    env = sun_sky(128, 64)
    tess = build_tessellation(env, regions)
    t = tess.triangles.shape[0]
    picture = tessellation_picture(env, tess, np.full(t, 1 / t), width=128)
    # M < 8 groups triangles: the picture outlines regions, not triangles (and a sun's
    # smallest triangles may fall between pixel centres)
    shown = np.unique(picture.region).size
    assert shown == regions if regions <= 8 else 8 < shown <= regions
    assert picture.edges.any() and not picture.edges.all()
    assert np.isfinite(picture.rgba).all()
    assert picture.rgba.min() >= 0 and picture.rgba[..., :3].max() <= 1


def test_weights_shade_on_a_log_scale_of_decades_below_the_largest():
    np.testing.assert_allclose(weight_shade([1.0, 0.1, 1e-3, 1e-5, 0.0]),
                               [1.0, 2 / 3, 0.0, 0.0, 0.0])
    assert np.all(weight_shade(np.zeros(3)) == 0)
