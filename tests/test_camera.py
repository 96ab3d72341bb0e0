"""Camera rays against Blender's own view frame (camera.view_frame through bpy)."""
import numpy as np
import pytest

from tessera.core.camera import generate_rays, view_plane
from tessera.core.scene import Camera

bpy = pytest.importorskip("bpy")

CASES = [
    dict(type="PERSP", sensor_fit="AUTO", res=(640, 480)),
    dict(type="PERSP", sensor_fit="AUTO", res=(300, 700)),
    dict(type="PERSP", sensor_fit="HORIZONTAL", res=(300, 700), shift_x=0.2, shift_y=-0.1),
    dict(type="PERSP", sensor_fit="VERTICAL", res=(640, 360), shift_x=-0.3),
    dict(type="PERSP", sensor_fit="AUTO", res=(640, 480), aspect=(2.0, 1.0)),
    dict(type="ORTHO", sensor_fit="AUTO", res=(640, 480), shift_y=0.25),
    dict(type="ORTHO", sensor_fit="VERTICAL", res=(400, 500)),
]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['type']}-{c['sensor_fit']}-{c['res']}")
def test_view_plane_matches_blender_view_frame(case):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    data = bpy.data.cameras.new("cam")
    data.type = case["type"]
    data.lens, data.sensor_width, data.sensor_height = 35.0, 32.0, 18.0
    data.sensor_fit = case["sensor_fit"]
    data.shift_x, data.shift_y = case.get("shift_x", 0.0), case.get("shift_y", 0.0)
    data.ortho_scale = 7.5
    scene.render.resolution_x, scene.render.resolution_y = case["res"]
    ax, ay = case.get("aspect", (1.0, 1.0))
    scene.render.pixel_aspect_x, scene.render.pixel_aspect_y = ax, ay
    frame = np.array([tuple(v) for v in data.view_frame(scene=scene)])
    cam = Camera(matrix_world=np.eye(4), type=data.type, lens=data.lens,
                 sensor_width=data.sensor_width, sensor_height=data.sensor_height,
                 sensor_fit=data.sensor_fit, shift_x=data.shift_x, shift_y=data.shift_y,
                 ortho_scale=data.ortho_scale, resolution_x=case["res"][0],
                 resolution_y=case["res"][1], pixel_aspect_x=ax, pixel_aspect_y=ay)
    xmin, xmax, ymin, ymax = view_plane(cam)
    if cam.type == "PERSP":
        frame = frame[:, :2] / -frame[:, 2:3]   # Blender's frame sits at some depth; project to z=-1
    else:
        frame = frame[:, :2]
    np.testing.assert_allclose([frame[:, 0].min(), frame[:, 0].max(), frame[:, 1].min(),
                                frame[:, 1].max()], [xmin, xmax, ymin, ymax], rtol=1e-5, atol=1e-6)


def test_rays_span_the_frame_corners_and_follow_the_camera_transform():
    m = np.eye(4)
    m[:3, :3] = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]   # camera -Z looks along world -Y
    m[:3, 3] = [1, 2, 3]
    cam = Camera(matrix_world=m, resolution_x=4, resolution_y=2, clip_start=0.0)
    o, d = generate_rays(cam, np.array([0.0, 3.0]), np.array([0.0, 1.0]),
                         np.array([[0.0, 0.0], [1.0, 1.0]]))
    xmin, xmax, ymin, ymax = view_plane(cam)
    expect = np.array([[xmin, ymax, -1.0], [xmax, ymin, -1.0]]) @ m[:3, :3].T
    expect /= np.linalg.norm(expect, axis=1, keepdims=True)
    np.testing.assert_allclose(d, expect, atol=1e-12)
    np.testing.assert_allclose(o, [[1, 2, 3], [1, 2, 3]])


@pytest.mark.parametrize("cam_type", ["PERSP", "ORTHO"])
def test_objects_beyond_clip_end_show_the_world_as_in_cycles(cam_type):
    # Cycles ends camera rays at the far clip plane, measured along the view axis: a
    # ground 10 m below a camera looking straight down fills the whole frame, corners
    # included (their rays are longer than 10.05 m), at clip_end 10.05, and is gone, the
    # world shown instead, at 9.95
    import dataclasses

    from support.scenes import make_scene, plane
    from tessera.core.integrator import render
    from tessera.core.scene import DIFFUSE, World
    from tessera.core.settings import RenderSettings
    sky = np.array([0.2, 0.4, 0.9], np.float32)
    scene = make_scene([(*plane(size=400), 0)], [dict(name="d", kind=DIFFUSE)], World(color=sky),
                       eye=(0, 0, 10), target=(0, 0.0001, 0), res=(16, 12), type=cam_type)
    images = {}
    for end in (9.95, 10.05):
        scene.camera = dataclasses.replace(scene.camera, clip_end=end)
        images[end] = render(scene, RenderSettings(samples=1, strategy="mis", seed=1)).rgba[..., :3]
    np.testing.assert_allclose(images[9.95], np.broadcast_to(sky, images[9.95].shape), rtol=1e-6)
    assert (np.abs(images[10.05] - sky).max(axis=-1) > 1e-2).all()
