"""Environment.radiance against Cycles itself: render the world through an equirectangular
panorama camera and compare pixel by pixel (block means for real HDRIs).

Cycles' panorama camera (blender/sync camera.cpp + kernel/camera/projection.h): the camera
matrix gets an extra basis change so that, in Blender camera space (looking down -Z, +Y up),
the Cycles panorama direction d_c maps to (-d_c.y, d_c.z, -d_c.x); d_c = spherical(theta, phi)
with phi = pi - 2 pi u, theta = pi - pi v (default +-180 / +-90 degree range), where
u = raster_x / width and v = raster_y / height, raster y counted from the BOTTOM row.
With a box filter of width 1 a camera sample is uniform inside its pixel.
"""
from __future__ import annotations

import os

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
oiio = pytest.importorskip("OpenImageIO")
import mathutils  # noqa: E402  (comes with bpy)

from tessera.core.environment import Environment  # noqa: E402
from tessera.core.scene import World  # noqa: E402

W, H = 128, 64
PANO_BASIS = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])
LOOK_PLUS_X = (np.pi / 2, 0.0, -np.pi / 2)   # camera looking at +X with +Z up


def hdri_path(name: str) -> str:
    path = os.path.join(bpy.utils.system_resource("DATAFILES", path="studiolights/world"), name)
    if not os.path.exists(path):
        pytest.skip(f"Blender HDRI {name} not found")
    return path


def read_rgb(path: str) -> np.ndarray:
    buf = oiio.ImageBuf(path)
    px = buf.get_pixels(oiio.FLOAT)
    assert px is not None and px.size, buf.geterror()
    return np.ascontiguousarray(px[..., :3], dtype=np.float32)


def euler_matrix(rot) -> np.ndarray:
    return np.array(mathutils.Euler(tuple(rot), "XYZ").to_matrix(), np.float64)


def render_world(out: str, *, image_path=None, color=(0.0, 0.0, 0.0), strength=1.0,
                 rotation=None, scale=None, location=None, cam_rot=LOOK_PLUS_X, spp=64):
    """Render the world alone through a panorama camera; return (pixels top row first,
    camera rotation matrix)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    sc.render.engine = "CYCLES"
    cy = sc.cycles
    cy.device = "CPU"
    cy.samples = spp
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.max_bounces = 0
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 1.0
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.seed = 0
    sc.render.resolution_x, sc.render.resolution_y = W, H
    sc.render.resolution_percentage = 100
    sc.render.threads_mode = "FIXED"
    sc.render.threads = 2
    sc.render.image_settings.file_format = "OPEN_EXR"
    sc.render.image_settings.color_depth = "32"
    sc.view_settings.view_transform = "Standard"
    sc.render.filepath = out

    cam = bpy.data.cameras.new("pano")
    cam.type = "PANO"
    cam.panorama_type = "EQUIRECTANGULAR"
    ob = bpy.data.objects.new("pano", cam)
    ob.rotation_euler = cam_rot
    sc.collection.objects.link(ob)
    sc.camera = ob

    world = bpy.data.worlds.new("world")
    sc.world = world
    if world.node_tree is None:
        world.use_nodes = True
    nt = world.node_tree
    nt.nodes.clear()
    bg = nt.nodes.new("ShaderNodeBackground")
    bg.inputs["Strength"].default_value = strength
    bg.inputs["Color"].default_value = (*color, 1.0)
    nt.links.new(bg.outputs["Background"], nt.nodes.new("ShaderNodeOutputWorld").inputs["Surface"])
    if image_path is not None:
        tex = nt.nodes.new("ShaderNodeTexEnvironment")
        tex.image = bpy.data.images.load(image_path)
        assert tex.interpolation == "Linear" and tex.projection == "EQUIRECTANGULAR"
        nt.links.new(tex.outputs["Color"], bg.inputs["Color"])
        if rotation is not None or scale is not None or location is not None:
            coords = nt.nodes.new("ShaderNodeTexCoord")
            mp = nt.nodes.new("ShaderNodeMapping")
            mp.vector_type = "POINT"
            if rotation is not None:
                mp.inputs["Rotation"].default_value = rotation
            if scale is not None:
                mp.inputs["Scale"].default_value = scale
            if location is not None:
                mp.inputs["Location"].default_value = location
            nt.links.new(coords.outputs["Generated"], mp.inputs["Vector"])
            nt.links.new(mp.outputs["Vector"], tex.inputs["Vector"])
    bpy.context.view_layer.update()
    cam_matrix = np.array(ob.matrix_world, np.float64)[:3, :3]
    bpy.ops.render.render(write_still=True)
    px = read_rgb(out)
    assert px.shape == (H, W, 3)
    return px, cam_matrix


def camera_directions(cam_matrix, rows, nu: int, nv: int) -> np.ndarray:
    """(len(rows), W, nv * nu, 3) world directions on a stratified grid inside each pixel."""
    su, sv = (np.arange(nu) + 0.5) / nu, (np.arange(nv) + 0.5) / nv
    u = (np.arange(W)[:, None] + su[None, :]) / W                           # (W, nu)
    v = ((H - 1 - np.asarray(rows))[:, None] + sv[None, :]) / H             # (R, nv)
    phi = (np.pi - 2 * np.pi * u)[None, :, None, :]
    theta = (np.pi - np.pi * v)[:, None, :, None]
    dc = np.stack(np.broadcast_arrays(np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                                      np.cos(theta)), -1)
    d = dc @ (cam_matrix @ PANO_BASIS).T
    return d.reshape(len(rows), W, nv * nu, 3)


def tessera_pixels(env: Environment, cam_matrix, n: int = 8) -> np.ndarray:
    """What a box-filtered pixel sees: the mean radiance over its footprint. The rows at the
    poles get many more points in v: there Cycles' REPEAT blend lives in a sliver."""
    out = env.radiance(camera_directions(cam_matrix, np.arange(H), n, n)).mean(axis=2)
    ends = [0, H - 1]
    out[ends] = env.radiance(camera_directions(cam_matrix, ends, n, 16 * n)).mean(axis=2)
    return out.astype(np.float64)


def block_rel(a: np.ndarray, b: np.ndarray, k: int = 8) -> np.ndarray:
    """Relative difference of k x k block means, per block and channel."""
    def blocks(x):
        return x.reshape(H // k, k, W // k, k, 3).mean(axis=(1, 3))
    ba, bb = blocks(a), blocks(b)
    return np.abs(ba - bb) / np.maximum(bb, 1e-6 * bb.max())


def test_mapping_euler_convention():
    rot = (0.3, -0.5, 1.2)
    cx, sx, cy, sy, cz, sz = (np.cos(rot[0]), np.sin(rot[0]), np.cos(rot[1]), np.sin(rot[1]),
                              np.cos(rot[2]), np.sin(rot[2]))
    # Cycles' euler_to_transform rows (util/transform.h), i.e. Rz @ Ry @ Rx
    cycles = np.array([[cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz],
                       [cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz],
                       [-sy, cy * sx, cy * cx]])
    assert np.allclose(euler_matrix(rot), cycles, atol=1e-6)


def test_constant_world_matches_cycles(tmp_path):
    px, _ = render_world(str(tmp_path / "c.exr"), color=(0.2, 0.5, 0.8), strength=2.0, spp=4)
    env = Environment(World(color=np.array([0.2, 0.5, 0.8], np.float32), strength=2.0))
    d = np.random.default_rng(0).normal(size=(H, W, 3))
    assert np.allclose(px, env.radiance(d), rtol=1e-5, atol=0)


def test_synthetic_map_pixel_exact(tmp_path):
    # a coarse random map: orientation, texel centres, u seam wrap and Cycles' REPEAT blend
    # across the poles are all visible per pixel (each texel spans 8 x 8 render pixels)
    img = np.random.default_rng(1).uniform(0.05, 1.0, (8, 16, 3)).astype(np.float32)
    img[0] *= 4.0                                   # top and bottom rows very different
    path = str(tmp_path / "map.exr")
    spec = oiio.ImageSpec(16, 8, 3, oiio.FLOAT)
    buf = oiio.ImageBuf(spec)
    buf.set_pixels(oiio.ROI(0, 16, 0, 8, 0, 1, 0, 3), img)
    assert buf.write(path), buf.geterror()
    assert np.array_equal(read_rgb(path), img)
    px, cam = render_world(str(tmp_path / "r.exr"), image_path=path, strength=1.5, spp=128)
    env = Environment(World(image=read_rgb(path), strength=1.5))
    mine = tessera_pixels(env, cam)
    rel = np.abs(mine - px) / px
    assert rel.mean() < 1e-3 and rel.max() < 0.02, (rel.mean(), rel.max())
    # the pole rows really are blends of the top and bottom texel rows
    flat_top = env.radiance(camera_directions(cam, [0], 1, 1)[:, :, 0])
    assert np.abs(flat_top - 1.5 * img[0, :, None].repeat(8, 1).reshape(1, -1, 3)).mean() > 0.1
    # and a vertically flipped map would not match
    flipped = Environment(World(image=read_rgb(path)[::-1].copy(), strength=1.5))
    assert (np.abs(tessera_pixels(flipped, cam) - px) / px).mean() > 0.1


def test_synthetic_map_scale_location_mapping(tmp_path):
    img = np.random.default_rng(2).uniform(0.05, 1.0, (8, 16, 3)).astype(np.float32)
    path = str(tmp_path / "map.exr")
    buf = oiio.ImageBuf(oiio.ImageSpec(16, 8, 3, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(0, 16, 0, 8, 0, 1, 0, 3), img)
    assert buf.write(path), buf.geterror()
    rot, scale, loc = (0.3, -0.5, 1.2), (1.0, 2.0, 0.5), (0.3, -0.2, 0.1)
    px, cam = render_world(str(tmp_path / "r.exr"), image_path=path, strength=1.0,
                           rotation=rot, scale=scale, location=loc, spp=128)
    w = World(image=read_rgb(path), rotation=euler_matrix(rot),
              mapping_scale=np.array(scale), mapping_location=np.array(loc))
    mine = tessera_pixels(Environment(w), cam)
    rel = block_rel(mine, px)
    assert rel.mean() < 2e-3 and rel.max() < 0.03, (rel.mean(), rel.max())


def test_hdri_matches_cycles(tmp_path):
    path = hdri_path("forest.exr")
    px, cam = render_world(str(tmp_path / "r.exr"), image_path=path, strength=2.0, spp=128)
    env = Environment(World(image=read_rgb(path), strength=2.0))
    rel = block_rel(tessera_pixels(env, cam), px)
    assert rel.mean() < 5e-3 and rel.max() < 0.05, (rel.mean(), rel.max())
    # sanity: a mirrored lookup is far off
    mirrored = Environment(World(image=read_rgb(path)[:, ::-1].copy(), strength=2.0))
    assert block_rel(tessera_pixels(mirrored, cam), px).mean() > 10 * rel.mean()


def test_hdri_rotated_mapping_matches_cycles(tmp_path):
    path = hdri_path("sunset.exr")
    rot = (0.3, -0.5, 1.2)
    # a tilted camera too, so the panorama directions are not just the map's own grid
    px, cam = render_world(str(tmp_path / "r.exr"), image_path=path, strength=2.0,
                           rotation=rot, cam_rot=(1.1, 0.4, -0.7), spp=128)
    R = euler_matrix(rot)
    env = Environment(World(image=read_rgb(path), strength=2.0, rotation=R))
    rel = block_rel(tessera_pixels(env, cam), px)
    assert rel.mean() < 5e-3 and rel.max() < 0.05, (rel.mean(), rel.max())
    # the transposed rotation (inverse mapping) must not match
    wrong = Environment(World(image=read_rgb(path), strength=2.0, rotation=R.T))
    assert block_rel(tessera_pixels(wrong, cam), px).mean() > 10 * rel.mean()
