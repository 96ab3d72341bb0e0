"""Image textures on the base colour: the lookup's conventions, and textured planes
rendered by Tessera and by Cycles (a white uniform world makes a diffuse plane's radiance
its albedo, so the image is the texture as each renderer reads it)."""
import math
import os

import numpy as np
import pytest

from tessera.core.texture import ImageTexture


def test_closest_and_linear_follow_cycles_texel_conventions():
    px = np.arange(2 * 4 * 3, dtype=np.float32).reshape(2, 4, 3)      # row 0 at the top
    closest = ImageTexture(px, interpolation="Closest")
    # v = 0 is the bottom row; texel (ix, iy) = floor(u W), floor(v H)
    np.testing.assert_array_equal(closest.lookup([[0.1, 0.1]])[0], px[1, 0])
    np.testing.assert_array_equal(closest.lookup([[0.9, 0.9]])[0], px[0, 3])
    linear = ImageTexture(px)
    # at a texel centre the bilinear read is that texel
    np.testing.assert_allclose(linear.lookup([[0.375, 0.75]])[0], px[0, 1], rtol=1e-6)
    # half-way between two texel centres of one row: their mean
    np.testing.assert_allclose(linear.lookup([[0.25, 0.25]])[0], 0.5 * (px[1, 0] + px[1, 1]),
                               rtol=1e-6)


@pytest.mark.parametrize("extension", ["REPEAT", "EXTEND", "CLIP", "MIRROR"])
def test_extensions_outside_the_unit_square(extension):
    px = np.random.default_rng(1).random((3, 5, 3)).astype(np.float32)
    tex = ImageTexture(px, interpolation="Closest", extension=extension)
    u = np.array([[1.1, 0.5], [-0.1, 0.5]])
    got = tex.lookup(u)
    row = px[1]
    want = {"REPEAT": [row[0], row[4]], "EXTEND": [row[4], row[0]],
            "CLIP": [np.zeros(3), np.zeros(3)], "MIRROR": [row[4], row[0]]}[extension]
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_cubic_is_the_smoothing_b_spline():
    # a constant image stays constant; at a texel centre the value mixes its neighbours
    # 1:4:1 per axis (the B-spline does not pass through the texels)
    flat = ImageTexture(np.full((4, 4, 3), 0.3, np.float32), interpolation="Cubic")
    np.testing.assert_allclose(flat.lookup(np.random.default_rng(0).random((50, 2))), 0.3,
                               rtol=1e-5)
    px = np.zeros((5, 5, 3), np.float32)
    px[2, 2] = 36.0
    spike = ImageTexture(px, interpolation="Cubic", extension="CLIP")
    centre = spike.lookup([[0.5, 0.5]])[0, 0]
    beside = spike.lookup([[0.7, 0.5]])[0, 0]      # one texel to the right
    np.testing.assert_allclose([centre, beside], [36 * (4 / 6) ** 2, 36 * (4 / 6) * (1 / 6)],
                               rtol=1e-5)


def test_mapping_and_bad_coordinates():
    px = np.random.default_rng(2).random((4, 4, 3)).astype(np.float32)
    plain = ImageTexture(px)
    mapped = ImageTexture(px, scale=np.array([2.0, 2.0, 1.0]), location=np.array([0.1, 0.0, 0]))
    uv = np.random.default_rng(3).random((100, 2))
    np.testing.assert_allclose(mapped.lookup(uv), plain.lookup(uv * 2 + [0.1, 0.0]), rtol=1e-6)
    out = plain.lookup([[np.nan, 0.5], [np.inf, 0.2]])
    assert np.isfinite(out).all() and not out.any()
    with pytest.raises(ValueError, match="interpolation"):
        ImageTexture(px, interpolation="Smart")


# --------------------------------------------------------------------------- against Cycles

bpy = pytest.importorskip("bpy")


def textured_plane_blend(tmp_path, interpolation, extension, image_kind, shader):
    import OpenImageIO as oiio
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    rng = np.random.default_rng(7)
    values = rng.random((12, 16, 3)).astype(np.float32)
    if image_kind.startswith("exr"):
        path = str(tmp_path / "tex.exr")
        pixels, fmt = values * 0.9, "float"
    else:
        path = str(tmp_path / "tex.png")
        pixels, fmt = np.round(values * 255).astype(np.uint8), "uint8"
    out = oiio.ImageOutput.create(path)
    out.open(path, oiio.ImageSpec(16, 12, 3, fmt))
    out.write_image(pixels)
    out.close()
    image = bpy.data.images.load(path)
    spaces = {"png-noncolor": "Non-Color", "png-rec1886": "Rec.1886",
              "png-rec2020": "Linear Rec.2020", "exr-acescg": "ACEScg"}
    if image_kind in spaces:
        image.colorspace_settings.name = spaces[image_kind]
    bpy.ops.mesh.primitive_plane_add(size=2.0)
    plane = bpy.context.active_object
    mat = bpy.data.materials.new("Tex")
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out_node = nodes.new("ShaderNodeOutputMaterial")
    bsdf = nodes.new({"diffuse": "ShaderNodeBsdfDiffuse",
                      "principled": "ShaderNodeBsdfPrincipled"}[shader])
    if shader == "principled":
        bsdf.distribution = "GGX"
        bsdf.inputs["Roughness"].default_value = 0.6
    links.new(bsdf.outputs[0], out_node.inputs["Surface"])
    tex = nodes.new("ShaderNodeTexImage")
    tex.image, tex.interpolation, tex.extension = image, interpolation, extension
    links.new(tex.outputs["Color"], bsdf.inputs["Color" if shader == "diffuse" else "Base Color"])
    coords, mapping = nodes.new("ShaderNodeTexCoord"), nodes.new("ShaderNodeMapping")
    mapping.inputs["Scale"].default_value = (1.6, 1.3, 1.0)
    mapping.inputs["Location"].default_value = (-0.3, -0.15, 0.0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(10))
    links.new(coords.outputs["UV"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    plane.data.materials.append(mat)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.data.type, cam.data.ortho_scale = "ORTHO", 2.0
    cam.location = (0.0, 0.0, 3.0)
    scene.camera = cam
    scene.render.resolution_x = scene.render.resolution_y = 64
    world = bpy.data.worlds.new("white")
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
    scene.world = world
    blend = str(tmp_path / "textured.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    return blend


def write_random_png(path, width: int, height: int, rng) -> str:
    """An 8-bit RGB PNG of random texels."""
    import OpenImageIO as oiio
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), oiio.ImageSpec(width, height, 3, "uint8"))
    out.write_image(rng.integers(0, 256, (height, width, 3)).astype(np.uint8))
    out.close()
    return str(path)


def assert_agrees_with_cycles(path, samples=32, cycles_samples=128):
    """Render the saved .blend `path` with Tessera and with Cycles; 8 x 8 block means
    within 1 % on average and 4 % at most. Returns Tessera's export of it."""
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    scene = export.export_file(path)
    assert not [w for w in scene.warnings if "Tex" in w], scene.warnings
    ours = render_scene(scene, RenderSettings(samples=samples, strategy="mis", seed=1)).rgba
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = render_cycles(samples=cycles_samples)[0]
    a, b = block_means(ours[..., :3]), block_means(cycles[..., :3])
    rel = np.abs(a - b) / np.maximum(b, 0.02)
    assert rel.mean() < 0.01 and rel.max() < 0.04, (rel.mean(), rel.max())
    return scene, b


CASES = [("Linear", "REPEAT", "png-srgb", "diffuse"),
         ("Closest", "EXTEND", "png-srgb", "diffuse"),
         ("Linear", "CLIP", "exr", "diffuse"),
         ("Closest", "MIRROR", "png-noncolor", "diffuse"),
         ("Linear", "REPEAT", "png-srgb", "principled"),
         ("Cubic", "REPEAT", "png-srgb", "diffuse"),
         ("Cubic", "CLIP", "exr", "diffuse"),
         # colour spaces other than sRGB and linear, converted by Blender's OCIO config
         ("Linear", "REPEAT", "png-rec1886", "diffuse"),
         ("Linear", "REPEAT", "png-rec2020", "diffuse")]


@pytest.mark.parametrize("case", CASES, ids=["-".join(c) for c in CASES])
def test_textured_plane_agrees_with_cycles(tmp_path, case):
    scene, _ = assert_agrees_with_cycles(textured_plane_blend(tmp_path, *case))
    assert len(scene.textures) == 1 and scene.uvs is not None


def _udim_plane(tmp_path, seed: int, tiles=(1001, 1002), pack=False, scale_u=3.0):
    """The textured plane with a UDIM image of random 8-bit sRGB tiles, its Mapping node
    stretching u over [0, scale_u); (path, image), the file open and not yet saved."""
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "png-srgb", "diffuse")
    rng = np.random.default_rng(seed)
    for number in tiles:
        write_random_png(tmp_path / f"udim.{number}.png", 8, 6, rng)
    bpy.ops.wm.open_mainfile(filepath=path)
    image = bpy.data.images.load(str(tmp_path / f"udim.{tiles[0]}.png"))
    image.source = "TILED"
    assert [t.number for t in image.tiles] == list(tiles)
    if pack:
        image.pack()
    nodes = bpy.data.materials["Tex"].node_tree.nodes
    nodes["Image Texture"].image = image
    mapping = nodes["Mapping"]
    mapping.inputs["Scale"].default_value = (scale_u, 1.0, 1.0)
    mapping.inputs["Location"].default_value = (0.0, 0.0, 0.0)
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, 0.0)
    return path, image


def test_udim_tiles_agree_with_cycles(tmp_path):
    # two 8-bit sRGB tiles (1001, 1002) on a plane whose UVs a Mapping node stretches
    # over u in [0, 3): the third of the plane falls on tile 1003, which does not exist
    from tessera.core.texture import TiledTexture
    path, _ = _udim_plane(tmp_path, 3)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene, cycles = assert_agrees_with_cycles(path)
    assert isinstance(scene.textures[0], TiledTexture) and sorted(scene.textures[0].tiles) == [1001, 1002]
    # the missing tile's third is magenta in both
    assert cycles[:, -2:, 1].max() < 0.05 < cycles[:, -2:, 0].min()


def test_sequence_frames_follow_blenders_numbering():
    from tessera.addon.image_files import sequence_frame
    # 3 frames from scene frame 1: held before and after, or repeated; then the offset
    assert [sequence_frame(f, 3, 1, 0, False) for f in (-1, 1, 2, 3, 7)] == [0, 1, 2, 3, 3]
    assert [sequence_frame(f, 3, 1, 0, True) for f in (1, 3, 4, 5, 0)] == [1, 3, 1, 2, 3]
    assert sequence_frame(12, 5, 10, 100, False) == 103


def _show_frames(path, image, frames: int, cyclic: bool, frame: int):
    """The plane's Image Texture shows `image`'s `frames` frames from scene frame 1, at
    scene frame `frame`; saved to `path`."""
    node = bpy.data.materials["Tex"].node_tree.nodes["Image Texture"]
    node.image = image
    node.image_user.frame_duration, node.image_user.frame_start = frames, 1
    node.image_user.use_cyclic = cyclic
    bpy.context.scene.frame_current = frame
    bpy.ops.wm.save_as_mainfile(filepath=path)


@pytest.mark.parametrize("frame,cyclic", [(2, False), (5, True)])
def test_an_image_sequence_shows_the_scenes_frame_as_in_cycles(tmp_path, frame, cyclic):
    # three frames of different random texels; scene frame 2, and 5 on a cyclic sequence
    # (both show file 2)
    path = textured_plane_blend(tmp_path, "Closest", "REPEAT", "png-srgb", "diffuse")
    rng = np.random.default_rng(5)
    for number in (1, 2, 3):
        write_random_png(tmp_path / f"seq.{number:04d}.png", 8, 6, rng)
    bpy.ops.wm.open_mainfile(filepath=path)
    image = bpy.data.images.load(str(tmp_path / "seq.0001.png"))
    image.source = "SEQUENCE"
    _show_frames(path, image, 3, cyclic, frame)
    assert_agrees_with_cycles(path, samples=16, cycles_samples=64)


def write_movie(path, frames) -> str:
    """A lossless H.264 movie of `frames` ((H, W, 3) uint8 each), made by Blender's own
    encoder (a Cycles render of an emitting image plane per frame)."""
    import OpenImageIO as oiio
    folder = os.path.dirname(str(path))
    for i, px in enumerate(frames):
        out = oiio.ImageOutput.create(os.path.join(folder, f"movie_src.{i + 1:04d}.png"))
        out.open(os.path.join(folder, f"movie_src.{i + 1:04d}.png"),
                 oiio.ImageSpec(px.shape[1], px.shape[0], 3, "uint8"))
        out.write_image(px)
        out.close()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    # the sequencer stitches the frames into the movie, no render needed
    strip = scene.sequence_editor_create().strips.new_image("frames", os.path.join(folder, "movie_src.0001.png"), 1, 1)
    for i in range(1, len(frames)):
        strip.elements.append(f"movie_src.{i + 1:04d}.png")
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = frames[0].shape[1], frames[0].shape[0], 100
    scene.frame_start, scene.frame_end = 1, len(frames)
    r.image_settings.media_type = "VIDEO"
    r.image_settings.file_format = "FFMPEG"
    r.ffmpeg.format, r.ffmpeg.codec, r.ffmpeg.constant_rate_factor = "MPEG4", "H264", "LOSSLESS"
    r.filepath = str(path)
    r.use_file_extension = False
    scene.view_settings.view_transform = "Standard"
    bpy.ops.render.render(animation=True)
    assert os.path.isfile(str(path))
    return str(path)


@pytest.mark.parametrize("frame,cyclic", [(3, False), (6, True)])
def test_a_movie_shows_the_scenes_frame_as_in_cycles(tmp_path, frame, cyclic):
    # four frames of different texels, read at scene frame 3 and, cyclic, at 6 (frames
    # 3 and 2 of the movie, through the image user); not the first frame
    rng = np.random.default_rng(11)
    frames = [rng.integers(0, 256, (24, 32, 3)).astype(np.uint8) for _ in range(4)]
    movie = write_movie(tmp_path / "clip.mp4", frames)
    path = textured_plane_blend(tmp_path, "Closest", "REPEAT", "png-srgb", "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    image = bpy.data.images.load(movie)
    assert image.source == "MOVIE"
    _show_frames(path, image, 4, cyclic, frame)
    scene, cycles = assert_agrees_with_cycles(path, samples=16, cycles_samples=64)
    assert not [w for w in scene.warnings if "frame" in w], scene.warnings
    # the texture holds that frame: the nearest of the four (H.264 keeps chroma at
    # half resolution, so not exactly)
    shown = scene.textures[0].pixels[..., :3]
    distances = [np.abs(shown - f / 255.0).mean() for f in frames]
    assert int(np.argmin(distances)) == {3: 2, 6: 1}[frame], distances
    # decoded once: a second export reads the frame from the precompute cache
    from tessera.addon import export
    from tessera.core.precompute_cache import PrecomputeCache
    disk = PrecomputeCache(tmp_path / "cache")
    again = [export.export_file(path, disk=disk).textures[0].pixels for _ in range(2)]
    frames_read = [c["hit"] for c in disk.stats["calls"] if c["kind"] == "image_frame"]
    assert frames_read == [False, True] and np.array_equal(*again)


def test_packed_udim_tiles_agree_with_cycles(tmp_path):
    # the UDIM plane of test_udim_tiles_agree_with_cycles with its tiles packed into the
    # .blend and their files deleted
    from tessera.core.texture import TiledTexture
    path, image = _udim_plane(tmp_path, 4, pack=True, scale_u=2.0)
    assert sorted(p.tile_number for p in image.packed_files) == [1001, 1002]
    bpy.ops.wm.save_as_mainfile(filepath=path)
    for number in (1001, 1002):
        os.remove(tmp_path / f"udim.{number}.png")
    scene, _ = assert_agrees_with_cycles(path)
    assert isinstance(scene.textures[0], TiledTexture) and sorted(scene.textures[0].tiles) == [1001, 1002]


def test_a_packed_udim_image_missing_a_tile_is_refused_in_one_line(tmp_path):
    from tessera.addon import export
    from tessera.core.scene import SceneError
    path, image = _udim_plane(tmp_path, 4, tiles=(1001,), pack=True)
    image.tiles.new(1002)              # a tile added after packing: in no packed file
    bpy.ops.wm.save_as_mainfile(filepath=path)
    with pytest.raises(SceneError, match=r"packed without tiles 1002") as err:
        export.export_file(path)
    assert "\n" not in str(err.value)


def test_a_packed_image_sequence_shows_what_cycles_shows(tmp_path):
    # Blender packs one file of a sequence (its image user's frame 0) and still reads
    # the frames from their files; with the files gone Cycles shows magenta, and
    # Tessera refuses the scene in one line, as for any missing image
    from tessera.addon import export
    from tessera.core.scene import SceneError
    path = textured_plane_blend(tmp_path, "Closest", "REPEAT", "png-srgb", "diffuse")
    rng = np.random.default_rng(8)
    for number in range(4):
        write_random_png(tmp_path / f"seq.{number:04d}.png", 8, 6, rng)
    bpy.ops.wm.open_mainfile(filepath=path)
    image = bpy.data.images.load(str(tmp_path / "seq.0001.png"))
    image.source = "SEQUENCE"
    image.pack()
    assert image.packed_file is not None
    node = bpy.data.materials["Tex"].node_tree.nodes["Image Texture"]
    node.image = image
    node.image_user.frame_duration, node.image_user.frame_start = 3, 1
    bpy.context.scene.frame_current = 2
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert_agrees_with_cycles(path, samples=16, cycles_samples=64)
    for number in range(4):
        os.remove(tmp_path / f"seq.{number:04d}.png")
    with pytest.raises(SceneError, match=r"frame 2 of image 'seq.0001.png' could not be read"):
        export.export_file(path)


def test_the_worlds_image_sequence_shows_the_scenes_frame(tmp_path):
    # an Environment Texture over a sequence of three flat EXRs: frame 2 lights the scene
    import OpenImageIO as oiio
    from tessera.addon import export
    colours = [(0.2, 0.3, 0.4), (1.5, 0.5, 0.25), (0.1, 2.0, 0.7)]
    for number, colour in enumerate(colours, start=1):
        name = str(tmp_path / f"sky.{number:04d}.exr")
        out = oiio.ImageOutput.create(name)
        out.open(name, oiio.ImageSpec(8, 4, 3, "float"))
        out.write_image(np.broadcast_to(np.float32(colour), (4, 8, 3)).copy())
        out.close()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    world = bpy.data.worlds.new("sky")
    nodes = world.node_tree.nodes
    env = nodes.new("ShaderNodeTexEnvironment")
    env.image = bpy.data.images.load(str(tmp_path / "sky.0001.exr"))
    env.image.source = "SEQUENCE"
    env.image_user.frame_duration, env.image_user.frame_start = 3, 1
    world.node_tree.links.new(env.outputs["Color"], nodes["Background"].inputs["Color"])
    scene = bpy.context.scene
    scene.world, scene.frame_current = world, 2
    np.testing.assert_allclose(export.export_world(scene).image.reshape(-1, 3).mean(0),
                               colours[1], rtol=1e-5)


def read_through_second_uv_map(name: str, scale: float):
    """Give the open file's Plane a second UV map, `name`: its first turned a quarter and
    scaled by `scale`; the Tex material's texture reads it through a UV Map node, the
    render UV map stays the first. Returns the material's node tree."""
    mesh = bpy.data.objects["Plane"].data
    second = mesh.uv_layers.new(name=name)
    first = mesh.uv_layers["UVMap"]
    for a, b in zip(first.uv, second.uv):
        u, v = a.vector
        b.vector = (scale * (1.0 - v), scale * u)
    first.active_render = True
    tree = bpy.data.materials["Tex"].node_tree
    uv_node = tree.nodes.new("ShaderNodeUVMap")
    uv_node.uv_map = name
    tree.links.new(uv_node.outputs["UV"], tree.nodes["Mapping"].inputs["Vector"])
    return tree


def test_a_uv_map_node_reads_its_named_map_as_in_cycles(tmp_path):
    # the plane's second UV map is its first turned a quarter and halved; the texture
    # reads it through a UV Map node, while the render UV map stays the first
    path = textured_plane_blend(tmp_path, "Closest", "REPEAT", "png-srgb", "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    read_through_second_uv_map("Second", 0.5)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene, _ = assert_agrees_with_cycles(path, samples=16, cycles_samples=64)
    assert scene.textures[0].uv_map == "Second" and set(scene.uv_sets) == {"Second"}


@pytest.mark.parametrize("coordinates", ["Generated", "Object"])
def test_generated_and_object_coordinates_agree_with_cycles(tmp_path, coordinates):
    # the texture reads the Texture Coordinate's Generated or Object vector (through the
    # Mapping node) on a plane turned, moved and scaled in the world: object space, not
    # world space, and Generated maps the plane's bounding box to [0, 1]
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "png-srgb", "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler = (0.0, 0.0, math.radians(25))
    plane.location, plane.scale = (0.15, -0.1, 0.0), (1.3, 1.1, 1.0)
    for corner in plane.data.uv_layers.active.uv:     # UVs that differ from Generated
        corner.vector = (0.3 + 0.4 * corner.vector[0], 0.6 * corner.vector[1])
    tree = bpy.data.materials["Tex"].node_tree
    coords = next(n for n in tree.nodes if n.type == "TEX_COORD")
    tree.links.new(coords.outputs[coordinates], tree.nodes["Mapping"].inputs["Vector"])
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene, _ = assert_agrees_with_cycles(path, samples=16, cycles_samples=64)
    assert scene.textures[0].coordinates == coordinates and scene.object_to_local is not None


def shade_normals_with_forest(path, tree, bsdf, normal):
    """The diffuse BSDF's Normal from socket `normal`, its colour a plain grey, the world
    the forest HDRI (a uniform world would hide any normal); saved, then compared with
    Cycles."""
    from test_render_passes import forest_world
    tree.links.new(normal, bsdf.inputs["Normal"])
    tree.links.remove(next(link for link in tree.links if link.to_socket == bsdf.inputs["Color"]))
    bsdf.inputs["Color"].default_value = (0.7, 0.7, 0.7, 1.0)
    forest_world(bpy.context.scene, bpy.context.scene.world)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return assert_agrees_with_cycles(path, samples=64, cycles_samples=256)


@pytest.mark.parametrize("distance,strength,invert", [(0.05, 1.0, False), (0.1, 0.6, True)])
def test_a_bump_node_agrees_with_cycles(tmp_path, distance, strength, invert):
    # an image's heights (bilinear between texels) through a Bump node into a diffuse
    # plane's Normal, lit by the forest HDRI (a uniform world would hide any normal)
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "exr", "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_DIFFUSE")
    tex = nodes["Image Texture"]
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value, bump.inputs["Strength"].default_value = distance, strength
    bump.invert = invert
    links.new(tex.outputs["Color"], bump.inputs["Height"])
    scene, cycles = shade_normals_with_forest(path, tree, bsdf, bump.outputs["Normal"])
    assert "normal" in scene.materials.graphs[0]
    assert cycles.std() > 0.05 * cycles.mean()          # the bumps show


def test_a_bump_over_a_normal_map_agrees_with_cycles(tmp_path):
    # the common PBR chain: a tangent-space Normal Map into a Bump's Normal, the Bump's
    # height another image (through a Mapping), on a turned and scaled plane under the
    # forest HDRI. The Bump bends the normal map's normal, not the surface's: with the
    # Normal input dropped the image is measurably different from Cycles'
    import copy
    import dataclasses
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    path = normal_map_blend(tmp_path, 1.0, "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next(n for n in nodes if n.type == "BSDF_DIFFUSE")
    bump = nodes.new("ShaderNodeBump")
    bump.inputs["Distance"].default_value, bump.inputs["Strength"].default_value = 0.05, 0.8
    links.new(nodes["Image Texture"].outputs["Color"], bump.inputs["Height"])
    links.new(next(n for n in nodes if n.type == "NORMAL_MAP").outputs["Normal"],
              bump.inputs["Normal"])
    scene, cycles = shade_normals_with_forest(path, tree, bsdf, bump.outputs["Normal"])
    graph = scene.materials.graphs[0]["normal"]
    assert graph.normal is not None and scene.tangents is not None
    flat = copy.copy(scene)
    flat.materials = copy.copy(scene.materials)
    flat.materials.graphs = [{"normal": dataclasses.replace(graph, normal=None)}]
    plain = block_means(render_scene(flat, RenderSettings(samples=32, strategy="mis", seed=1))
                        .rgba[..., :3])
    assert (np.abs(plain - cycles) / np.maximum(cycles, 0.02)).mean() > 0.03


@pytest.mark.parametrize("space", ["WORLD", "OBJECT", "BLENDER_OBJECT"])
def test_object_and_world_space_normal_maps_agree_with_cycles(tmp_path, space):
    # a normal map of directions near +z (near -z for the Blender variants, which negate
    # y and z) on a plane turned about x and z, into a diffuse BSDF's Normal, under the
    # forest HDRI; object space turns them with the plane, world space does not
    import OpenImageIO as oiio
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "png-noncolor", "diffuse")
    rng = np.random.default_rng(4)
    n = np.concatenate([rng.normal(scale=0.35, size=(6, 8, 2)), np.ones((6, 8, 1))], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    if space.startswith("BLENDER_"):
        n[..., 1:] *= -1.0
    name = str(tmp_path / "normals.png")
    out = oiio.ImageOutput.create(name)
    out.open(name, oiio.ImageSpec(8, 6, 3, "uint8"))
    out.write_image(np.round((n * 0.5 + 0.5) * 255).astype(np.uint8))
    out.close()
    bpy.ops.wm.open_mainfile(filepath=path)
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler = (math.radians(20), 0.0, math.radians(35))
    plane.scale = (2.0, 2.0, 1.0)       # it fills the frame: no straight-down world pixels
    tree = bpy.data.materials["Tex"].node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next(node for node in nodes if node.type == "BSDF_DIFFUSE")
    tex = nodes["Image Texture"]
    tex.image = bpy.data.images.load(name)
    tex.image.colorspace_settings.name = "Non-Color"
    normal_map = nodes.new("ShaderNodeNormalMap")
    normal_map.space = space
    links.new(tex.outputs["Color"], normal_map.inputs["Color"])
    scene, cycles = shade_normals_with_forest(path, tree, bsdf, normal_map.outputs["Normal"])
    assert scene.materials.graphs[0]["normal"].space == space


# --------------------------------------------------------------------------- node chains

def _chain_mix(nodes, links, tex, bsdf):
    mix = nodes.new("ShaderNodeMix")
    mix.data_type, mix.blend_type = "RGBA", "MULTIPLY"
    mix.inputs["Factor"].default_value = 0.7
    b = next(s for s in mix.inputs if s.identifier == "B_Color")
    b.default_value = (0.9, 0.5, 0.3, 1.0)
    links.new(tex.outputs["Color"], next(s for s in mix.inputs if s.identifier == "A_Color"))
    links.new(next(s for s in mix.outputs if s.identifier == "Result_Color"), bsdf.inputs["Base Color"])


def _chain_adjust(nodes, links, tex, bsdf):
    inv, gam, bc = (nodes.new(t) for t in ("ShaderNodeInvert", "ShaderNodeGamma",
                                           "ShaderNodeBrightContrast"))
    inv.inputs["Fac"].default_value = 0.6
    gam.inputs["Gamma"].default_value = 1.8
    bc.inputs["Bright"].default_value, bc.inputs["Contrast"].default_value = 0.1, 0.3
    links.new(tex.outputs["Color"], inv.inputs["Color"])
    links.new(inv.outputs["Color"], gam.inputs["Color"])
    links.new(gam.outputs["Color"], bc.inputs["Color"])
    links.new(bc.outputs["Color"], bsdf.inputs["Base Color"])


def _chain_ramp(nodes, links, tex, bsdf):
    bw, ramp = nodes.new("ShaderNodeRGBToBW"), nodes.new("ShaderNodeValToRGB")
    els = ramp.color_ramp.elements
    els[0].position, els[0].color = 0.2, (0.1, 0.2, 0.8, 1)
    els[1].position, els[1].color = 0.8, (0.9, 0.7, 0.1, 1)
    mid = els.new(0.5)
    mid.color = (0.8, 0.1, 0.1, 1)
    links.new(tex.outputs["Color"], bw.inputs["Color"])
    links.new(bw.outputs["Val"], ramp.inputs["Fac"])
    links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])


def _data_map(tex, bsdf, target: str, low: float, high: float, **inputs):
    """The texture as non-colour data, remapped to [low, high] into the BSDF's `target`;
    the BSDF's other `inputs` set."""
    tex.image.colorspace_settings.name = "Non-Color"
    for name, value in inputs.items():
        bsdf.inputs[name.replace("_", " ")].default_value = value
    tree = bsdf.id_data
    tree.links.new(remapped(tree, tex.outputs["Color"], low, high), bsdf.inputs[target])


def _chain_roughness(nodes, links, tex, bsdf):
    # a roughness map remapped to 0.2-0.8 on a white metal
    _data_map(tex, bsdf, "Roughness", 0.2, 0.8, Base_Color=(0.95, 0.95, 0.95, 1), Metallic=1.0)


def _chain_metallic(nodes, links, tex, bsdf):
    # a metallic mask: texels above 0.45 are gold metal, the others red plastic
    bsdf.inputs["Base Color"].default_value = (0.9, 0.6, 0.3, 1)
    bsdf.inputs["Roughness"].default_value = 0.4
    math_node = nodes.new("ShaderNodeMath")
    math_node.operation = "GREATER_THAN"
    math_node.inputs[1].default_value = 0.45
    links.new(tex.outputs["Color"], math_node.inputs[0])
    links.new(math_node.outputs[0], bsdf.inputs["Metallic"])


def _chain_specular_level(nodes, links, tex, bsdf):
    # a specular map remapped to levels 0.7-1.0 on a black plastic: its F0 1.4-2x the
    # default's, so that a level read at its default 0.5 is far off
    _data_map(tex, bsdf, "Specular IOR Level", 0.7, 1.0, Base_Color=(0.0, 0.0, 0.0, 1),
              Roughness=0.3)


def _chain_hsv(nodes, links, tex, bsdf):
    hsv = nodes.new("ShaderNodeHueSaturation")
    hsv.inputs["Hue"].default_value, hsv.inputs["Saturation"].default_value = 0.65, 1.4
    hsv.inputs["Value"].default_value, hsv.inputs["Fac"].default_value = 0.9, 0.8
    links.new(tex.outputs["Color"], hsv.inputs["Color"])
    links.new(hsv.outputs["Color"], bsdf.inputs["Base Color"])


CHAINS = {"mix-multiply": _chain_mix, "invert-gamma-contrast": _chain_adjust,
          "hue-saturation-value": _chain_hsv,
          "bw-color-ramp": _chain_ramp, "roughness-map": _chain_roughness,
          "metallic-mask": _chain_metallic, "specular-level": _chain_specular_level}


def studio_lit(path):
    """Light the open file by the studio HDRI, view the plane at an angle, save to path."""
    import os
    world = bpy.context.scene.world
    env = world.node_tree.nodes.new("ShaderNodeTexEnvironment")
    folder = bpy.utils.system_resource("DATAFILES", path="studiolights/world")
    env.image = bpy.data.images.load(os.path.join(folder, "studio.exr"))
    world.node_tree.links.new(env.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    cam = bpy.context.scene.camera
    cam.location, cam.rotation_euler = (0.0, -1.2, 2.6), (math.radians(25), 0, 0)
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path


def chain_blend(tmp_path, chain):
    """textured_plane_blend's plane with a Principled BSDF, the texture reaching it through
    `chain`; lit by a studio HDRI so that roughness and metal show."""
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "png-srgb", "principled")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    nodes, links = tree.nodes, tree.links
    tex = next(n for n in nodes if n.type == "TEX_IMAGE")
    bsdf = next(n for n in nodes if n.type == "BSDF_PRINCIPLED")
    for link in list(tex.outputs["Color"].links):
        links.remove(link)
    CHAINS[chain](nodes, links, tex, bsdf)
    return studio_lit(path)


@pytest.mark.parametrize("chain", list(CHAINS))
def test_node_chains_on_material_inputs_agree_with_cycles(tmp_path, chain):
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    path = chain_blend(tmp_path, chain)
    scene = export.export_file(path)
    assert scene.materials.graphs[0], "the chain was not read as a graph"
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    ours = render_scene(scene, RenderSettings(samples=128, strategy="mis", seed=1, light_samples=2)).rgba[..., :3]
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = render_cycles(samples=512)[0][..., :3]
    a, b = block_means(ours), block_means(cycles)
    rel = np.abs(a - b) / np.maximum(b, 0.02)
    assert abs(a.mean() / b.mean() - 1) < 0.01, (a.mean(), b.mean())
    assert rel.mean() < 0.02, rel.mean()


# --------------------------------------------------------------------------- normal maps

def normal_map_blend(tmp_path, strength, shader):
    """A rotated, scaled plane whose normal map (tangent space, Non-Color EXR) holds the
    normals of ridges running along U, under the studio HDRI."""
    import OpenImageIO as oiio
    path = textured_plane_blend(tmp_path, "Linear", "REPEAT", "exr", shader)
    bpy.ops.wm.open_mainfile(filepath=path)
    x = (np.arange(64) + 0.5) / 64
    slope = 0.8 * np.cos(2 * np.pi * 3 * x)                   # height' along V, 3 ridges
    n = np.stack(np.broadcast_arrays(0.0, -slope[:, None] + 0 * x[None, :], 1.0), axis=-1)
    n = n / np.linalg.norm(n, axis=-1, keepdims=True)
    pixels = (0.5 * n + 0.5)[::-1].astype(np.float32)          # rows top first, V up
    img_path = str(tmp_path / "normal.exr")
    out = oiio.ImageOutput.create(img_path)
    out.open(img_path, oiio.ImageSpec(64, 64, 3, "float"))
    out.write_image(np.ascontiguousarray(pixels))
    out.close()
    image = bpy.data.images.load(img_path)
    image.colorspace_settings.name = "Non-Color"
    tree = bpy.data.materials["Tex"].node_tree
    nodes, links = tree.nodes, tree.links
    bsdf = next(n for n in nodes if n.type.startswith("BSDF"))
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    nmap = nodes.new("ShaderNodeNormalMap")
    nmap.inputs["Strength"].default_value = strength
    links.new(tex.outputs["Color"], nmap.inputs["Color"])
    links.new(nmap.outputs["Normal"], bsdf.inputs["Normal"])
    plane = bpy.data.objects["Plane"]
    plane.rotation_euler = (0.0, 0.0, math.radians(30))
    plane.scale = (1.5, 1.5, 1.5)
    return studio_lit(path)


@pytest.mark.parametrize("strength, shader", [(1.0, "principled"), (0.6, "diffuse")])
def test_tangent_space_normal_map_agrees_with_cycles(tmp_path, strength, shader):
    from tessera.addon import export
    path = normal_map_blend(tmp_path, strength, shader)
    scene = export.export_file(path)
    assert "normal" in scene.materials.graphs[0] and scene.tangents is not None
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    rel, plain = differences_from_cycles(path, scene, without_input(scene, "normal"))
    assert rel < 0.02, rel
    # and the map matters: without it the image is measurably different
    assert plain > 5 * rel


def differences_from_cycles(path, *scenes) -> list:
    """Each scene's mean relative 8 x 8 block difference from Cycles' render of `path`
    (Tessera at 128 spp, Cycles at 512)."""
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    settings = RenderSettings(samples=128, strategy="mis", seed=1, light_samples=2)
    ours = [block_means(render_scene(s, settings).rgba[..., :3]) for s in scenes]
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = block_means(render_cycles(samples=512)[0][..., :3])
    return [float((np.abs(a - cycles) / np.maximum(cycles, 0.02)).mean()) for a in ours]


def test_a_normal_map_reads_the_tangents_of_the_uv_map_it_names(tmp_path):
    # the plane's second UV map is its first turned a quarter: the texture reads it, and
    # the Normal Map names it, while the render UV map stays the first. The render UV
    # map's tangents in its place turn every bent normal a quarter (tested to fail)
    import dataclasses
    from tessera.addon import export
    path = normal_map_blend(tmp_path, 1.0, "principled")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = read_through_second_uv_map("Turned", 1.0)
    next(n for n in tree.nodes if n.type == "NORMAL_MAP").uv_map = "Turned"
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = export.export_file(path)
    assert set(scene.tangent_sets) == {"Turned"} and scene.tangents is not None
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    rel, wrong = differences_from_cycles(
        path, scene, dataclasses.replace(scene, tangent_sets={"Turned": scene.tangents}))
    assert rel < 0.02, rel
    assert wrong > 3 * rel


def with_normal_graph(scene, **changes):
    """A shallow copy of the scene whose first material's normal graph has `changes`."""
    import copy
    import dataclasses
    out = copy.copy(scene)
    out.materials = copy.copy(scene.materials)
    graphs = dict(scene.materials.graphs[0])
    graphs["normal"] = dataclasses.replace(graphs["normal"], **changes)
    out.materials.graphs = [graphs] + list(scene.materials.graphs[1:])
    return out


def remapped(tree, source, low: float, high: float):
    """A Map Range node taking `source` (a texture's Color) to [low, high]; its Result."""
    mr = tree.nodes.new("ShaderNodeMapRange")
    mr.inputs["To Min"].default_value, mr.inputs["To Max"].default_value = low, high
    tree.links.new(source, mr.inputs["Value"])
    return mr.outputs["Result"]


def assert_textured_inputs_matter(path, inputs: tuple, **means):
    """The saved file's normal graph reads `inputs` per point, agrees with Cycles, and
    differs measurably from the same graph at the constant `means`."""
    from tessera.addon import export
    scene = export.export_file(path)
    assert not [w for w in scene.warnings if "'Tex'" in w], scene.warnings
    graph = scene.materials.graphs[0]["normal"]
    assert not any(isinstance(getattr(graph, name), float) for name in inputs)
    rel, constant = differences_from_cycles(path, scene, with_normal_graph(scene, **means))
    assert rel < 0.02, rel
    assert constant > 3 * rel, (constant, rel)


def test_a_textured_normal_map_strength_agrees_with_cycles(tmp_path):
    # the ridges' normal map at a strength from the random texture, 0-2 per texel; the
    # same map at its mean strength 1 is measurably different
    path = normal_map_blend(tmp_path, 1.0, "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    nmap = next(n for n in tree.nodes if n.type == "NORMAL_MAP")
    tree.links.new(remapped(tree, tree.nodes["Image Texture"].outputs["Color"], 0.0, 2.0),
                   nmap.inputs["Strength"])
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert_textured_inputs_matter(path, ("strength",), strength=1.0)


def test_a_bump_with_textured_strength_and_distance_agrees_with_cycles(tmp_path):
    # the ridges' image as a Bump's height, its Distance (0-0.2) and Strength (0.3-1)
    # from the random texture; at their mean values the image is measurably different
    path = normal_map_blend(tmp_path, 1.0, "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    nodes, links = tree.nodes, tree.links
    nmap = next(n for n in nodes if n.type == "NORMAL_MAP")
    bump = nodes.new("ShaderNodeBump")
    links.new(nmap.inputs["Color"].links[0].from_socket, bump.inputs["Height"])
    random_texels = nodes["Image Texture"].outputs["Color"]
    links.new(remapped(tree, random_texels, 0.0, 0.2), bump.inputs["Distance"])
    links.new(remapped(tree, random_texels, 0.3, 1.0), bump.inputs["Strength"])
    links.new(bump.outputs["Normal"], next(n for n in nodes if n.type == "BSDF_DIFFUSE").inputs["Normal"])
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert_textured_inputs_matter(path, ("distance", "strength"), distance=0.1, strength=0.65)


def test_a_normal_map_naming_a_missing_uv_map_leaves_the_normal(tmp_path):
    # as Cycles does (measured: its image then equals the one without the map)
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.settings import RenderSettings
    path = normal_map_blend(tmp_path, 1.0, "diffuse")
    bpy.ops.wm.open_mainfile(filepath=path)
    tree = bpy.data.materials["Tex"].node_tree
    next(n for n in tree.nodes if n.type == "NORMAL_MAP").uv_map = "Missing"
    bpy.ops.wm.save_as_mainfile(filepath=path)
    scene = export.export_file(path)
    assert scene.tangent_sets == {} and "normal" in scene.materials.graphs[0]
    # (the known sky light is off: it serves unbent points only, a different estimate)
    settings = RenderSettings(samples=4, strategy="mis", seed=1, light_samples=2,
                              use_irradiance_control=False)
    ours = render_scene(scene, settings).rgba
    plain = render_scene(without_input(scene, "normal"), settings).rgba
    np.testing.assert_allclose(ours, plain, atol=1e-6)


def without_input(scene, name):
    """A shallow copy of the scene whose materials lose their `name` graph (and, for
    alpha, their constant alpha too): the render the input is meant to change."""
    import copy
    out = copy.copy(scene)
    out.materials = copy.copy(scene.materials)
    out.materials.graphs = [{k: v for k, v in g.items() if k != name}
                            for g in scene.materials.graphs]
    if name == "alpha":
        out.materials.alpha = np.ones_like(scene.materials.alpha)
    return out


# --------------------------------------------------------------------------- alpha

def cutout_blend(tmp_path, kind):
    """A leaf-like cut-out (an RGBA texture's alpha, crisp) or a constant half alpha on a
    plane held over a grey floor under the studio HDRI, camera looking down through it."""
    import OpenImageIO as oiio
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    bpy.ops.mesh.primitive_plane_add(size=4.0)
    floor = bpy.context.active_object
    floor_mat = bpy.data.materials.new("Floor")
    floor_mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.5, 0.5, 0.5, 1)
    floor_mat.node_tree.nodes["Principled BSDF"].distribution = "GGX"
    floor.data.materials.append(floor_mat)
    bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 0.0, 0.6))
    leaf = bpy.context.active_object
    mat = bpy.data.materials.new("Leaf")
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes["Principled BSDF"]
    bsdf.distribution = "GGX"
    bsdf.inputs["Base Color"].default_value = (0.2, 0.6, 0.1, 1)
    if kind == "texture":
        yy, xx = np.mgrid[0:32, 0:32]
        alpha = (((xx // 4) + (yy // 4)) % 2).astype(np.float32)          # a checker of holes
        rgba = np.zeros((32, 32, 4), np.uint8)
        rgba[..., 0], rgba[..., 1], rgba[..., 2] = 40, 160, 30
        rgba[..., 3] = (alpha * 255).astype(np.uint8)
        path = str(tmp_path / "leaf.png")
        out = oiio.ImageOutput.create(path)
        out.open(path, oiio.ImageSpec(32, 32, 4, "uint8"))
        out.write_image(rgba)
        out.close()
        tex = nodes.new("ShaderNodeTexImage")
        tex.image, tex.interpolation = bpy.data.images.load(path), "Closest"
        links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        links.new(tex.outputs["Alpha"], bsdf.inputs["Alpha"])
    else:
        bsdf.inputs["Alpha"].default_value = 0.5
    leaf.data.materials.append(mat)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0.0, -2.2, 3.0), (math.radians(35), 0, 0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    world = bpy.data.worlds.new("w")
    scene.world = world
    blend = str(tmp_path / "cutout.blend")
    bpy.ops.wm.save_as_mainfile(filepath=blend)
    return studio_lit(blend)


@pytest.mark.parametrize("kind", ["texture", "constant"])
def test_alpha_cutouts_and_their_shadows_agree_with_cycles(tmp_path, kind):
    from tessera.addon import export
    from tessera.addon.pipeline import render_scene
    from tessera.core.metrics import block_means
    from tessera.core.settings import RenderSettings
    from support.cycles_reference import render_cycles
    path = cutout_blend(tmp_path, kind)
    scene = export.export_file(path)
    assert not [w for w in scene.warnings if "'Leaf'" in w], scene.warnings
    ours = render_scene(scene, RenderSettings(samples=128, strategy="mis", seed=1, light_samples=2)).rgba[..., :3]
    opaque = without_input(scene, "alpha")
    solid = render_scene(opaque, RenderSettings(samples=16, strategy="mis", seed=1)).rgba[..., :3]
    bpy.ops.wm.open_mainfile(filepath=path)
    cycles = render_cycles(samples=512, transparent_bounces=8)[0][..., :3]
    a, b, c = block_means(ours), block_means(cycles), block_means(solid)
    rel = np.abs(a - b) / np.maximum(b, 0.02)
    assert rel.mean() < 0.02, rel.mean()
    # the alpha matters: the same scene made opaque is far off
    assert (np.abs(c - b) / np.maximum(b, 0.02)).mean() > 5 * rel.mean()
