"""Camera rays with Blender's conventions (sensor fit, shift, pixel aspect, orthographic).

The view plane follows Blender's camera parameters: the sensor size applies to the fitted
axis (AUTO fits the larger side of the frame, with the sensor width), shift is measured
in units of the fitted side, and a pixel's sample position is uniform inside it (a box
filter of width one pixel, as Cycles' box filter). Image rows go top to bottom.
"""
from __future__ import annotations

import numpy as np

from .frames import dot3
from .scene import Camera


def view_plane(cam: Camera) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of the frame on the plane z = -1 (persp) or in scene units (ortho)."""
    w, h = cam.width, cam.height
    aspx, aspy = float(cam.pixel_aspect_x), float(cam.pixel_aspect_y)
    ycor = aspy / aspx
    fit = cam.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if w * aspx >= h * aspy else "VERTICAL"
        sensor = cam.sensor_width
    else:
        sensor = cam.sensor_width if fit == "HORIZONTAL" else cam.sensor_height
    viewfac = w if fit == "HORIZONTAL" else ycor * h
    size = cam.ortho_scale if cam.type == "ORTHO" else sensor / cam.lens
    pix = size / viewfac
    dx = cam.shift_x * viewfac
    dy = cam.shift_y * viewfac
    xmin, xmax = -0.5 * w + dx, 0.5 * w + dx
    ymin, ymax = -0.5 * ycor * h + dy, 0.5 * ycor * h + dy
    return xmin * pix, xmax * pix, ymin * pix, ymax * pix


def generate_rays(cam: Camera, px: np.ndarray, py: np.ndarray, jitter: np.ndarray):
    """World-space rays through pixels (px column from the left, py row from the top).

    jitter: (n, 2) uniforms, the position inside each pixel. Returns origins and unit
    directions, (n, 3) float64.
    """
    xmin, xmax, ymin, ymax = view_plane(cam)
    fx = (px + jitter[:, 0]) / cam.width
    fy = (py + jitter[:, 1]) / cam.height
    x = xmin + fx * (xmax - xmin)
    y = ymax - fy * (ymax - ymin)
    m = np.asarray(cam.matrix_world, np.float64)
    rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)  # drop any scale on the camera object
    n = px.shape[0]
    if cam.type == "ORTHO":
        local_o = np.stack([x, y, np.zeros(n)], axis=1)
        origins = local_o @ rot.T + m[:3, 3]
        d = np.broadcast_to(-rot[:, 2], (n, 3)).copy()
        return origins + d * cam.clip_start, d
    local_d = np.stack([x, y, -np.ones(n)], axis=1)
    d = local_d @ rot.T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    origins = np.broadcast_to(m[:3, 3], (n, 3)).copy()
    # Cycles starts camera rays at the near clip plane (measured along the view axis);
    # dot3, not `d @ axis`: a BLAS matrix-vector product wakes OpenBLAS's threads, which
    # then spin beside the render's own (core/color.py's luminance)
    t0 = cam.clip_start / np.maximum(-dot3(d, rot[:, 2]), 1e-12)
    return origins + d * t0[:, None], d


def clip_lengths(cam: Camera, dirs: np.ndarray) -> np.ndarray:
    """(n,) how far camera rays along unit dirs (n, 3) reach from their start (the near
    clip plane, see generate_rays) to the far one: Cycles ends a camera ray at clip_end,
    measured along the view axis, and what lies beyond shows the world."""
    length = max(0.0, float(cam.clip_end) - float(cam.clip_start))
    if cam.type == "ORTHO":
        return np.full(dirs.shape[0], length)
    m = np.asarray(cam.matrix_world, np.float64)
    forward = -m[:3, 2] / np.linalg.norm(m[:3, 2])
    return length / np.maximum(dot3(dirs, forward), 1e-12)
