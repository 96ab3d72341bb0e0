"""addon/export.py through bpy: scenes are built in Blender, exported, and checked
against numbers computed independently (mathutils, OpenImageIO, the mesh itself)."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
import mathutils  # noqa: E402  (comes with bpy)
import OpenImageIO as oiio  # noqa: E402

from tessera.addon.export import ExportWarning, export_file, export_scene  # noqa: E402
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, SceneError  # noqa: E402

SAMPLES = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "sample_blends")


@pytest.fixture(autouse=True)
def clean_blender():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    yield


# --------------------------------------------------------------------------- helpers

def hdri(name: str) -> str:
    return os.path.join(bpy.utils.system_resource("DATAFILES", path="studiolights/world"),
                        name + ".exr")


def add_camera(location=(0, -10, 0), rotation=(math.pi / 2, 0, 0)):
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = location, rotation
    bpy.context.scene.camera = cam
    return cam


def export():
    return export_scene(bpy.context.evaluated_depsgraph_get())


def cube(name="Cube", size=2.0, location=(0, 0, 0)):
    bpy.ops.mesh.primitive_cube_add(size=size, location=location)
    obj = bpy.context.object
    obj.name = name
    return obj


def read_exr(path) -> np.ndarray:
    inp = oiio.ImageInput.open(path)
    pixels = inp.read_image(format="float")
    inp.close()
    return pixels


def write_image(path, pixels, fmt="float"):
    h, w, c = pixels.shape
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(w, h, c, fmt))
    out.write_image(pixels)
    out.close()


def env_world(image, mapping=None):
    """World: Background <- Environment Texture(image) [<- Mapping <- Texture Coordinate]."""
    world = bpy.data.worlds.new("Env")
    bpy.context.scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    bg = nodes["Background"]
    env = nodes.new("ShaderNodeTexEnvironment")
    env.image = image
    links.new(env.outputs["Color"], bg.inputs["Color"])
    if mapping is not None:
        coords = nodes.new("ShaderNodeTexCoord")
        node = nodes.new("ShaderNodeMapping")
        for key, value in mapping.items():
            if key == "type":
                node.vector_type = value
            else:
                node.inputs[key].default_value = value
        links.new(coords.outputs["Generated"], node.inputs["Vector"])
        links.new(node.outputs["Vector"], env.inputs["Vector"])
    return world, bg, env


def bsdf_material(name, node_type, **inputs):
    mat = bpy.data.materials.new(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    node = nodes.new(node_type)
    for key, value in inputs.items():
        if key == "distribution":
            node.distribution = value
        else:
            node.inputs[key].default_value = value
    links.new(node.outputs[0], out.inputs["Surface"])
    return mat, node


def vertex_set(points, decimals=4):
    return {tuple(p) for p in np.round(np.asarray(points).reshape(-1, 3), decimals) + 0.0}


def face_normals(positions):
    n = np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# --------------------------------------------------------------------------- geometry

def test_collection_instances_and_array_modifier():
    add_camera()
    src = bpy.data.collections.new("Src")  # not linked to the scene: only instanced
    c = cube("Crate")
    for coll in list(c.users_collection):
        coll.objects.unlink(c)
    src.objects.link(c)
    ghost = cube("Ghost", location=(0, 0, 5))  # hidden for render: not instanced either
    for coll in list(ghost.users_collection):
        coll.objects.unlink(ghost)
    src.objects.link(ghost)
    ghost.hide_render = True
    transforms = [((10, 0, 0), (0, 0, math.radians(30)), (1, 1, 1)),
                  ((0, 10, 0), (math.radians(45), 0, 0), (2, 1, 0.5))]
    for i, (loc, rot, scale) in enumerate(transforms):
        empty = bpy.data.objects.new(f"Inst{i}", None)
        bpy.context.scene.collection.objects.link(empty)
        empty.instance_type, empty.instance_collection = "COLLECTION", src
        empty.location, empty.rotation_euler, empty.scale = loc, rot, scale
    row = cube("Row", location=(0, -10, 0))
    array = row.modifiers.new("Array", "ARRAY")
    array.count = 3  # relative offset 1: copies at x = 0, 2, 4
    hidden = cube("Hidden", location=(50, 50, 50))
    hidden.hide_render = True

    scene = export()
    assert scene.triangle_count == 12 * 2 + 12 * 3
    local = np.array([v.co for v in c.data.vertices])
    expected = set()
    for loc, rot, scale in transforms:
        m = np.array(mathutils.Matrix.LocRotScale(loc, mathutils.Euler(rot), scale))
        expected |= vertex_set(local @ m[:3, :3].T + m[:3, 3])
    expected |= vertex_set(np.concatenate([local + (2.0 * k, -10, 0) for k in range(3)]))
    assert vertex_set(scene.positions) == expected
    assert {"Inst0/Crate", "Inst1/Crate", "Row"} == set(scene.object_names)


def test_geometry_nodes_instances():
    add_camera()
    bpy.ops.mesh.primitive_plane_add(size=4.0)  # 4 points at (+-2, +-2, 0)
    plane = bpy.context.object
    tree = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    inp, out = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    on_points = nodes.new("GeometryNodeInstanceOnPoints")
    box = nodes.new("GeometryNodeMeshCube")  # default size 1: corners at +-0.5
    set_mat = nodes.new("GeometryNodeSetMaterial")
    mat, _ = bsdf_material("Red", "ShaderNodeBsdfDiffuse", Color=(1, 0, 0, 1))
    set_mat.inputs["Material"].default_value = mat
    links.new(box.outputs["Mesh"], set_mat.inputs["Geometry"])
    links.new(inp.outputs[0], on_points.inputs["Points"])
    links.new(set_mat.outputs[0], on_points.inputs["Instance"])
    links.new(on_points.outputs[0], out.inputs[0])
    plane.modifiers.new("GN", "NODES").node_group = tree

    scene = export()
    assert scene.triangle_count == 4 * 12
    corners = [(x, y, 0) for x in (-2, 2) for y in (-2, 2)]
    unit = np.array([(x, y, z) for x in (-.5, .5) for y in (-.5, .5) for z in (-.5, .5)])
    assert vertex_set(scene.positions) == vertex_set(np.concatenate([unit + c for c in corners]))
    assert scene.materials.names == ["Red"]
    np.testing.assert_allclose(scene.materials.base_color[0], (1, 0, 0))


def test_curves_text_and_metaballs_exported_once():
    add_camera()
    bpy.ops.curve.primitive_bezier_circle_add(radius=1.0)
    bpy.context.object.data.extrude = 0.2
    bpy.ops.object.text_add(location=(3, 0, 0))
    bpy.context.object.data.extrude = 0.05
    bpy.ops.object.metaball_add(location=(-3, 0, 0))
    objects = [o for o in bpy.context.scene.objects if o.type != "CAMERA"]
    depsgraph = bpy.context.evaluated_depsgraph_get()
    expected = 0
    for obj in objects:
        evaluated = obj.evaluated_get(depsgraph)
        tris = evaluated.to_mesh().loop_triangles
        area = np.empty(len(tris), np.float32)
        tris.foreach_get("area", area)
        expected += int((area > 1e-9).sum())  # validate() drops the text's zero-area ones
        evaluated.to_mesh_clear()
    scene = export()
    assert expected > 100 and scene.triangle_count == expected


def test_subdivision_modifier_and_render_settings(tmp_path):
    add_camera()
    obj = cube()
    assert export().triangle_count == 12
    mod = obj.modifiers.new("Subdivision", "SUBSURF")
    mod.levels, mod.render_levels = 1, 2
    assert export().triangle_count == 6 * 4 * 2  # viewport depsgraph: viewport levels
    cube("NotInViewport", location=(5, 0, 0)).hide_viewport = True  # but rendered
    cube("EyeClosed", location=(-5, 0, 0)).hide_set(True)  # viewport-only hiding
    cube("NotRendered", location=(0, 5, 0)).hide_render = True
    path = str(tmp_path / "subsurf.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    # export_file evaluates with the render settings, as Cycles would.
    scene = export_file(path)
    assert scene.triangle_count == 6 * 16 * 2 + 12 + 12
    assert sorted(scene.object_names) == ["Cube", "EyeClosed", "NotInViewport"]
    assert export_file(path, for_render=False).triangle_count == 6 * 4 * 2


def test_flat_and_smooth_shading():
    add_camera()
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, radius=1.0)
    sphere = bpy.context.object
    flat = export()
    np.testing.assert_allclose(flat.normals, np.repeat(face_normals(flat.positions)[:, None], 3, 1),
                               atol=1e-5)
    sphere.data.shade_smooth()
    smooth = export()
    # Smooth corner normals of a sphere at the origin point along the vertex position.
    radial = smooth.positions / np.linalg.norm(smooth.positions, axis=2, keepdims=True)
    assert np.all(np.sum(smooth.normals * radial, axis=2) > 0.999)
    faceted = np.repeat(face_normals(smooth.positions)[:, None], 3, 1)
    assert np.abs(smooth.normals - faceted).max() > 0.05


def test_normals_under_rotation_and_nonuniform_scale():
    add_camera()
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=1, radius=1.0)
    ico = bpy.context.object
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12, radius=1.0)
    ball = bpy.context.object
    ball.data.shade_smooth()
    for obj, loc in ((ico, (3, 0, 0)), (ball, (-3, 1, 2))):
        obj.location = loc
        obj.rotation_euler = (math.radians(30), math.radians(45), math.radians(60))
        obj.scale = (1.0, 2.0, 3.0)
    scene = export()
    counts = {"Icosphere": 20, "Sphere": 24 * 2 + 24 * 10 * 2}
    names = np.repeat(scene.object_names, [counts[n] for n in scene.object_names])
    flat = scene.normals[names == "Icosphere"]
    # Flat faces: the transformed corner normals must still be the world-space face normal.
    faceted = face_normals(scene.positions[names == "Icosphere"])
    np.testing.assert_allclose(flat, np.repeat(faceted[:, None], 3, 1), atol=1e-5)
    # Smooth: world normal = normalize(M^-T n_local), from Blender's own corner normals.
    me = ball.data
    me.calc_loop_triangles()
    loops = np.array([t.loops for t in me.loop_triangles])
    n_local = np.array([me.corner_normals[i].vector for i in loops.ravel()]).reshape(-1, 3, 3)
    m3 = np.array(ball.matrix_world)[:3, :3]
    expected = n_local @ np.linalg.inv(m3)
    expected /= np.linalg.norm(expected, axis=2, keepdims=True)
    got = scene.normals[names == "Sphere"]
    np.testing.assert_allclose(got, expected, atol=1e-5)
    naive = n_local @ m3.T  # transforming normals like points would be wrong
    naive /= np.linalg.norm(naive, axis=2, keepdims=True)
    assert np.abs(got - naive).max() > 0.1


def test_negative_scale_keeps_winding_outward():
    add_camera()
    obj = cube()
    obj.scale = (-1.0, 1.0, 1.0)
    obj.location = (1, 2, 3)
    scene = export()
    fn = face_normals(scene.positions)
    outward = scene.positions.mean(axis=1) - np.array([1, 2, 3])
    assert np.all(np.sum(fn * outward, axis=1) > 0)  # geometric normal outward
    assert np.all(np.sum(scene.normals * fn[:, None], axis=2) > 0.99)  # shading agrees


# --------------------------------------------------------------------------- materials

def test_material_parameters_slots_and_dedup():
    add_camera()
    diffuse, _ = bsdf_material("Clay", "ShaderNodeBsdfDiffuse", Color=(0.2, 0.4, 0.6, 1))
    glossy, _ = bsdf_material("Chrome", "ShaderNodeBsdfGlossy", distribution="GGX",
                              Color=(0.9, 0.8, 0.7, 1), Roughness=0.2)
    principled, _ = bsdf_material("Gold", "ShaderNodeBsdfPrincipled", distribution="GGX",
                                  **{"Base Color": (1.0, 0.7, 0.3, 1)}, Roughness=0.3,
                                  Metallic=1.0, IOR=1.45)
    a = cube("A")
    for mat in (diffuse, glossy, None):
        a.data.materials.append(mat)
    idx = np.array([0, 1, 2, 5, 1, 0], np.int32)  # 5: out of range -> last slot (empty)
    a.data.polygons.foreach_set("material_index", idx)
    b = cube("B", location=(5, 0, 0))
    b.data.materials.append(principled)
    c = cube("C", location=(-5, 0, 0))
    c.data.materials.append(glossy)  # shared: must not duplicate
    cube("D", location=(0, 5, 0))  # no material at all
    bpy.data.materials.new("NoNodes").diffuse_color = (0.1, 0.2, 0.3, 1)
    bpy.data.materials["NoNodes"].node_tree.nodes.clear()
    e = cube("E", location=(0, -5, 0))
    e.data.materials.append(bpy.data.materials["NoNodes"])

    scene = export()
    mats = scene.materials
    assert sorted(mats.names) == sorted(["Clay", "Chrome", "default", "Gold", "NoNodes"])
    row = {name: i for i, name in enumerate(mats.names)}
    assert mats.kind[row["Clay"]] == DIFFUSE
    np.testing.assert_allclose(mats.base_color[row["Clay"]], (0.2, 0.4, 0.6), rtol=1e-6)
    assert mats.kind[row["Chrome"]] == GLOSSY
    assert mats.roughness[row["Chrome"]] == pytest.approx(0.2)
    assert mats.kind[row["Gold"]] == PRINCIPLED
    np.testing.assert_allclose([mats.roughness[row["Gold"]], mats.metallic[row["Gold"]],
                                mats.ior[row["Gold"]]], [0.3, 1.0, 1.45], rtol=1e-6)
    assert mats.kind[row["default"]] == DIFFUSE
    np.testing.assert_allclose(mats.base_color[row["default"]], 0.8)
    np.testing.assert_allclose(mats.base_color[row["NoNodes"]], (0.1, 0.2, 0.3), rtol=1e-6)
    # Per triangle: each cube face is 2 triangles, in polygon order.
    ids = scene.material_ids.reshape(-1, 12)
    by_object = dict(zip(scene.object_names, ids))
    slot_names = ["Clay", "Chrome", "default"]
    expected_a = [row[slot_names[min(i, 2)]] for i in np.repeat(idx, 2)]
    np.testing.assert_array_equal(by_object["A"], expected_a)
    assert set(by_object["B"]) == {row["Gold"]} and set(by_object["C"]) == {row["Chrome"]}
    assert set(by_object["D"]) == {row["default"]}
    assert not scene.warnings


def test_unsupported_node_warns_once_and_is_grey():
    add_camera()
    mat, _ = bsdf_material("Glow", "ShaderNodeBsdfToon")
    for i in range(2):
        cube(f"C{i}", location=(3 * i, 0, 0)).data.materials.append(mat)
    with pytest.warns(ExportWarning, match=r"'Glow'.*BSDF_TOON"):
        scene = export()
    assert len([w for w in scene.warnings if "Glow" in w]) == 1
    assert scene.materials.names == ["Glow"]
    assert scene.materials.kind[0] == DIFFUSE
    np.testing.assert_allclose(scene.materials.base_color[0], 0.8)


def test_linked_input_and_ignored_principled_features_warn():
    add_camera()
    mat, node = bsdf_material("Textured", "ShaderNodeBsdfPrincipled", distribution="GGX",
                              **{"Base Color": (0.1, 0.5, 0.9, 1), "Coat Weight": 0.5})
    tex = mat.node_tree.nodes.new("ShaderNodeTexGabor")
    mat.node_tree.links.new(tex.outputs[0], node.inputs["Base Color"])
    cube().data.materials.append(mat)
    with pytest.warns(ExportWarning) as record:
        scene = export()
    messages = [str(w.message) for w in record]
    assert any("'Textured'" in m and "Principled BSDF" in m and "Base Color" in m for m in messages)
    assert any("'Textured'" in m and "coat" in m for m in messages)
    np.testing.assert_allclose(scene.materials.base_color[0], (0.1, 0.5, 0.9), rtol=1e-6)
    assert scene.materials.kind[0] == PRINCIPLED


def test_specular_ior_level_renders_as_in_cycles():
    # three dielectric spheres at Specular IOR Level 0 (no specular layer), 0.2 and 0.9
    # under an HDRI: the level scales F0, which Tessera turns into an IOR at export
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    add_camera(location=(0, -9, 0))
    env_world(bpy.data.images.load(hdri("forest")))
    for i, level in enumerate((0.0, 0.2, 0.9)):
        mat, _ = bsdf_material(f"Level {level}", "ShaderNodeBsdfPrincipled", distribution="GGX",
                               **{"Base Color": (0.2, 0.3, 0.6, 1), "Roughness": 0.35,
                                  "Specular IOR Level": level, "IOR": 1.5})
        bpy.ops.mesh.primitive_uv_sphere_add(radius=1.0, location=(2.2 * (i - 1), 0, 0),
                                             segments=48, ring_count=24)
        bpy.ops.object.shade_smooth()
        bpy.context.object.data.materials.append(mat)
    bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 96, 32
    scene = export()
    assert not [w for w in scene.warnings if "specular" in w.lower()], scene.warnings
    assert scene.materials.ior[0] == 1.0 and scene.materials.ior[2] > 1.5
    ours = render_scene(scene, RenderSettings(samples=128, strategy="mis", light_samples=4,
                                              seed=2)).rgba[..., :3]
    cycles = render_cycles(samples=512)[0][..., :3]
    a, b = block_means(ours), block_means(cycles)
    err = np.abs(a - b) / np.maximum(b, 0.1 * b.mean())
    assert err.max() < 0.02, err.max()


def test_emission_is_exported_and_seen_by_the_camera_as_cycles_sees_it(tmp_path):
    # an Emission cube and a Principled one with emission, in front of a black world:
    # every pixel is emission only, so Tessera and Cycles must agree closely
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    add_camera(location=(1.5, -8, 0))
    glow, _ = bsdf_material("Glow", "ShaderNodeEmission", Color=(1, 0.5, 0.2, 1), Strength=3.0)
    warm, _ = bsdf_material("Warm", "ShaderNodeBsdfPrincipled", distribution="GGX",
                            **{"Emission Color": (0.2, 0.4, 1.0, 1), "Emission Strength": 2.0,
                               "Base Color": (0, 0, 0, 1), "Roughness": 1.0, "IOR": 1.0})
    cube("A").data.materials.append(glow)
    cube("B", location=(3, 0, 0)).data.materials.append(warm)
    bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 64, 48
    with pytest.warns(ExportWarning, match="lights nothing"):
        scene = export()
    np.testing.assert_allclose(scene.materials.emission, [[3, 1.5, 0.6], [0.4, 0.8, 2.0]], rtol=1e-6)
    ours = render_scene(scene, RenderSettings(samples=8, strategy="mis")).rgba[..., :3]
    cycles = render_cycles(samples=32)[0][..., :3]
    a, b = block_means(ours), block_means(cycles)
    assert np.abs(a - b).max() < 0.01 * max(b.max(), 1.0), np.abs(a - b).max()
    assert b.max() > 1.0                       # the glow is in the frame


# --------------------------------------------------------------------------- lights

def add_light(name, kind, **props):
    light = bpy.data.lights.new(name, kind)
    for key, value in props.items():
        setattr(light, key, value)
    obj = bpy.data.objects.new(name, light)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_sun_lamp_is_exported_with_cycles_strength_and_direction():
    add_camera()
    cube()
    sun = add_light("Key", "SUN", energy=4.0, color=(1.0, 0.5, 0.25), exposure=1.0,
                    angle=math.radians(2.0))
    sun.rotation_euler = (math.radians(30), 0.0, math.radians(60))
    bpy.context.view_layer.update()
    scene = export()
    assert len(scene.suns) == 1
    s = scene.suns[0]
    # the sun shines along its local -Z: toward it is +Z, rotated
    toward = np.array(sun.matrix_world.to_3x3() @ mathutils.Vector((0, 0, 1)))
    np.testing.assert_allclose(s.direction, toward / np.linalg.norm(toward), atol=1e-6)
    np.testing.assert_allclose(s.strength, np.array([1.0, 0.5, 0.25]) * 4.0 * 2.0, rtol=1e-6)
    assert s.angle == pytest.approx(math.radians(2.0))
    assert s.name == "Key" and not s.visible_to_camera and s.normalized
    assert not any("lamp" in w for w in scene.warnings)


def test_other_lamps_are_named_in_one_warning_and_a_temperature_sun_is_tinted():
    add_camera()
    cube()
    add_light("Bulb", "POINT", energy=100.0)
    add_light("Panel", "AREA", energy=50.0)
    warm = add_light("Warm", "SUN", energy=1.0, use_temperature=True, temperature=3000.0)
    with pytest.warns(ExportWarning, match=r"lamps .*'Bulb' \(point\).*'Panel' \(area\)"):
        scene = export()
    assert len([w for w in scene.warnings if "not rendered" in w]) == 1
    s, = scene.suns
    np.testing.assert_allclose(s.strength, np.array(warm.data.temperature_color)[:3], rtol=1e-6)
    assert s.strength[0] > s.strength[2]           # 3000 K is orange


def _foggy_cube(output: str):
    """A cube whose material also feeds `output` ("Volume" or "Displacement")."""
    mat, _ = bsdf_material("Foggy", "ShaderNodeBsdfDiffuse")
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    node = "ShaderNodeVolumePrincipled" if output == "Volume" else "ShaderNodeDisplacement"
    links.new(nodes.new(node).outputs[0],
              mat.node_tree.get_output_node("CYCLES").inputs[output])
    obj = cube()
    obj.data.materials.append(mat)
    return obj


def _world_volume():
    cube()
    world, _, _ = env_world(bpy.data.images.load(hdri("forest")))
    wout = world.node_tree.get_output_node("CYCLES")
    world.node_tree.links.new(world.node_tree.nodes.new("ShaderNodeVolumeScatter").outputs[0],
                              wout.inputs["Volume"])


def _light_linking():
    cube().light_linking.receiver_collection = bpy.data.collections.new("lit")


@pytest.mark.parametrize("build, expected", [
    (lambda: _foggy_cube("Volume"), "material 'Foggy': Volume output ignored"),
    (lambda: _foggy_cube("Displacement"), "material 'Foggy': Displacement output ignored"),
    (_world_volume, "world 'Env': Volume output ignored"),
    (_light_linking, "object 'Cube': light linking is ignored"),
], ids=["material-volume", "displacement", "world-volume", "light-linking"])
def test_each_ignored_feature_warns_once_by_name(build, expected):
    add_camera()
    build()
    with pytest.warns(ExportWarning):
        scene = export()
    said = [w for w in scene.warnings if expected in w]
    assert len(said) == 1, scene.warnings
    # and nothing else of the kind is claimed
    others = ("Volume output", "Displacement output", "light linking")
    assert not [w for w in scene.warnings if w not in said and any(o in w for o in others)]


def test_volume_and_displacement_of_one_material_share_a_warning():
    add_camera()
    obj = _foggy_cube("Volume")
    mat = obj.data.materials[0]
    mat.node_tree.links.new(mat.node_tree.nodes.new("ShaderNodeDisplacement").outputs[0],
                            mat.node_tree.get_output_node("CYCLES").inputs["Displacement"])
    with pytest.warns(ExportWarning):
        scene = export()
    assert "material 'Foggy': Volume and Displacement output ignored" in "\n".join(scene.warnings)


def test_hair_and_adaptive_subdivision_warn():
    add_camera()
    furry = cube()
    furry.name = "Furry"
    bpy.context.view_layer.objects.active = furry
    bpy.ops.object.particle_system_add()
    furry.particle_systems[0].settings.type = "HAIR"
    smooth = cube()
    smooth.name = "Smooth"
    md = smooth.modifiers.new("Subdivision", "SUBSURF")
    md.levels = md.render_levels = 1
    md.use_adaptive_subdivision = True
    with pytest.warns(ExportWarning):
        scene = export()
    text = "\n".join(scene.warnings)
    assert "object 'Furry': particle system 'ParticleSystem' renders as strands" in text
    assert "object 'Smooth': modifier 'Subdivision' adaptive subdivision is rendered at its render levels (1)" in text
    # the two cubes are still rendered, the subdivided one at its render level
    assert len(scene.positions) == 12 + 48


# --------------------------------------------------------------------------- camera

def test_camera_parameters():
    cam = add_camera(location=(1, -8, 3), rotation=(1.2, 0.1, 0.3))
    cam.scale = (2.0, 2.0, 2.0)  # must not leak into the camera frame
    d = cam.data
    d.lens, d.sensor_width, d.sensor_height, d.sensor_fit = 35.0, 30.0, 20.0, "VERTICAL"
    d.shift_x, d.shift_y, d.clip_start, d.clip_end = 0.1, -0.05, 0.5, 250.0
    r = bpy.context.scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = 200, 100, 50
    r.pixel_aspect_x, r.pixel_aspect_y = 2.0, 1.0
    c = export().camera
    assert (c.type, c.lens, c.sensor_width, c.sensor_height, c.sensor_fit) == \
        ("PERSP", 35.0, 30.0, 20.0, "VERTICAL")
    assert (c.shift_x, c.shift_y, c.clip_start, c.clip_end) == \
        pytest.approx((0.1, -0.05, 0.5, 250.0))
    assert (c.resolution_x, c.resolution_y, c.resolution_percentage, c.width, c.height) == \
        (200, 100, 50, 100, 50)
    assert (c.pixel_aspect_x, c.pixel_aspect_y) == (2.0, 1.0)
    expected = mathutils.Matrix.LocRotScale((1, -8, 3), mathutils.Euler((1.2, 0.1, 0.3)), None)
    assert c.matrix_world.dtype == np.float64 and c.matrix_world.shape == (4, 4)
    np.testing.assert_allclose(c.matrix_world, np.array(expected), atol=1e-6)

    d.type, d.ortho_scale = "ORTHO", 7.5
    c = export().camera
    assert (c.type, c.ortho_scale) == ("ORTHO", 7.5)
    d.type = "PANO"
    with pytest.raises(SceneError, match="PANO"):
        export()


def test_missing_camera_is_an_error():
    cube()
    bpy.context.scene.name = "Shot"
    with pytest.raises(SceneError, match="scene 'Shot' has no camera"):
        export()


# --------------------------------------------------------------------------- world

def test_packed_hdri_in_sample_matches_file():
    scene = export_file(os.path.join(SAMPLES, "diffuse.blend"))
    image = bpy.data.images["courtyard"]
    assert image.packed_file is not None
    # No machine path in the committed file: the paths are blend-relative labels.
    assert image.filepath_raw.startswith("//")
    assert all(p.filepath.startswith("//") for p in image.packed_files)
    ref = read_exr(hdri("courtyard"))[..., :3]
    # The bundled HDRIs hold a few negative pixels, which validate() zeroes.
    ref = np.where(np.isfinite(ref) & (ref >= 0), ref, 0.0)
    assert scene.world.image.shape == ref.shape
    np.testing.assert_array_equal(scene.world.image, ref)


def test_file_hdri_by_path_row0_top_and_mapping(tmp_path):
    # An asymmetric image (rows and columns distinguishable) written by OIIO, row 0 = top.
    h, w = 8, 16
    yy, xx = np.mgrid[0:h, 0:w]
    pixels = np.stack([yy / h, xx / w, np.full((h, w), 0.25)], axis=2).astype(np.float32) * 3
    path = str(tmp_path / "env.exr")
    write_image(path, pixels)
    add_camera()
    image = bpy.data.images.load(path)
    rotation = (0.3, -0.5, 1.2)
    world, bg, _ = env_world(image, mapping=dict(Rotation=rotation, Location=(0.1, 0.2, 0.3),
                                                 Scale=(1.0, 2.0, 3.0)))
    bg.inputs["Strength"].default_value = 2.5
    scene = export()
    assert image.packed_file is None
    np.testing.assert_array_equal(scene.world.image, pixels)
    assert scene.world.strength == pytest.approx(2.5)
    expected = np.array(mathutils.Euler(rotation, "XYZ").to_matrix())
    np.testing.assert_allclose(scene.world.rotation, expected, atol=1e-6)
    np.testing.assert_allclose(scene.world.mapping_location, (0.1, 0.2, 0.3), rtol=1e-6)
    np.testing.assert_allclose(scene.world.mapping_scale, (1.0, 2.0, 3.0))

    # Through a saved file referencing the image by path (not packed).
    blend = str(tmp_path / "env.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    np.testing.assert_array_equal(export_file(blend).world.image, pixels)


def test_missing_hdri_file_names_image(tmp_path):
    path = str(tmp_path / "gone.exr")
    write_image(path, np.ones((4, 8, 3), np.float32))
    add_camera()
    env_world(bpy.data.images.load(path))
    blend = str(tmp_path / "scene.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    os.remove(path)
    with pytest.raises(SceneError, match=r"'gone.exr'.*gone\.exr"):
        export_file(blend)


def test_world_constant_none_and_unsupported(tmp_path):
    add_camera()
    scene = export()  # read_factory_settings(use_empty) leaves no world
    assert scene.world.is_constant and np.all(scene.world.color == 0)

    world = bpy.data.worlds.new("Sky")
    bpy.context.scene.world = world
    bg = world.node_tree.nodes["Background"]
    bg.inputs["Color"].default_value = (0.2, 0.3, 0.4, 1)
    bg.inputs["Strength"].default_value = 1.5
    w = export().world
    np.testing.assert_allclose(w.color, (0.2, 0.3, 0.4), rtol=1e-6)
    assert w.strength == pytest.approx(1.5) and w.is_constant

    # a tree Tessera cannot read directly is baked by Cycles (tests/test_world_bake.py)
    sky = world.node_tree.nodes.new("ShaderNodeTexSky")
    world.node_tree.links.new(sky.outputs["Color"], bg.inputs["Color"])
    w = export().world
    assert not w.is_constant and w.image.shape == (512, 1024, 3) and w.strength == 1.0
    assert w.image.max() > 0


def test_mirror_ball_is_baked():
    add_camera()
    _, _, env = env_world(bpy.data.images.load(hdri("studio")))
    env.projection = "MIRROR_BALL"
    w = export().world
    assert w.image is not None and w.image.shape[1] == 2 * w.image.shape[0]


def test_8bit_srgb_image_is_linearised(tmp_path):
    values = np.arange(0, 256, 2, dtype=np.uint8)[:96].reshape(4, 8, 3)
    path = str(tmp_path / "env.png")
    write_image(path, values, fmt="uint8")
    add_camera()
    image = bpy.data.images.load(path)
    assert image.colorspace_settings.name == "sRGB" and not image.is_float
    env_world(image)
    c = values / 255.0
    linear = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    np.testing.assert_allclose(export().world.image, linear, atol=1e-6)
    image.colorspace_settings.name = "Non-Color"
    np.testing.assert_allclose(export().world.image, c, atol=1e-6)


# --------------------------------------------------------------------------- samples

@pytest.mark.parametrize("name", ["diffuse", "glossy", "occlusion", "principled", "sun_lamp",
                                  "textured", "sky_world", "leaf_cutout", "procedural"])
def test_sample_blends(name):
    path = os.path.join(SAMPLES, name + ".blend")
    assert os.path.getsize(path) < 4 * 1024 * 1024
    scene = export_file(path)
    s = bpy.context.scene
    r = s.render
    assert (r.resolution_x, r.resolution_y, r.resolution_percentage) == (320, 240, 100)
    cy = s.cycles
    assert (cy.max_bounces, cy.diffuse_bounces, cy.glossy_bounces, cy.transmission_bounces,
            cy.volume_bounces, cy.transparent_max_bounces) == (0,) * 6
    assert (cy.pixel_filter_type, cy.filter_width, cy.use_denoising, cy.use_adaptive_sampling,
            cy.device) == ("BOX", 1.0, False, False, "CPU")
    # self-contained: every image packed, or generated by Blender from its parameters
    assert all(img.packed_file is not None or img.source == "GENERATED" for img in bpy.data.images)
    # the bundled HDRIs are 1024 x 512; the sky world is baked at that size too
    assert scene.world.image is not None and scene.world.image.shape == (512, 1024, 3)
    assert scene.triangle_count > (8 if name == "leaf_cutout" else 100)
    # Only the core's cleaning of the bundled HDRIs' few negative pixels is expected.
    assert all("environment pixels" in w for w in scene.warnings), scene.warnings
    if name == "occlusion":
        assert scene.world.rotation[2, 2] == pytest.approx(1.0)
        assert not np.allclose(scene.world.rotation, np.eye(3))
        assert sum("PropsInstance" in n for n in scene.object_names) == 4
    if name == "glossy":
        assert GLOSSY in scene.materials.kind
    assert len(scene.suns) == (name == "sun_lamp")
    if name == "procedural":
        # the stone's noise (one texture for colour, roughness and bump) and the ground's
        assert [t.dimensions for t in scene.textures] == [3, 2]
        graphs = [g for g in scene.materials.graphs if g]
        assert sorted(sorted(g) for g in graphs) == [["base_color"],
                                                     ["base_color", "normal", "roughness"]]
    if name == "textured":
        # the grid under two mappings (two textures, its pixels read once and shared),
        # and the cube's normal map
        grid_a, grid_b, ridges = scene.textures
        assert grid_a.pixels.shape == (512, 512, 3) and grid_a.pixels is grid_b.pixels
        graphs = [g for g in scene.materials.graphs if g]
        assert sorted(sorted(g) for g in graphs) == [["base_color", "normal"],
                                                     ["base_color", "roughness"]]
        assert scene.uvs is not None and np.ptp(scene.uvs) > 0.5 and scene.tangents is not None
    if name == "leaf_cutout":
        leaf, = scene.textures
        assert leaf.has_alpha and (scene.materials.alpha == 1).all()
        assert any("alpha" in g for g in scene.materials.graphs)
    if name not in ("textured", "leaf_cutout", "procedural"):
        assert not scene.textures
    if name == "sun_lamp":
        assert scene.suns[0].angle == pytest.approx(math.radians(0.53))
    if name == "principled":
        assert set(scene.materials.kind) == {PRINCIPLED}
        np.testing.assert_allclose(scene.materials.ior, 1.45, rtol=1e-6)


def test_make_samples_writes_no_machine_path(tmp_path, monkeypatch):
    # Blender saves whole fixed-size path buffers, so a path once held by an image can
    # survive in the file after the visible path is changed. Build a sample world the way
    # make_samples.py does, save it uncompressed and search the bytes.
    monkeypatch.syspath_prepend(SAMPLES)
    import make_samples
    scene = make_samples.new_file("probe")
    make_samples.hdri_world(scene, "city", rotation=(0, 0, 30))
    path = str(tmp_path / "probe.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=False)
    with open(path, "rb") as f:
        data = f.read()
    install = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    assert b"studiolights" not in data and install.encode() not in data
    assert len(data) < 4 * 1024 * 1024
