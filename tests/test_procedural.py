"""Procedural textures: Cycles' Noise, Voronoi, Checker, Brick, Gradient, Wave, Magic and
White Noise Textures, value for value against Blender's own evaluation of the nodes
(Geometry Nodes runs the same code as Cycles), on materials against Cycles' renders, and
at the extremes."""
import itertools

import bpy
import numpy as np
import pytest

from tessera.core.procedural import (GRADIENT_TYPES, NOISE_TYPES, BrickTexture, CheckerTexture,
                                     GradientTexture, MagicTexture, NoiseTexture,
                                     VoronoiTexture, WaveTexture, WhiteNoiseTexture)
from tessera.core.voronoi import FEATURES, METRICS

DIMENSIONS = ("1D", "2D", "3D", "4D")


def blender_texture(points: np.ndarray, node_type: str, node_settings: dict, inputs: dict):
    """(Fac (n,), Color (n, 3)) of a texture node at `points`, evaluated by Blender's
    Geometry Nodes on a point cloud."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mesh = bpy.data.meshes.new("points")
    mesh.from_pydata(points.tolist(), [], [])
    obj = bpy.data.objects.new("points", mesh)
    bpy.context.scene.collection.objects.link(obj)
    tree = bpy.data.node_groups.new("texture", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    texture = nodes.new(node_type)
    for key, value in node_settings.items():
        setattr(texture, key, value)
    for key, value in inputs.items():
        next(s for s in texture.inputs if s.identifier == key).default_value = value
    links.new(nodes.new("GeometryNodeInputPosition").outputs[0],
              next(s for s in texture.inputs if s.identifier == "Vector"))
    geometry = nodes.new("NodeGroupInput").outputs[0]
    fac_socket = next(s for s in texture.outputs
                      if s.name in ("Fac", "Factor", "Value", "Distance" if node_settings.get(
                          "feature") != "N_SPHERE_RADIUS" else "Radius"))
    # (a Voronoi's edge and radius features have no Color: then it reads as black)
    color_socket = next((s for s in texture.outputs if s.name == "Color" and s.enabled), None)
    for name, output, kind in (("fac", fac_socket, "FLOAT"), ("col", color_socket, "FLOAT_VECTOR")):
        if output is None:
            continue
        store = nodes.new("GeometryNodeStoreNamedAttribute")
        store.data_type = kind
        store.inputs["Name"].default_value = name
        links.new(geometry, store.inputs["Geometry"])
        links.new(output, store.inputs["Value"])
        geometry = store.outputs[0]
    links.new(geometry, nodes.new("NodeGroupOutput").inputs[0])
    obj.modifiers.new("texture", "NODES").node_group = tree
    evaluated = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).data
    fac = np.array([a.value for a in evaluated.attributes["fac"].data])
    color = (np.array([a.vector[:] for a in evaluated.attributes["col"].data])
             if color_socket is not None else np.zeros((len(points), 3)))
    return fac, color


CASES = list(itertools.product(DIMENSIONS, sorted(NOISE_TYPES)))


@pytest.mark.parametrize("dimensions,noise_type", CASES)
def test_noise_texture_equals_blenders_own(dimensions, noise_type):
    # points on both sides of zero (negative lattice corners hash differently), a
    # fractional detail (the last octave blended in), distortion, and the seeded colour
    rng = np.random.default_rng(3)
    points = rng.random((400, 3)) * 4.0 - 2.0
    for normalize, detail, distortion in ((True, 2.0, 0.0), (False, 3.4, 0.7)):
        inputs = dict(Scale=3.3, Detail=detail, Roughness=0.6, Lacunarity=2.2,
                      Distortion=distortion, W=0.37, Offset=0.4, Gain=1.3)
        fac, color = blender_texture(points, "ShaderNodeTexNoise",
                                     dict(noise_dimensions=dimensions, noise_type=noise_type,
                                          normalize=normalize), inputs)
        texture = NoiseTexture(dimensions=int(dimensions[0]), noise_type=noise_type,
                               normalize=normalize, **{k.lower(): v for k, v in inputs.items()})
        # float32 in Blender, float64 here: agreement to float32 rounding of the domain
        scale = max(np.abs(color).max(), 1e-3)
        np.testing.assert_allclose(texture.lookup_value(points), fac, rtol=0, atol=1e-3 * scale)
        np.testing.assert_allclose(texture.lookup(points), color, rtol=0, atol=1e-3 * scale)
        if dimensions != "1D":                      # (1D reads W alone, one value)
            assert color.std() > 0.01 * scale      # the noise varies over the points


OTHERS = [("checker", "ShaderNodeTexChecker", {},
           dict(Color1=(0.9, 0.3, 0.1, 1.0), Color2=(0.1, 0.2, 0.7, 1.0), Scale=2.7),
           lambda: CheckerTexture(color1=(0.9, 0.3, 0.1), color2=(0.1, 0.2, 0.7), scale=2.7))]
OTHERS += [(f"gradient-{kind}", "ShaderNodeTexGradient", dict(gradient_type=kind), {},
            lambda kind=kind: GradientTexture(gradient_type=kind)) for kind in GRADIENT_TYPES]
OTHERS += [(f"wave-{wave}-{direction}-{profile}", "ShaderNodeTexWave",
            dict(wave_type=wave, bands_direction=direction if wave == "BANDS" else "X",
                 rings_direction=direction if wave == "RINGS" else "X", wave_profile=profile),
            dict(Scale=1.7, Distortion=distortion, Detail=3.5, **{"Detail Scale": 1.3,
                 "Detail Roughness": 0.6, "Phase Offset": 0.4}),
            lambda wave=wave, direction=direction, profile=profile, distortion=distortion:
            WaveTexture(wave_type=wave, bands_direction=direction if wave == "BANDS" else "X",
                        rings_direction=direction if wave == "RINGS" else "X",
                        wave_profile=profile, scale=1.7, distortion=distortion, detail=3.5,
                        detail_scale=1.3, detail_roughness=0.6, phase_offset=0.4))
            for wave, direction, profile, distortion in (
                ("BANDS", "X", "SIN", 0.0), ("BANDS", "DIAGONAL", "SAW", 2.0),
                ("BANDS", "Z", "TRI", 1.0), ("RINGS", "SPHERICAL", "SIN", 1.5),
                ("RINGS", "Y", "TRI", 0.0))]


BRICK = dict(Color1=(0.9, 0.3, 0.1, 1.0), Color2=(0.2, 0.6, 0.3, 1.0),
             Mortar=(0.1, 0.1, 0.4, 1.0), Scale=2.2, Bias=0.1, **{"Brick Width": 0.4,
             "Row Height": 0.3, "Mortar Size": 0.05})
OTHERS += [(f"brick-{label}", "ShaderNodeTexBrick", settings,
            dict(BRICK, **{"Mortar Smooth": smooth}),
            lambda settings=settings, smooth=smooth: BrickTexture(
                color1=(0.9, 0.3, 0.1), color2=(0.2, 0.6, 0.3), mortar=(0.1, 0.1, 0.4),
                scale=2.2, bias=0.1, brick_width=0.4, row_height=0.3, mortar_size=0.05,
                mortar_smooth=smooth, **settings))
           for label, settings, smooth in (
               ("default", {}, 0.1), ("sharp", {}, 0.0),
               ("squashed", dict(offset=0.3, offset_frequency=3, squash=0.6,
                                 squash_frequency=2), 0.5))]
OTHERS += [(f"magic-{depth}", "ShaderNodeTexMagic", dict(turbulence_depth=depth),
            dict(Scale=1.3, Distortion=distortion),
            lambda depth=depth, distortion=distortion: MagicTexture(
                turbulence_depth=depth, scale=1.3, distortion=distortion))
           for depth, distortion in ((0, 1.0), (2, 1.0), (5, 2.5), (10, 1.5), (3, 1.8))]
OTHERS += [(f"white-noise-{d}", "ShaderNodeTexWhiteNoise", dict(noise_dimensions=d), dict(W=0.37),
            lambda d=d: WhiteNoiseTexture(dimensions=int(d[0]), w=0.37)) for d in DIMENSIONS]
VORONOI = [(d, feature, "EUCLIDEAN") for d in DIMENSIONS for feature in FEATURES]
VORONOI += [("3D", feature, metric) for feature in ("F1", "F2", "SMOOTH_F1")
            for metric in METRICS[1:]] + [("2D", "F1", "MINKOWSKI")]
OTHERS += [(f"voronoi-{d}-{feature}-{metric}", "ShaderNodeTexVoronoi",
            dict(voronoi_dimensions=d, feature=feature, distance=metric,
                 normalize=feature != "F2"),
            dict(Scale=2.3, Detail=detail, Roughness=0.6, Lacunarity=2.1, Smoothness=0.7,
                 Exponent=1.7, Randomness=0.9, W=0.37),
            lambda d=d, feature=feature, metric=metric, detail=detail: VoronoiTexture(
                dimensions=int(d[0]), feature=feature, distance=metric,
                normalize=feature != "F2", scale=2.3, detail=detail, roughness=0.6,
                lacunarity=2.1, smoothness=0.7, exponent=1.7, randomness=0.9, w=0.37))
            for (d, feature, metric), detail in zip(VORONOI, itertools.cycle((0.0, 2.5, 1.0)))]


@pytest.mark.parametrize("case", OTHERS, ids=[c[0] for c in OTHERS])
def test_other_procedural_textures_equal_blenders_own(case):
    _, node_type, settings, inputs, make = case
    rng = np.random.default_rng(5)
    points = rng.random((400, 3)) * 2.4 - 1.2
    fac, color = blender_texture(points, node_type, settings, inputs)
    texture = make()
    ours_fac, ours_color = texture.lookup_value(points), texture.lookup(points)
    # a point within float32 rounding of a cell's or band's edge may fall either side
    agree = np.abs(ours_fac - fac) < 1e-4
    assert agree.mean() > 0.99, agree.mean()
    np.testing.assert_allclose(ours_color[agree], color[agree], atol=1e-4)
    if "1D" not in case[0]:                             # (1D reads W alone)
        assert fac.std() > 0.02                         # the texture varies


def noise_plane_blend(tmp_path, wire):
    """The textured plane (Principled), its image texture unlinked; `wire(tree, bsdf)`
    adds the noise; lit by the studio HDRI."""
    from test_textures import studio_lit, textured_plane_blend
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "png-srgb", "principled")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    bsdf = next(n for n in tree.nodes if n.type == "BSDF_PRINCIPLED")
    image = tree.nodes["Image Texture"]
    for link in list(image.outputs["Color"].links):
        tree.links.remove(link)
    wire(tree, bsdf)
    return studio_lit(path)


def _generated_colour_and_roughness(tree, bsdf):
    # the default Vector (Generated), Color on the base colour and Fac on roughness
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value, noise.inputs["Detail"].default_value = 4.0, 3.5
    noise.inputs["Distortion"].default_value = 0.3
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    tree.links.new(noise.outputs[0], bsdf.inputs["Roughness"])


def _uv_mapped_2d(tree, bsdf):
    # 2D noise on the UV map through the plane's Mapping node, into the base colour
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.noise_dimensions = "2D"
    noise.inputs["Scale"].default_value = 6.0
    tree.links.new(tree.nodes["Mapping"].outputs["Vector"], noise.inputs["Vector"])
    tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])


def _object_ridged_metal(tree, bsdf):
    # ridged multifractal on Object coordinates, thresholded into a metallic mask
    noise = tree.nodes.new("ShaderNodeTexNoise")
    noise.noise_type = "RIDGED_MULTIFRACTAL"
    noise.inputs["Scale"].default_value = 2.5
    coords = tree.nodes["Texture Coordinate"]
    tree.links.new(coords.outputs["Object"], noise.inputs["Vector"])
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[1].position = 0.3, 0.6
    tree.links.new(noise.outputs[0], ramp.inputs["Fac"])
    tree.links.new(ramp.outputs["Color"], bsdf.inputs["Metallic"])
    bsdf.inputs["Base Color"].default_value = (0.9, 0.6, 0.3, 1.0)
    bsdf.inputs["Roughness"].default_value = 0.3


def _checker_colour(tree, bsdf):
    checker = tree.nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = 3.0
    checker.inputs["Color1"].default_value = (0.8, 0.3, 0.1, 1.0)
    tree.links.new(checker.outputs["Color"], bsdf.inputs["Base Color"])


def _wave_and_gradient(tree, bsdf):
    # distorted spherical rings on the colour, a spherical gradient on Object coordinates
    # into the roughness
    wave, gradient = tree.nodes.new("ShaderNodeTexWave"), tree.nodes.new("ShaderNodeTexGradient")
    wave.wave_type, wave.rings_direction = "RINGS", "SPHERICAL"
    wave.inputs["Scale"].default_value, wave.inputs["Distortion"].default_value = 1.5, 3.0
    gradient.gradient_type = "QUADRATIC_SPHERE"
    tree.links.new(tree.nodes["Texture Coordinate"].outputs["Object"], gradient.inputs["Vector"])
    tree.links.new(wave.outputs["Color"], bsdf.inputs["Base Color"])
    tree.links.new(gradient.outputs[1], bsdf.inputs["Roughness"])


def _voronoi_cells(tree, bsdf):
    # 3D F1 cells: their colour on the base colour, the distance on roughness
    cells = tree.nodes.new("ShaderNodeTexVoronoi")
    cells.inputs["Scale"].default_value = 4.0
    tree.links.new(cells.outputs["Color"], bsdf.inputs["Base Color"])
    tree.links.new(cells.outputs["Distance"], bsdf.inputs["Roughness"])


def _voronoi_cracks(tree, bsdf):
    # 2D distance to the cells' edges on the UV map, through a ramp: dark cracks
    cells = tree.nodes.new("ShaderNodeTexVoronoi")
    cells.voronoi_dimensions, cells.feature = "2D", "DISTANCE_TO_EDGE"
    cells.inputs["Scale"].default_value = 5.0
    tree.links.new(tree.nodes["Texture Coordinate"].outputs["UV"], cells.inputs["Vector"])
    ramp = tree.nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].color = (0.05, 0.05, 0.05, 1.0)
    ramp.color_ramp.elements[1].position = 0.1
    tree.links.new(cells.outputs["Distance"], ramp.inputs["Fac"])
    tree.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])


def _brick_wall(tree, bsdf):
    # bricks on the UV map: their colours and mortar on the base colour, the mortar's
    # share on the roughness
    bricks = tree.nodes.new("ShaderNodeTexBrick")
    bricks.inputs["Scale"].default_value = 3.0
    tree.links.new(tree.nodes["Texture Coordinate"].outputs["UV"], bricks.inputs["Vector"])
    tree.links.new(bricks.outputs["Color"], bsdf.inputs["Base Color"])
    tree.links.new(bricks.outputs[1], bsdf.inputs["Roughness"])


def _magic_colour(tree, bsdf):
    magic = tree.nodes.new("ShaderNodeTexMagic")
    magic.turbulence_depth = 4
    magic.inputs["Scale"].default_value = 1.2
    tree.links.new(magic.outputs["Color"], bsdf.inputs["Base Color"])


WIRINGS = {"generated-colour-roughness": _generated_colour_and_roughness,
           "uv-mapping-2d": _uv_mapped_2d, "object-ridged-metallic": _object_ridged_metal,
           "checker": _checker_colour, "wave-and-gradient": _wave_and_gradient,
           "voronoi-cells": _voronoi_cells, "voronoi-cracks": _voronoi_cracks,
           "brick-wall": _brick_wall, "magic": _magic_colour}


@pytest.mark.parametrize("wiring", list(WIRINGS))
def test_noise_on_a_material_agrees_with_cycles(tmp_path, wiring):
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    path = noise_plane_blend(tmp_path, WIRINGS[wiring])
    scene = export.export_file(path)
    assert scene.textures and not any(hasattr(t, "pixels") for t in scene.textures)
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    settings = RenderSettings(samples=128, strategy="mis", seed=1, light_samples=2)
    ours = block_means(render_scene(scene, settings).rgba[..., :3])
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = block_means(render_cycles(samples=512)[0][..., :3])
    assert cycles.std() > 0.05 * cycles.mean()          # the noise shows
    assert abs(ours.mean() / cycles.mean() - 1) < 0.01
    rel = np.abs(ours - cycles) / np.maximum(cycles, 0.02)
    assert rel.mean() < 0.01 and rel.max() < 0.04, (rel.mean(), rel.max())


@pytest.mark.parametrize("coordinates,uv_map", [("Generated", True), ("Object", True),
                                                 ("Generated", False)])
def test_a_bump_over_noise_agrees_with_cycles(tmp_path, coordinates, uv_map):
    # a noise height on 3D coordinates bumps along the surface, with or without a UV map
    # (none: a tangent pair stands in for the UVs' gradients); unbumped it is far off
    import copy
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles

    def wire(tree, bsdf):
        noise, bump = tree.nodes.new("ShaderNodeTexNoise"), tree.nodes.new("ShaderNodeBump")
        noise.inputs["Scale"].default_value, bump.inputs["Distance"].default_value = 3.0, 0.1
        tree.links.new(tree.nodes["Texture Coordinate"].outputs[coordinates], noise.inputs["Vector"])
        tree.links.new(noise.outputs[0], bump.inputs["Height"])
        tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
        bsdf.inputs["Roughness"].default_value = 0.3
    path = noise_plane_blend(tmp_path, wire)
    if not uv_map:
        bpy.ops.wm.open_mainfile(filepath=path)
        mesh = bpy.data.objects["Plane"].data
        mesh.uv_layers.remove(mesh.uv_layers[0])
        bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = export.export_file(path)
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    flat = copy.copy(scene)
    flat.materials = copy.copy(scene.materials)
    flat.materials.graphs = [{}]
    settings = RenderSettings(samples=128, strategy="mis", seed=1, light_samples=2)
    ours, plain = (block_means(render_scene(s, settings).rgba[..., :3]) for s in (scene, flat))
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = block_means(render_cycles(samples=512)[0][..., :3])
    rel, rel_flat = (float((np.abs(x - cycles) / np.maximum(cycles, 0.02)).mean())
                     for x in (ours, plain))
    assert rel < 0.01, rel
    assert rel_flat > 5 * rel, (rel_flat, rel)


def test_roughness_levels_come_from_the_surfaces_the_texture_is_on(tmp_path):
    # a linear gradient along the plane's Object x (-1 to 1) on its roughness: half the
    # plane is 0, the rest spreads over (0, 1]. The UV square alone ((u, v, 0)) would give
    # values spread evenly over [0, 1]
    from tessera.addon import export
    from tessera.core.shader_graph import MaterialInputs

    def wire(tree, bsdf):
        gradient = tree.nodes.new("ShaderNodeTexGradient")
        tree.links.new(tree.nodes["Texture Coordinate"].outputs["Object"], gradient.inputs["Vector"])
        tree.links.new(gradient.outputs[1], bsdf.inputs["Roughness"])
    scene = export.export_file(noise_plane_blend(tmp_path, wire))
    inputs = MaterialInputs(scene.materials.graphs, scene.textures)
    on_surface, on_uv_square = inputs.roughness_samples(0, scene), inputs.roughness_samples(0)
    assert abs((on_surface == 0).mean() - 0.5) < 0.05
    assert abs(np.median(on_surface[on_surface > 0]) - 0.5) < 0.05
    assert (on_uv_square == 0).mean() < 0.05


def test_a_procedural_input_is_folded_or_reported(tmp_path):
    # a Scale from a Value node through a Math node is folded to its value; one from an
    # image varies over the surface: reported once, and the base colour keeps its value
    from tessera.addon import export

    def folded(tree, bsdf):
        noise, value = tree.nodes.new("ShaderNodeTexNoise"), tree.nodes.new("ShaderNodeValue")
        double = tree.nodes.new("ShaderNodeMath")
        double.operation, double.inputs[1].default_value = "MULTIPLY", 2.0
        value.outputs[0].default_value = 1.75
        tree.links.new(value.outputs[0], double.inputs[0])
        tree.links.new(double.outputs[0], noise.inputs["Scale"])
        tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    scene = export.export_file(noise_plane_blend(tmp_path, folded))
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    noise, = scene.textures
    assert noise.scale == 3.5

    def varying(tree, bsdf):
        noise = tree.nodes.new("ShaderNodeTexNoise")
        tree.links.new(tree.nodes["Image Texture"].outputs["Color"], noise.inputs["Scale"])
        tree.links.new(noise.outputs["Color"], bsdf.inputs["Base Color"])
    scene = export.export_file(noise_plane_blend(tmp_path, varying))
    said = [w for w in scene.warnings if "Scale varying" in w]
    assert len(said) == 1 and "Base Color" in said[0], scene.warnings
    assert not scene.materials.graphs[0]
    assert not scene.textures           # the image read for the given-up graph is dropped


def test_a_geometry_position_drives_a_texture_as_in_cycles(tmp_path):
    # the Geometry node's Position (world space) into a Voronoi on the colour and a Noise
    # height through a Bump, on the turned plane
    from tessera.addon import export

    def wire(tree, bsdf):
        position = tree.nodes.new("ShaderNodeNewGeometry").outputs["Position"]
        cells, noise = tree.nodes.new("ShaderNodeTexVoronoi"), tree.nodes.new("ShaderNodeTexNoise")
        bump = tree.nodes.new("ShaderNodeBump")
        cells.inputs["Scale"].default_value, noise.inputs["Scale"].default_value = 3.0, 4.0
        bump.inputs["Distance"].default_value = 0.1
        for texture in (cells, noise):
            tree.links.new(position, texture.inputs["Vector"])
        tree.links.new(cells.outputs["Color"], bsdf.inputs["Base Color"])
        tree.links.new(noise.outputs[0], bump.inputs["Height"])
        tree.links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    path = noise_plane_blend(tmp_path, wire)
    bpy.ops.wm.open_mainfile(filepath=path)
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler, plane.location = (0.2, 0.0, 0.5), (0.3, -0.2, 0.0)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = export.export_file(path)
    assert {t.coordinates for t in scene.textures} == {"Position"}
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    from test_textures import differences_from_cycles
    rel, = differences_from_cycles(path, scene)
    assert rel < 0.01, rel


def test_noise_texture_rejects_what_the_node_cannot_be():
    with pytest.raises(ValueError, match="5D"):
        NoiseTexture(dimensions=5)
    with pytest.raises(ValueError, match="F3"):
        VoronoiTexture(feature="F3")
    # Cycles clamps Detail to 0-15 and Roughness to >= 0 before evaluating
    t = NoiseTexture(detail=40.0, roughness=-1.0)
    assert t.detail == 15.0 and t.roughness == 0.0


@pytest.mark.parametrize("compiled", [True, False])
def test_procedural_textures_stay_finite_at_the_extremes(monkeypatch, compiled):
    # vectors that are not finite or far out, huge scales and 15 octaves of lacunarity
    # 5: every output finite, no warning (a lattice index that overflowed would warn)
    import warnings
    from tessera.core import jit
    monkeypatch.setattr(jit, "enabled", compiled and jit.prepare_render())
    vectors = np.array([[np.nan, 0.0, 0.0], [np.inf, 1.0, 1.0], [-np.inf, 0.0, 2.0],
                        [1e12, -1e12, 3.0], [1e300, 0.0, 0.0], [0.3, 0.2, 0.1]])
    textures = [NoiseTexture(scale=1e10, detail=15.0, lacunarity=5.0),
                NoiseTexture(dimensions=4, distortion=2.0),
                VoronoiTexture(scale=1e10, detail=15.0, lacunarity=5.0),
                VoronoiTexture(dimensions=2, feature="SMOOTH_F1", smoothness=0.0),
                VoronoiTexture(dimensions=1, feature="N_SPHERE_RADIUS", scale=1e20),
                VoronoiTexture(dimensions=4, feature="DISTANCE_TO_EDGE", detail=3.0),
                CheckerTexture(scale=1e20), BrickTexture(scale=1e20, row_height=0.0),
                GradientTexture(gradient_type="RADIAL"),
                MagicTexture(scale=1e20, turbulence_depth=10),
                WhiteNoiseTexture(dimensions=4),
                WaveTexture(distortion=1.0, scale=1e10, detail=15.0)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for texture in textures:
            assert np.isfinite(texture.lookup_value(vectors)).all(), texture
            assert np.isfinite(texture.lookup(vectors)).all(), texture


# --------------------------------------------------------------------------- vectors

def _noise_distorted_uvs(tree, bsdf):
    # the classic: the UV mixed a little with a noise's colour, into the image's Vector
    noise, mix = tree.nodes.new("ShaderNodeTexNoise"), tree.nodes.new("ShaderNodeMix")
    mix.data_type = "VECTOR"
    mix.inputs["Factor"].default_value = 0.15
    noise.inputs["Scale"].default_value = 3.0
    uv = tree.nodes["Texture Coordinate"].outputs["UV"]
    tree.links.new(uv, noise.inputs["Vector"])
    tree.links.new(uv, next(s for s in mix.inputs if s.identifier == "A_Vector"))
    tree.links.new(noise.outputs["Color"], next(s for s in mix.inputs if s.identifier == "B_Vector"))
    image = tree.nodes["Image Texture"]
    tree.links.new(next(s for s in mix.outputs if s.identifier == "Result_Vector"),
                   image.inputs["Vector"])
    tree.links.new(image.outputs["Color"], bsdf.inputs["Base Color"])


def _vector_maths_into_voronoi(tree, bsdf):
    # Object coordinates scaled, offset and taken through a TEXTURE Mapping into a Voronoi
    scale, add = tree.nodes.new("ShaderNodeVectorMath"), tree.nodes.new("ShaderNodeVectorMath")
    scale.operation, add.operation = "SCALE", "ADD"
    scale.inputs["Scale"].default_value = 2.5
    add.inputs[1].default_value = (0.3, -0.2, 0.7)
    mapping = tree.nodes.new("ShaderNodeMapping")
    mapping.vector_type = "TEXTURE"
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, 0.6)
    mapping.inputs["Scale"].default_value = (1.3, 0.8, 1.0)
    cells = tree.nodes.new("ShaderNodeTexVoronoi")
    tree.links.new(tree.nodes["Texture Coordinate"].outputs["Object"], scale.inputs[0])
    tree.links.new(scale.outputs["Vector"], add.inputs[0])
    tree.links.new(add.outputs["Vector"], mapping.inputs["Vector"])
    tree.links.new(mapping.outputs["Vector"], cells.inputs["Vector"])
    tree.links.new(cells.outputs["Color"], bsdf.inputs["Base Color"])


def _separate_and_combine(tree, bsdf):
    # a Voronoi over (3 z, a noise's Fac, x) of the Object coordinates: Separate XYZ,
    # Math and Combine XYZ; its colour through the length of the coordinates' offset
    coords = tree.nodes["Texture Coordinate"].outputs["Object"]
    split, join = tree.nodes.new("ShaderNodeSeparateXYZ"), tree.nodes.new("ShaderNodeCombineXYZ")
    triple, noise = tree.nodes.new("ShaderNodeMath"), tree.nodes.new("ShaderNodeTexNoise")
    triple.operation, triple.inputs[1].default_value = "MULTIPLY", 3.0
    tree.links.new(coords, split.inputs["Vector"])
    tree.links.new(coords, noise.inputs["Vector"])
    tree.links.new(split.outputs["Z"], triple.inputs[0])
    tree.links.new(triple.outputs[0], join.inputs["X"])
    tree.links.new(noise.outputs[0], join.inputs["Y"])
    tree.links.new(split.outputs["X"], join.inputs["Z"])
    cells = tree.nodes.new("ShaderNodeTexVoronoi")
    tree.links.new(join.outputs["Vector"], cells.inputs["Vector"])
    length, mix = tree.nodes.new("ShaderNodeVectorMath"), tree.nodes.new("ShaderNodeMix")
    length.operation = "LENGTH"
    mix.data_type = "RGBA"
    tree.links.new(coords, length.inputs[0])
    tree.links.new(length.outputs["Value"], mix.inputs["Factor"])
    tree.links.new(cells.outputs["Color"], next(s for s in mix.inputs if s.identifier == "A_Color"))
    tree.links.new(next(s for s in mix.outputs if s.identifier == "Result_Color"),
                   bsdf.inputs["Base Color"])


VECTOR_WIRINGS = {"noise-distorted-uvs": _noise_distorted_uvs,
                  "vector-maths-into-voronoi": _vector_maths_into_voronoi,
                  "separate-and-combine": _separate_and_combine}


def _without_vectors(graph):
    """The graph with every texture reading its own coordinates instead of a vector graph."""
    import dataclasses
    changes = {f.name: _without_vectors(getattr(graph, f.name))
               for f in dataclasses.fields(graph)
               if dataclasses.is_dataclass(getattr(graph, f.name))}
    if hasattr(graph, "vector") and hasattr(graph, "texture"):
        changes["vector"] = None
    return dataclasses.replace(graph, **changes)


@pytest.mark.parametrize("wiring", list(VECTOR_WIRINGS))
def test_a_texture_vector_from_other_nodes_agrees_with_cycles(tmp_path, wiring):
    # the Vector is a graph of its own; with the texture's plain coordinates in its place
    # the image is far off
    import dataclasses
    from tessera.addon import export
    from test_textures import differences_from_cycles
    path = noise_plane_blend(tmp_path, VECTOR_WIRINGS[wiring])
    scene = export.export_file(path)
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    from tessera.core.shader_graph import Texture, contains
    graph = scene.materials.graphs[0]["base_color"]
    assert contains(graph, lambda g: isinstance(g, Texture) and g.vector is not None)
    plain = dataclasses.replace(scene, materials=dataclasses.replace(
        scene.materials, graphs=[{"base_color": _without_vectors(graph)}]))
    rel, wrong = differences_from_cycles(path, scene, plain)
    assert rel < 0.01, rel
    assert wrong > 5 * rel, (wrong, rel)


def test_coordinates_straight_into_a_shader_input_are_reported(tmp_path):
    from tessera.addon import export

    def wire(tree, bsdf):
        tree.links.new(tree.nodes["Texture Coordinate"].outputs["Generated"],
                       bsdf.inputs["Base Color"])
    scene = export.export_file(noise_plane_blend(tmp_path, wire))
    assert any("coordinates straight" in w for w in scene.warnings), scene.warnings
    assert not scene.materials.graphs[0]
