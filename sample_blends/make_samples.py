"""Build the sample scenes: small .blend files lit by one of Blender's bundled HDRIs.

    python sample_blends/make_samples.py [OUTDIR] [--scenes NAME ...]
        (default: this directory, every scene)

The first nine (diffuse, glossy, occlusion, principled, sun_lamp, textured, sky_world,
leaf_cutout, procedural) are 320x240 test scenes (sun_lamp adds a sun lamp to its HDRI;
textured has image textures on colour, roughness and normals; sky_world a Sky Texture
world; leaf_cutout alpha cut-outs; procedural Noise Textures, a bump among them); the
benchmark scenes (metal_sun, window_room, character, clutter) are 640x480, with 10k-200k
triangles, for what users light with HDRIs (benchmarks/equal_time.py).

Each HDRI is packed into its .blend, so the files are self-contained. The render settings
make Cycles compute what Tessera computes, for reference renders: direct lighting from the
world only (all bounces 0), a 1-pixel box filter, no denoising or adaptive sampling, CPU.
Everything is built from fixed numbers, so the files are the same on every run.
"""
from __future__ import annotations

import math
import os
import sys

import bpy
from mathutils import Vector

HERE = os.path.dirname(os.path.abspath(__file__))
RESOLUTION = (320, 240)
REFERENCE_SAMPLES = 1024


# --------------------------------------------------------------------------- helpers

def new_file(name: str, resolution=RESOLUTION) -> bpy.types.Scene:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.name = name
    r = scene.render
    r.engine = "CYCLES"
    r.resolution_x, r.resolution_y = resolution
    r.resolution_percentage = 100
    r.pixel_aspect_x = r.pixel_aspect_y = 1.0
    r.film_transparent = False
    r.use_motion_blur = False
    r.filepath = "//render/" + name  # relative: no machine path in the file
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    scene.view_settings.view_transform = "Standard"  # compare radiance, not a film look
    c = scene.cycles
    c.device = "CPU"
    c.samples = REFERENCE_SAMPLES
    c.use_adaptive_sampling = False
    c.use_denoising = False
    c.use_preview_denoising = False
    c.max_bounces = 0
    c.diffuse_bounces = c.glossy_bounces = c.transmission_bounces = 0
    c.volume_bounces = c.transparent_max_bounces = 0
    c.pixel_filter_type = "BOX"
    c.filter_width = 1.0
    c.sample_clamp_direct = c.sample_clamp_indirect = 0.0  # no clamping: unbiased reference
    c.seed = 0
    bpy.context.view_layer.cycles.use_denoising = False
    return scene


def hdri_world(scene, hdri: str, strength: float = 1.0, rotation=None) -> bpy.types.World:
    """Background <- Environment Texture (packed bundled HDRI) [<- Mapping <- Generated]."""
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    with open(os.path.join(folder, hdri + ".exr"), "rb") as f:
        data = f.read()
    # Pack the file's bytes into an image that never held the machine path (images.load
    # would leave it in the file: Blender saves the whole fixed-size path buffer).
    image = bpy.data.images.new(hdri, 1, 1, float_buffer=True)
    image.source = "FILE"
    image.filepath_raw = "//" + hdri + ".exr"  # only a label: the pixels are packed
    image.pack(data=data, data_len=len(data))
    image.colorspace_settings.name = "Linear Rec.709"
    world = bpy.data.worlds.new(hdri)
    scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputWorld")
    bg = nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = strength
    env = nodes.new("ShaderNodeTexEnvironment")
    env.image = image
    links.new(env.outputs["Color"], bg.inputs["Color"])
    links.new(bg.outputs["Background"], out.inputs["Surface"])
    if rotation is not None:
        coords = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.vector_type = "POINT"
        mapping.inputs["Rotation"].default_value = [math.radians(a) for a in rotation]
        links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    for x, node in enumerate((out, bg, env) + ((mapping, coords) if rotation else ())):
        node.location = (-250 * x, 0)
    return world


def material(name: str, kind: str, **inputs) -> bpy.types.Material:
    """A material whose Surface is one BSDF node with the given input values."""
    mat = bpy.data.materials.new(name)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new({"diffuse": "ShaderNodeBsdfDiffuse", "glossy": "ShaderNodeBsdfGlossy",
                      "principled": "ShaderNodeBsdfPrincipled"}[kind])
    bsdf.location = (-300, 0)
    if kind != "diffuse":
        bsdf.distribution = "GGX"  # Tessera's microfacet model; default is multiscatter
    for key, value in inputs.items():
        bsdf.inputs[key].default_value = value
    links.new(bsdf.outputs[0], out.inputs["Surface"])
    colour = inputs.get("Color", inputs.get("Base Color"))
    if colour is not None:
        mat.diffuse_color = colour  # viewport colour
    return mat


def rgba(r, g, b):
    return (r, g, b, 1.0)


def link(obj, collection=None):
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def mesh_object(name: str, op, mat=None, smooth=False, subdivide=0, collection=None, **kw):
    """A primitive from a bpy.ops.mesh operator, moved to `collection` if given."""
    op(**kw)
    obj = bpy.context.object
    obj.name = obj.data.name = name
    if smooth:
        obj.data.shade_smooth()
    if subdivide:
        mod = obj.modifiers.new("Subdivision", "SUBSURF")
        mod.levels = mod.render_levels = subdivide  # same in viewport and render
    if mat is not None:
        obj.data.materials.append(mat)
    if collection is not None:
        for c in list(obj.users_collection):
            c.objects.unlink(obj)
        collection.objects.link(obj)
    return obj


def uv_sphere(name: str, mat, segments=32, rings=16, radius=1.0, location=(0, 0, 0),
              smooth=True, subdivide=0, collection=None) -> bpy.types.Object:
    """A UV sphere built from arrays: primitive_uv_sphere_add merges its poles in a
    run-dependent vertex order, which would make the files differ between runs."""
    verts = [(0.0, 0.0, radius)]
    for i in range(1, rings):
        theta = math.pi * i / rings
        for j in range(segments):
            phi = 2.0 * math.pi * j / segments
            verts.append((radius * math.sin(theta) * math.cos(phi),
                          radius * math.sin(theta) * math.sin(phi), radius * math.cos(theta)))
    verts.append((0.0, 0.0, -radius))
    bottom = len(verts) - 1

    def ring(i, j):  # vertex j (mod segments) of latitude ring i (1 .. rings-1)
        return 1 + (i - 1) * segments + j % segments
    faces = [(0, ring(1, j), ring(1, j + 1)) for j in range(segments)]
    faces += [(ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), ring(i, j + 1))
              for i in range(1, rings - 1) for j in range(segments)]
    faces += [(ring(rings - 1, j + 1), ring(rings - 1, j), bottom) for j in range(segments)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.validate()
    if smooth:
        mesh.shade_smooth()
    if mat is not None:
        mesh.materials.append(mat)
    obj = link(bpy.data.objects.new(name, mesh), collection)
    obj.location = location
    if subdivide:
        mod = obj.modifiers.new("Subdivision", "SUBSURF")
        mod.levels = mod.render_levels = subdivide
    return obj


def box_room(name: str, size, mat) -> bpy.types.Object:
    """Floor, ceiling and three walls of a box, open towards -Y (single-sided quads)."""
    sx, sy, sz = size
    v = [(-sx, -sy, 0), (sx, -sy, 0), (sx, sy, 0), (-sx, sy, 0),
         (-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)]
    # Faces wound so their normals point into the room.
    faces = [(0, 1, 2, 3), (4, 7, 6, 5), (3, 2, 6, 7), (0, 3, 7, 4), (1, 5, 6, 2)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(v, [], faces)
    mesh.validate()
    mesh.materials.append(mat)
    return link(bpy.data.objects.new(name, mesh))


def camera(scene, location, target, lens=50.0) -> bpy.types.Object:
    data = bpy.data.cameras.new("Camera")
    data.lens = lens
    data.sensor_fit = "AUTO"
    data.clip_start, data.clip_end = 0.1, 100.0
    cam = link(bpy.data.objects.new("Camera", data))
    cam.location = location
    direction = Vector(target) - Vector(location)
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    return cam


def ground(mat, size=20.0):
    return mesh_object("Ground", bpy.ops.mesh.primitive_plane_add, mat, size=size)


def save(outdir: str, name: str) -> str:
    path = os.path.join(outdir, name + ".blend")
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True, relative_remap=False)
    return path


# --------------------------------------------------------------------------- scenes

def diffuse(outdir):
    scene = new_file("diffuse")
    hdri_world(scene, "courtyard")
    uv_sphere("Sphere", material("SphereDiffuse", "diffuse", Color=rgba(0.8, 0.35, 0.2)),
              subdivide=1, location=(0, 0, 1.0))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.5, 0.5, 0.5)))
    camera(scene, (0.0, -6.5, 2.6), (0, 0, 0.8))
    return save(outdir, "diffuse")


def glossy(outdir):
    scene = new_file("glossy")
    hdri_world(scene, "city")
    monkey = mesh_object("Suzanne", bpy.ops.mesh.primitive_monkey_add,
                         material("GlossyGGX", "glossy", Color=rgba(0.9, 0.9, 0.9), Roughness=0.2),
                         smooth=True, subdivide=2, size=2.0, location=(0, 0, 1.0))
    monkey.rotation_euler = (math.radians(-20), 0, math.radians(15))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.45, 0.45, 0.45)))
    camera(scene, (1.2, -6.0, 2.2), (0, 0, 0.9))
    return save(outdir, "glossy")


def occlusion(outdir):
    """A room open on one side with pillars (an Array modifier and collection instances)
    inside; the only light enters through the opening. The world uses a rotated Mapping."""
    scene = new_file("occlusion")
    hdri_world(scene, "sunset", rotation=(0.0, 0.0, 120.0))
    wall = material("Walls", "diffuse", Color=rgba(0.75, 0.75, 0.7))
    box_room("Room", (3.0, 3.0, 3.0), wall)
    pillar_mat = material("Pillars", "diffuse", Color=rgba(0.3, 0.5, 0.8))
    row = mesh_object("PillarRow", bpy.ops.mesh.primitive_cylinder_add, pillar_mat,
                      vertices=16, radius=0.25, depth=2.0, location=(-1.8, 1.8, 1.0))
    array = row.modifiers.new("Array", "ARRAY")
    array.count = 4
    array.use_relative_offset = False
    array.use_constant_offset = True
    array.constant_offset_displace = (1.2, 0.0, 0.0)

    # A collection (excluded from the view layer) instanced twice by empties.
    props = bpy.data.collections.new("Props")
    scene.collection.children.link(props)
    bpy.context.view_layer.layer_collection.children[props.name].exclude = True
    mesh_object("Block", bpy.ops.mesh.primitive_cube_add,
                material("Blocks", "diffuse", Color=rgba(0.8, 0.8, 0.8)),
                collection=props, size=0.8, location=(0, 0, 0.4))
    uv_sphere("Ball", material("Balls", "diffuse", Color=rgba(0.8, 0.25, 0.25)),
              segments=24, rings=12, radius=0.35, location=(0, 0, 1.15), collection=props)
    for i, (loc, angle) in enumerate((((-1.0, -0.3, 0.0), 20.0), ((1.2, 0.2, 0.0), -35.0))):
        empty = link(bpy.data.objects.new(f"PropsInstance{i}", None))
        empty.instance_type = "COLLECTION"
        empty.instance_collection = props
        empty.location = loc
        empty.rotation_euler = (0, 0, math.radians(angle))
    camera(scene, (0.8, -8.5, 1.8), (0, 0, 1.2), lens=35.0)
    return save(outdir, "occlusion")


def principled(outdir):
    scene = new_file("principled")
    hdri_world(scene, "studio")
    spheres = (
        ("DielectricRough", dict(**{"Base Color": rgba(0.8, 0.2, 0.15)}, Roughness=0.6,
                                 Metallic=0.0, IOR=1.45)),
        ("Metallic", dict(**{"Base Color": rgba(0.95, 0.75, 0.35)}, Roughness=0.25,
                          Metallic=1.0, IOR=1.45)),
        ("DielectricGlossy", dict(**{"Base Color": rgba(0.15, 0.3, 0.8)}, Roughness=0.15,
                                  Metallic=0.0, IOR=1.45)),
    )
    for i, (name, inputs) in enumerate(spheres):
        uv_sphere(name, material(name, "principled", **inputs), radius=0.9, subdivide=1,
                  location=(2.1 * (i - 1), 0, 0.9))
    ground(material("GroundPrincipled", "principled", **{"Base Color": rgba(0.5, 0.5, 0.5)},
                    Roughness=0.8, Metallic=0.0, IOR=1.45))
    camera(scene, (0.0, -9.0, 3.0), (0, 0, 0.7))
    return save(outdir, "principled")


def sun_lamp(outdir):
    """A sun lamp (0.53 degrees, the real sun's size) over a dim HDRI: what an artist adds
    for a key light and crisp shadows."""
    scene = new_file("sun_lamp")
    hdri_world(scene, "forest", strength=0.4)
    uv_sphere("Sphere", material("SphereGlossy", "principled",
                                 **{"Base Color": rgba(0.75, 0.3, 0.15)}, Roughness=0.3,
                                 Metallic=0.0, IOR=1.45),
              subdivide=1, radius=0.8, location=(-1.0, 0.2, 0.8))
    monkey = mesh_object("Suzanne", bpy.ops.mesh.primitive_monkey_add,
                         material("SuzanneDiffuse", "diffuse", Color=rgba(0.6, 0.6, 0.65)),
                         smooth=True, subdivide=2, size=1.4, location=(1.1, 0.0, 0.8))
    monkey.rotation_euler = (math.radians(-15), 0, math.radians(-25))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.5, 0.5, 0.5)))
    light = bpy.data.lights.new("Sun", "SUN")
    light.energy = 3.0
    light.angle = math.radians(0.53)
    light.color = (1.0, 0.93, 0.82)
    sun = bpy.data.objects.new("Sun", light)
    link(sun)
    sun.rotation_euler = (math.radians(50), 0, math.radians(-40))
    camera(scene, (0.0, -6.5, 2.4), (0, 0, 0.7))
    return save(outdir, "sun_lamp")


def packed_image(name: str, pixels) -> bpy.types.Image:
    """An RGBA float image from an (H, W, 4) array (row 0 at the bottom), packed."""
    h, w = len(pixels), len(pixels[0])
    img = bpy.data.images.new(name, w, h, alpha=True)
    img.pixels.foreach_set([c for row in pixels for px in row for c in px])
    img.pack()
    return img


def textured(outdir):
    """Blender's colour-grid image (generated) on the base colour of a Suzanne and a
    cube, through their UV maps (the cube's through a Mapping node that tiles it); the
    Suzanne's roughness follows the grid's brightness (RGB to BW, Map Range), and the cube
    has a packed tangent-space normal map of ridges."""
    scene = new_file("textured")
    hdri_world(scene, "courtyard")
    grid = bpy.data.images.new("ColorGrid", 512, 512)
    grid.generated_type = "COLOR_GRID"     # Blender regenerates it on load: nothing to pack

    def textured_material(name, kind, tile=None, **inputs):
        mat = material(name, kind, **inputs)
        nodes, links = mat.node_tree.nodes, mat.node_tree.links
        bsdf = next(n for n in nodes if n.type.startswith("BSDF"))
        tex = nodes.new("ShaderNodeTexImage")
        tex.image, tex.location = grid, (-600, 0)
        links.new(tex.outputs["Color"], bsdf.inputs["Color" if kind == "diffuse" else "Base Color"])
        if tile is not None:
            coords, mapping = nodes.new("ShaderNodeTexCoord"), nodes.new("ShaderNodeMapping")
            mapping.inputs["Scale"].default_value = (tile, tile, 1.0)
            links.new(coords.outputs["UV"], mapping.inputs["Vector"])
            links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        return mat
    suzanne_mat = textured_material("GridPrincipled", "principled", Roughness=0.4,
                                    Metallic=0.0, IOR=1.45)
    nodes, links = suzanne_mat.node_tree.nodes, suzanne_mat.node_tree.links
    grid_node = next(n for n in nodes if n.type == "TEX_IMAGE")
    bw, remap = nodes.new("ShaderNodeRGBToBW"), nodes.new("ShaderNodeMapRange")
    remap.inputs["To Min"].default_value, remap.inputs["To Max"].default_value = 0.25, 0.7
    links.new(grid_node.outputs["Color"], bw.inputs["Color"])
    links.new(bw.outputs["Val"], remap.inputs["Value"])
    links.new(remap.outputs["Result"], next(n for n in nodes if n.type.startswith("BSDF"))
              .inputs["Roughness"])
    monkey = mesh_object("Suzanne", bpy.ops.mesh.primitive_monkey_add, suzanne_mat,
                         smooth=True, subdivide=1, size=1.6, location=(-1.0, 0.0, 0.9))
    monkey.rotation_euler = (math.radians(-10), 0, math.radians(20))
    box_mat = textured_material("GridDiffuse", "diffuse", tile=2.0)
    ridges = []
    for y in range(64):                      # normals of 4 ridges along V, as colours
        slope = 0.7 * math.cos(2 * math.pi * 4 * (y + 0.5) / 64)
        n = 1.0 / math.sqrt(1.0 + slope * slope)
        ridges.append([(0.5, 0.5 - 0.5 * slope * n, 0.5 + 0.5 * n, 1.0)] * 64)
    normal_img = packed_image("Ridges", ridges)
    normal_img.colorspace_settings.name = "Non-Color"
    nodes, links = box_mat.node_tree.nodes, box_mat.node_tree.links
    ntex, nmap = nodes.new("ShaderNodeTexImage"), nodes.new("ShaderNodeNormalMap")
    ntex.image = normal_img
    links.new(ntex.outputs["Color"], nmap.inputs["Color"])
    links.new(nmap.outputs["Normal"], next(n for n in nodes if n.type.startswith("BSDF")).inputs["Normal"])
    box = mesh_object("Box", bpy.ops.mesh.primitive_cube_add, box_mat, size=1.2,
                      location=(1.2, 0.3, 0.6))
    box.rotation_euler = (0, 0, math.radians(30))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.5, 0.5, 0.5)))
    camera(scene, (0.0, -6.0, 2.4), (0, 0, 0.7))
    return save(outdir, "textured")


def procedural(outdir):
    """Noise Textures, no image: a sphere of veined stone (3D noise with distortion
    through a Color Ramp on the base colour, its Fac on roughness and, through a Bump, on
    the normal, all on Generated coordinates) on a ground whose colour mixes two greens
    by a 2D noise over its UV map."""
    scene = new_file("procedural")
    hdri_world(scene, "forest")
    stone = material("NoiseStone", "principled", Metallic=0.0, IOR=1.5)
    nodes, links = stone.node_tree.nodes, stone.node_tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    noise = nodes.new("ShaderNodeTexNoise")
    noise.inputs["Scale"].default_value, noise.inputs["Detail"].default_value = 3.0, 5.0
    noise.inputs["Roughness"].default_value = 0.55
    noise.inputs["Distortion"].default_value = 0.4
    ramp = nodes.new("ShaderNodeValToRGB")
    ramp.color_ramp.elements[0].position, ramp.color_ramp.elements[0].color = 0.35, rgba(0.08, 0.06, 0.05)
    ramp.color_ramp.elements[1].position, ramp.color_ramp.elements[1].color = 0.65, rgba(0.85, 0.75, 0.6)
    links.new(noise.outputs[0], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    remap = nodes.new("ShaderNodeMapRange")
    remap.inputs["To Min"].default_value, remap.inputs["To Max"].default_value = 0.15, 0.6
    links.new(noise.outputs[0], remap.inputs["Value"])
    links.new(remap.outputs["Result"], bsdf.inputs["Roughness"])
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Strength"].default_value, bump.inputs["Distance"].default_value = 0.6, 0.05
    links.new(noise.outputs[0], bump.inputs["Height"])
    links.new(bump.outputs["Normal"], bsdf.inputs["Normal"])
    uv_sphere("Stone", stone, segments=64, rings=32, radius=1.0, location=(0.0, 0.0, 1.0))
    grass = material("NoiseGround", "diffuse")
    nodes, links = grass.node_tree.nodes, grass.node_tree.links
    patches = nodes.new("ShaderNodeTexNoise")
    patches.noise_dimensions = "2D"
    patches.inputs["Scale"].default_value = 8.0
    coords = nodes.new("ShaderNodeTexCoord")
    links.new(coords.outputs["UV"], patches.inputs["Vector"])
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs["A"].default_value, mix.inputs["B"].default_value = rgba(0.1, 0.25, 0.05), rgba(0.35, 0.4, 0.15)
    links.new(patches.outputs[0], mix.inputs["Factor"])
    links.new(mix.outputs["Result"], next(n for n in nodes if n.type == "BSDF_DIFFUSE").inputs["Color"])
    ground(grass, size=8.0)
    camera(scene, (0.0, -5.0, 2.2), (0, 0, 0.8))
    return save(outdir, "procedural")


def sky_world(outdir):
    """A Sky Texture world (no HDRI: Tessera bakes it with Cycles) over a sphere and a
    Suzanne on a ground."""
    scene = new_file("sky_world")
    world = bpy.data.worlds.new("Sky")
    scene.world = world
    nodes, links = world.node_tree.nodes, world.node_tree.links
    sky = nodes.new("ShaderNodeTexSky")
    sky.sun_elevation, sky.sun_rotation, sky.sun_disc = math.radians(30), math.radians(150), False
    links.new(sky.outputs["Color"], nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = 0.3
    uv_sphere("Sphere", material("SphereGlossy", "principled",
                                 **{"Base Color": rgba(0.8, 0.8, 0.8)}, Roughness=0.3,
                                 Metallic=0.0, IOR=1.45),
              subdivide=1, radius=0.8, location=(-1.0, 0.2, 0.8))
    mesh_object("Suzanne", bpy.ops.mesh.primitive_monkey_add,
                material("SuzanneDiffuse", "diffuse", Color=rgba(0.7, 0.45, 0.3)),
                smooth=True, subdivide=2, size=1.4, location=(1.1, 0.0, 0.8))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.5, 0.5, 0.5)))
    camera(scene, (0.0, -6.5, 2.4), (0, 0, 0.7))
    return save(outdir, "sky_world")


def leaf_cutout(outdir):
    """Leaves cut out of quads by a packed RGBA texture's alpha (Principled Alpha), over a
    ground they shadow, under the forest HDRI."""
    scene = new_file("leaf_cutout")
    hdri_world(scene, "forest")
    leaf = []
    for y in range(64):
        row = []
        for x in range(64):
            u, v = (x + 0.5) / 64 - 0.5, (y + 0.5) / 64 - 0.5
            inside = (u / 0.46) ** 2 + (v / 0.22) ** 2 < 1.0 and abs(v) > 0.012
            row.append((0.12 + 0.1 * (u + 0.5), 0.42, 0.07, 1.0 if inside else 0.0))
        leaf.append(row)
    image = packed_image("Leaf", leaf)
    mat = material("Leaf", "principled", Roughness=0.5, Metallic=0.0, IOR=1.45)
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = next(n for n in nodes if n.type.startswith("BSDF"))
    tex = nodes.new("ShaderNodeTexImage")
    tex.image, tex.interpolation = image, "Closest"
    links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    links.new(tex.outputs["Alpha"], bsdf.inputs["Alpha"])
    for i, (x, y, z, rz) in enumerate([(-0.8, 0.0, 0.9, 20), (0.2, 0.3, 1.2, -35),
                                       (0.9, -0.2, 0.7, 70), (-0.1, -0.4, 0.5, 120)]):
        quad = mesh_object(f"Leaf{i}", bpy.ops.mesh.primitive_plane_add, mat, size=1.2,
                           location=(x, y, z))
        quad.rotation_euler = (math.radians(15 * (i - 1.5)), 0, math.radians(rz))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.5, 0.5, 0.5)))
    camera(scene, (0.0, -5.0, 3.0), (0, 0, 0.5))
    return save(outdir, "leaf_cutout")


# --------------------------------------------------------------------------- benchmark scenes

BENCH_RESOLUTION = (640, 480)


def quad_mesh(name: str, verts, faces, mat, location=(0, 0, 0)) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.validate()
    mesh.materials.append(mat)
    obj = link(bpy.data.objects.new(name, mesh))
    obj.location = location
    return obj


def triangles(scene) -> int:
    """Render-time triangles of the scene's meshes (modifiers applied)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    count = 0
    for inst in depsgraph.object_instances:
        if inst.object.type == "MESH":
            mesh = inst.object.evaluated_get(depsgraph).to_mesh()
            mesh.calc_loop_triangles()
            count += len(mesh.loop_triangles)
            inst.object.evaluated_get(depsgraph).to_mesh_clear()
    return count


def save_clean(outdir: str, name: str) -> str:
    """save() without the meshes' edit-mode selection attributes: Blender writes some of
    them (.select_edge of the operator-made primitives) partly uninitialised, which can
    put stray bytes of this process's memory, paths included, into the file."""
    for mesh in bpy.data.meshes:
        for attr in [a.name for a in mesh.attributes if a.name.startswith(".select")]:
            mesh.attributes.remove(mesh.attributes[attr])
    return save(outdir, name)


def metal_sun(outdir):
    """Polished metal (Glossy GGX, roughness 0.05-0.15) under the low sun of 'sunrise',
    which carries about half of the HDRI's light in 0.1 % of its pixels."""
    scene = new_file("metal_sun", BENCH_RESOLUTION)
    hdri_world(scene, "sunrise")
    uv_sphere("Sphere08", material("Metal08", "glossy", Color=rgba(0.95, 0.93, 0.88),
                                   Roughness=0.08),
              segments=64, rings=32, radius=0.8, subdivide=1, location=(-1.7, 0.3, 0.8))
    monkey = mesh_object("Suzanne15", bpy.ops.mesh.primitive_monkey_add,
                         material("Metal15", "glossy", Color=rgba(0.95, 0.7, 0.45), Roughness=0.15),
                         smooth=True, subdivide=2, size=1.6, location=(0.2, 0.0, 0.95))
    monkey.rotation_euler = (math.radians(-15), 0, math.radians(-20))
    torus = mesh_object("Torus05", bpy.ops.mesh.primitive_torus_add,
                        material("Metal05", "glossy", Color=rgba(0.8, 0.85, 0.9), Roughness=0.05),
                        smooth=True, subdivide=1, major_segments=64, minor_segments=24,
                        major_radius=0.6, minor_radius=0.22, location=(1.9, 0.2, 0.85))
    torus.rotation_euler = (math.radians(75), 0, math.radians(30))
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.4, 0.4, 0.4)))
    camera(scene, (0.4, -6.8, 2.0), (0.1, 0, 0.7), lens=45.0)
    print(f"  metal_sun: {triangles(scene)} triangles")
    return save_clean(outdir, "metal_sun")


def window_room(outdir):
    """A closed room (floor, ceiling, four walls) with one window; the HDRI ('city', its
    sun 48 degrees up) lights it only through that opening. Diffuse walls, a Principled
    floor of roughness 0.35, a glossy sphere and a Principled Suzanne, a few diffuse blocks."""
    scene = new_file("window_room", BENCH_RESOLUTION)
    hdri_world(scene, "city", strength=3.0)
    sx, sy, sz = 3.0, 3.0, 3.0
    x0, x1, z0, z1 = -2.6, 0.4, 0.6, 2.6     # the window, in the wall y = -sy
    v = [(-sx, -sy, 0), (sx, -sy, 0), (sx, sy, 0), (-sx, sy, 0),
         (-sx, -sy, sz), (sx, -sy, sz), (sx, sy, sz), (-sx, sy, sz)]
    walls = [(3, 2, 6, 7), (0, 3, 7, 4), (1, 5, 6, 2)]            # back, left, right
    quad_mesh("Walls", v, walls, material("Walls", "diffuse", Color=rgba(0.78, 0.76, 0.72)))
    quad_mesh("Ceiling", v, [(4, 7, 6, 5)], material("Ceiling", "diffuse", Color=rgba(0.85, 0.85, 0.85)))
    quad_mesh("Floor", v, [(0, 1, 2, 3)],
              material("Floor", "principled", **{"Base Color": rgba(0.45, 0.3, 0.18)},
                       Roughness=0.35, Metallic=0.0, IOR=1.5))
    # the window wall y = -sy: a 4x4 grid of vertices, every cell but the window's
    xs, zs = (-sx, x0, x1, sx), (0.0, z0, z1, sz)
    wv = [(x, -sy, z) for z in zs for x in xs]
    cells = [(i, j) for j in range(3) for i in range(3) if (i, j) != (1, 1)]
    quad_mesh("WindowWall", wv, [(4 * j + i, 4 * (j + 1) + i, 4 * (j + 1) + i + 1, 4 * j + i + 1)
                                 for i, j in cells],
              material("WindowWall", "diffuse", Color=rgba(0.78, 0.76, 0.72)))
    uv_sphere("GlossySphere", material("GlossySphere", "glossy", Color=rgba(0.9, 0.9, 0.9),
                                       Roughness=0.1),
              segments=48, rings=24, radius=0.45, subdivide=1, location=(0.6, 0.2, 1.25))
    mesh_object("Pedestal", bpy.ops.mesh.primitive_cube_add,
                material("Pedestal", "diffuse", Color=rgba(0.6, 0.6, 0.62)),
                size=0.8, location=(0.6, 0.2, 0.4))
    monkey = mesh_object("Suzanne", bpy.ops.mesh.primitive_monkey_add,
                         material("SuzannePrincipled", "principled",
                                  **{"Base Color": rgba(0.2, 0.45, 0.8)}, Roughness=0.25,
                                  Metallic=0.0, IOR=1.45),
                         smooth=True, subdivide=2, size=1.0, location=(-1.6, 1.2, 0.55))
    monkey.rotation_euler = (math.radians(-10), 0, math.radians(200))
    sofa = material("Sofa", "diffuse", Color=rgba(0.55, 0.2, 0.15))
    mesh_object("SofaSeat", bpy.ops.mesh.primitive_cube_add, sofa, size=1.0,
                location=(2.2, 1.2, 0.25)).scale = (0.7, 1.6, 0.25)
    mesh_object("SofaBack", bpy.ops.mesh.primitive_cube_add, sofa, size=1.0,
                location=(2.8, 1.2, 0.7)).scale = (0.2, 1.6, 0.7)
    camera(scene, (2.4, 2.6, 1.7), (-0.8, -1.2, 0.9), lens=22.0)
    print(f"  window_room: {triangles(scene)} triangles")
    return save_clean(outdir, "window_room")


def character(outdir):
    """A diffuse character (a Suzanne head subdivided twice, a body and limbs) standing on a
    ground plane under 'forest'."""
    scene = new_file("character", BENCH_RESOLUTION)
    hdri_world(scene, "forest", rotation=(0.0, 0.0, 40.0))
    skin = material("Skin", "diffuse", Color=rgba(0.8, 0.55, 0.4))
    cloth = material("Cloth", "diffuse", Color=rgba(0.25, 0.4, 0.6))
    head = mesh_object("Head", bpy.ops.mesh.primitive_monkey_add, skin, smooth=True,
                       subdivide=2, size=0.9, location=(0, 0, 2.35))
    head.rotation_euler = (math.radians(-5), 0, math.radians(10))
    body = uv_sphere("Body", cloth, segments=48, rings=24, radius=1.0, subdivide=1,
                     location=(0, 0, 1.35))
    body.scale = (0.5, 0.35, 0.65)
    limbs = (("ArmL", skin, 0.11, 0.95, (-0.72, 0, 1.45), (0, math.radians(-35), 0)),
             ("ArmR", skin, 0.11, 0.95, (0.72, 0, 1.45), (0, math.radians(35), 0)),
             ("LegL", cloth, 0.15, 0.9, (-0.22, 0, 0.45), (0, 0, 0)),
             ("LegR", cloth, 0.15, 0.9, (0.22, 0, 0.45), (0, 0, 0)))
    for name, mat, radius, depth, loc, rot in limbs:
        limb = mesh_object(name, bpy.ops.mesh.primitive_cylinder_add, mat, smooth=True,
                           subdivide=2, vertices=24, radius=radius, depth=depth, location=loc)
        limb.rotation_euler = rot
    for i, x in enumerate((-0.22, 0.22)):
        uv_sphere(f"Foot{i}", cloth, segments=24, rings=12, radius=1.0,
                  location=(x, -0.08, 0.06)).scale = (0.17, 0.26, 0.1)
    ground(material("GroundDiffuse", "diffuse", Color=rgba(0.35, 0.4, 0.3)))
    camera(scene, (2.2, -6.0, 2.1), (0, 0, 1.2), lens=45.0)
    print(f"  character: {triangles(scene)} triangles")
    return save_clean(outdir, "character")


def clutter(outdir):
    """A cluttered table top: 120 small boxes, spheres and cylinders close together on a
    plane (many contact shadows), under 'interior' (a room HDRI with one bright window)."""
    import random
    scene = new_file("clutter", BENCH_RESOLUTION)
    hdri_world(scene, "interior", rotation=(0.0, 0.0, -30.0))
    rng = random.Random(1234)   # fixed seed: the same layout on every run
    colours = [rgba(0.8, 0.2, 0.15), rgba(0.2, 0.55, 0.25), rgba(0.85, 0.75, 0.3),
               rgba(0.25, 0.35, 0.75), rgba(0.75, 0.75, 0.75)]
    mats = [material(f"Diffuse{i}", "diffuse", Color=c) for i, c in enumerate(colours)]
    mats += [material("Plastic", "principled", **{"Base Color": rgba(0.8, 0.8, 0.85)},
                      Roughness=0.3, Metallic=0.0, IOR=1.45),
             material("Brass", "glossy", Color=rgba(0.9, 0.7, 0.4), Roughness=0.2)]
    n, spacing = 12, 0.42
    for k in range(n * 10):
        i, j = k % n, k // n
        x = (i - (n - 1) / 2) * spacing + rng.uniform(-0.06, 0.06)
        y = (j - 4.5) * spacing + rng.uniform(-0.06, 0.06)
        mat = mats[rng.randrange(len(mats))]
        kind = rng.randrange(3)
        if kind == 0:
            size = rng.uniform(0.18, 0.34)
            obj = mesh_object(f"Box{k}", bpy.ops.mesh.primitive_cube_add, mat, size=size,
                              location=(x, y, size / 2))
            obj.rotation_euler = (0, 0, rng.uniform(0, math.pi))
        elif kind == 1:
            r = rng.uniform(0.1, 0.18)
            uv_sphere(f"Ball{k}", mat, segments=32, rings=16, radius=r, location=(x, y, r))
        else:
            r, h = rng.uniform(0.07, 0.15), rng.uniform(0.15, 0.5)
            obj = mesh_object(f"Can{k}", bpy.ops.mesh.primitive_cylinder_add, mat, smooth=False,
                              vertices=32, radius=r, depth=h, location=(x, y, h / 2))
    ground(material("Table", "diffuse", Color=rgba(0.55, 0.5, 0.45)))
    camera(scene, (0.6, -4.6, 2.6), (0, 0.1, 0.0), lens=35.0)
    print(f"  clutter: {triangles(scene)} triangles")
    return save_clean(outdir, "clutter")


SCENES = (diffuse, glossy, occlusion, principled, sun_lamp, textured, sky_world, leaf_cutout,
          procedural)
BENCHMARK_SCENES = (metal_sun, window_room, character, clutter)


def main(argv) -> None:
    import argparse
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("outdir", nargs="?", default=HERE)
    p.add_argument("--scenes", nargs="+", metavar="NAME",
                   choices=[m.__name__ for m in SCENES + BENCHMARK_SCENES],
                   help="build only these (default: all)")
    args = p.parse_args(argv)
    outdir = os.path.abspath(args.outdir)
    os.makedirs(outdir, exist_ok=True)
    for make in SCENES + BENCHMARK_SCENES:
        if args.scenes and make.__name__ not in args.scenes:
            continue
        path = make(outdir)
        print(f"{path}  {os.path.getsize(path) / 1024:.0f} KiB")


if __name__ == "__main__":
    main(sys.argv[1:])
