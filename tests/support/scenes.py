"""Synthetic scenes built from arrays: no Blender needed."""
from __future__ import annotations

import numpy as np

from tessera.core import scene as sc


def uv_sphere(center=(0, 0, 0), radius=1.0, rings=48, segments=96):
    """Triangle soup of a sphere with exact (analytic) corner normals."""
    th = np.linspace(0, np.pi, rings + 1)
    ph = np.linspace(0, 2 * np.pi, segments + 1)
    T, P = np.meshgrid(th, ph, indexing="ij")
    n = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1)
    a, b = n[:-1, :-1], n[1:, :-1]
    c, d = n[1:, 1:], n[:-1, 1:]
    tris = np.concatenate([np.stack([a, b, c], 2).reshape(-1, 3, 3),
                           np.stack([a, c, d], 2).reshape(-1, 3, 3)])
    area = np.linalg.norm(np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]), axis=1)
    tris = tris[area > 1e-12]          # the pole rings' fans have one degenerate half
    nrm = tris.copy()
    pos = tris * radius + np.asarray(center, float)
    return pos.astype(np.float32), nrm.astype(np.float32)


def plane(size=10.0, z=0.0):
    s = size / 2
    p = np.array([[[-s, -s, z], [s, -s, z], [s, s, z]], [[-s, -s, z], [s, s, z], [-s, s, z]]],
                 np.float32)
    return p, np.tile(np.array([0, 0, 1], np.float32), (2, 3, 1))


def look_at(eye, target, up=(0, 0, 1)) -> np.ndarray:
    eye, target, up = (np.asarray(x, float) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, up)
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, u, -f, eye
    return m


def make_scene(parts, materials, world, eye=(0, -6, 2), target=(0, 0, 0.5), res=(64, 48), **cam):
    """parts: list of (positions, normals, material_index)."""
    if parts:
        pos = np.concatenate([p for p, _, _ in parts])
        nrm = np.concatenate([n for _, n, _ in parts])
        mid = np.concatenate([np.full(len(p), m, np.int32) for p, _, m in parts])
    else:
        pos = np.zeros((0, 3, 3), np.float32)
        nrm = np.zeros((0, 3, 3), np.float32)
        mid = np.zeros(0, np.int32)
    camera = sc.Camera(matrix_world=look_at(eye, target), resolution_x=res[0],
                       resolution_y=res[1], **cam)
    return sc.Scene(pos, nrm, mid, sc.Materials.from_list(materials), camera, world).validate()


def sun_sky_image(width=256, height=128, sun_dir=(0.3, -0.4, 0.85), sun_ratio=1e5, sky=0.5):
    """Equirectangular map: a flat sky and a tiny sun sun_ratio x brighter (a few pixels)."""
    img = np.full((height, width, 3), sky, np.float32)
    img[..., 2] *= 1.4
    d = np.asarray(sun_dir, float)
    d /= np.linalg.norm(d)
    # Cycles' equirectangular convention: u = 0.5 - atan2(y, x) / 2pi, row 0 at +Z
    row = min(int((np.arccos(d[2]) / np.pi) * height), height - 2)
    col = min(int(((0.5 - np.arctan2(d[1], d[0]) / (2 * np.pi)) % 1.0) * width), width - 2)
    img[row:row + 2, col:col + 2] = sky * sun_ratio
    return img
