"""Ray visibility and holdout as Cycles honours them: an object hidden from the camera
still casts its shadow, one that casts none is still seen, and a holdout is a hole
(colour 0, alpha 0), each against Cycles."""
import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.core.metrics import block_means  # noqa: E402


def visibility_blend(tmp_path, transparent: bool):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mat = bpy.data.materials.new("Grey")
    mat.node_tree.nodes["Principled BSDF"].distribution = "GGX"
    mat.node_tree.nodes["Principled BSDF"].inputs["Roughness"].default_value = 0.6
    bpy.ops.mesh.primitive_plane_add(size=8)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7, location=(-1.6, 0, 0.7))
    ghost = bpy.context.active_object
    ghost.name, ghost.visible_camera = "Ghost", False           # only its shadow shows
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.7, location=(0.0, 0, 0.7))
    bpy.context.active_object.name = "NoShadow"
    bpy.context.active_object.visible_shadow = False            # seen, but casts nothing
    bpy.ops.mesh.primitive_cube_add(size=1.2, location=(1.7, 0, 0.6))
    bpy.context.active_object.name = "Hole"
    bpy.context.active_object.is_holdout = True
    for obj in bpy.data.objects:
        obj.data.materials.append(mat)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0, -6.5, 3.2), (math.radians(63), 0, 0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 80, 48
    scene.render.film_transparent = transparent
    world = bpy.data.worlds.new("w")
    scene.world = world
    env = world.node_tree.nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    env.image = bpy.data.images.load(os.path.join(folder, "forest.exr"))
    world.node_tree.links.new(env.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    path = str(tmp_path / "visibility.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


@pytest.mark.parametrize("transparent", [False, True], ids=["film", "transparent film"])
def test_camera_and_shadow_visibility_and_holdout_agree_with_cycles(tmp_path, transparent):
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    path = visibility_blend(tmp_path, transparent)
    scene = export.export_file(path)
    assert scene.ray_flags is not None
    assert not [w for w in scene.warnings if "visibility" in w or "holdout" in w], scene.warnings
    ours = render_scene(scene, RenderSettings(samples=96, strategy="mis", seed=1,
                                              transparent_background=transparent)).rgba
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = render_cycles(samples=384, transparent_film=transparent)[0]
    a, b = block_means(ours[..., :3]), block_means(cycles[..., :3])
    rel = np.abs(a - b) / np.maximum(b, 0.02)
    assert rel.mean() < 0.02, rel.mean()
    # alpha: 0 over the hole (and the world, on a transparent film), 1 elsewhere
    np.testing.assert_allclose(block_means(np.repeat(ours[..., 3:], 3, axis=2)),
                               block_means(np.repeat(cycles[..., 3:], 3, axis=2)), atol=0.02)
    assert ours[..., 3].min() == 0.0
