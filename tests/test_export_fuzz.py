"""The exporter under random meshes (issue 12): NaN, infinite, huge and tiny coordinates,
duplicate and degenerate faces, flipped winding, empty and missing material slots. Every
case ends in a finite image or a one-line SceneError, and no clearly valid triangle is
lost. Seeded, small enough for the default run."""
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from tessera.addon import export  # noqa: E402
from tessera.addon.pipeline import render_scene  # noqa: E402
from tessera.core.scene import SceneError  # noqa: E402
from tessera.core.settings import RenderSettings  # noqa: E402

CASES = 8


def random_mesh(rng, name):
    """A mesh of triangles and quads; returns (object, count of clearly valid triangles)."""
    n_faces = int(rng.integers(5, 40))
    verts, faces, valid = [], [], 0
    for _ in range(n_faces):
        kind = rng.choice(["ok", "ok", "ok", "nan", "inf", "huge", "tiny", "collinear",
                           "repeat", "quad"])
        base = rng.normal(size=3) * 2.0
        corners = base + rng.normal(size=(3, 3))
        if kind == "nan":
            corners[rng.integers(3), rng.integers(3)] = np.nan
        elif kind == "inf":
            corners[rng.integers(3)] = np.inf * rng.choice([-1, 1])
        elif kind == "huge":
            corners = corners * 1e25
        elif kind == "tiny":
            corners = base + (corners - base) * 1e-9          # a nanometre triangle
        elif kind == "collinear":
            corners[2] = corners[0] + 0.5 * (corners[1] - corners[0])
        start = len(verts)
        verts.extend(tuple(float(x) for x in c) for c in corners)
        if kind == "repeat":
            faces.append((start, start, start + 1))
            continue
        if kind == "quad":
            verts.append(tuple(float(x) for x in corners[2] + (corners[1] - corners[0])))
            faces.append((start, start + 1, start + 3, start + 2))
            valid += 2
            continue
        face = (start, start + 1, start + 2)
        faces.append(face if rng.random() < 0.5 else face[::-1])    # either winding
        # clearly valid: an ordinary triangle, far from degenerate in float32 (the tiny
        # ones are valid too, but how float32 rounds them is the validator's business)
        e1, e2 = corners[1] - corners[0], corners[2] - corners[0]
        area = np.linalg.norm(np.cross(e1, e2))
        if kind == "ok" and area > 1e-6 * max(np.dot(e1, e1), np.dot(e2, e2)):
            valid += 1
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    # from_pydata skips validation: that is the point; update() builds the caches
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    slots = int(rng.integers(0, 3))
    for s in range(slots):
        obj.data.materials.append(bpy.data.materials.new(f"{name}.m{s}") if rng.random() < 0.7
                                  else None)
    if mesh.polygons:
        indices = rng.integers(0, 4, len(mesh.polygons))     # may point past the slots
        mesh.polygons.foreach_set("material_index", indices.astype(np.int32))
    return obj, valid


@pytest.mark.parametrize("seed", range(CASES))
def test_random_meshes_export_and_render_finite(seed):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    rng = np.random.default_rng(seed)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0, -12, 0), (math.radians(90), 0, 0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 16, 12
    expected = 0
    for i in range(int(rng.integers(1, 4))):
        obj, valid = random_mesh(rng, f"fuzz{i}")
        obj.location = tuple(rng.normal(size=3))
        expected += valid
    world = bpy.data.worlds.new("w")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.5, 0.6, 0.7, 1)
    scene.world = world
    try:
        exported = export.export_scene(bpy.context.evaluated_depsgraph_get())
    except SceneError as e:                  # allowed: a clear one-line reason
        assert "\n" not in str(e) and str(e)
        return
    assert exported.triangle_count >= expected, (exported.triangle_count, expected)
    assert np.isfinite(exported.positions).all() and (np.abs(exported.positions) < 1e30).all()
    out = render_scene(exported, RenderSettings(samples=1, strategy="mis", seed=seed)).rgba
    assert np.isfinite(out).all() and (out >= 0).all()
