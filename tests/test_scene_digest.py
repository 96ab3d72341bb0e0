"""The scene's content hash (core/scene_digest.py) that keys the pilot's cache entry."""
import copy

import numpy as np

from support.scenes import make_scene, plane, sun_sky_image, uv_sphere
from tessera.core.scene import DIFFUSE, GLOSSY, World
from tessera.core.scene_digest import scene_digest
from tessera.core.sun import Sun
from tessera.core.texture import ImageTexture


def _scene():
    world = World(image=sun_sky_image(32, 16, sun_dir=(0.3, 0.5, 0.8), sun_ratio=100.0))
    mats = [dict(name="g", kind=GLOSSY, base_color=(0.9, 0.9, 0.9), roughness=0.3),
            dict(name="w", kind=DIFFUSE, base_color=(0.8, 0.8, 0.8))]
    scene = make_scene([(*uv_sphere(center=(0, 0, 1), radius=1.0, rings=6, segments=8), 0),
                        (*plane(size=4), 1)], mats, world, res=(8, 6))
    scene.textures = [ImageTexture(np.full((4, 4, 3), 0.5, np.float32))]
    scene.suns = [Sun(np.array([0.0, 0.0, 1.0]), np.array([1.0, 1.0, 1.0]), angle=0.01)]
    return scene


def test_the_digest_follows_every_part_of_the_scene():
    scene = _scene()
    digest = scene_digest(scene)
    assert digest is not None and scene_digest(copy.deepcopy(scene)) == digest
    changes = [
        lambda s: s.positions.__setitem__((0, 0, 0), s.positions[0, 0, 0] + 1e-6),
        lambda s: s.materials.roughness.__setitem__(0, 0.31),
        lambda s: s.textures[0].pixels.__setitem__((1, 2, 0), 0.25),
        lambda s: s.world.image.__setitem__((3, 4, 1), 7.0),
        lambda s: setattr(s.world, "strength", 2.0),
        lambda s: setattr(s.suns[0], "angle", 0.02),
        lambda s: setattr(s.camera, "lens", 35.0),
        lambda s: s.uv_sets.update(extra=np.zeros((s.triangle_count, 3, 2), np.float32)),
    ]
    seen = {digest}
    for change in changes:
        changed = copy.deepcopy(scene)
        change(changed)
        seen.add(scene_digest(changed))
    assert len(seen) == len(changes) + 1


def test_a_scene_holding_an_unknown_object_has_no_digest():
    scene = _scene()
    scene.suns.append(object())
    assert scene_digest(scene) is None
