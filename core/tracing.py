"""Ray queries against the scene's triangles with Embree (embreex), batched.

Rays are sent in chunks of CHUNK so that a call never holds more than a few tens of MB of
ray data. An empty scene needs no Embree scene: everything misses.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .frames import dot3, max3, norm3, weighted_corners

CHUNK = 1 << 16
FAR = np.float32(1e30)


@dataclasses.dataclass
class Hits:
    prim: np.ndarray   # (n,) int64, -1 for a miss
    t: np.ndarray      # (n,) float32
    u: np.ndarray      # (n,) float32 barycentric of corner 1
    v: np.ndarray      # (n,) float32 barycentric of corner 2

    @property
    def hit(self) -> np.ndarray:
        return self.prim >= 0


class Tracer:
    def __init__(self, positions: np.ndarray, extent: float = 1.0):
        """positions: (T, 3, 3) world-space triangle corners."""
        self.triangle_count = int(positions.shape[0])
        # Spawned rays start off the surface by a distance that clears the float32
        # rounding of the hit point (relative to its own coordinates) and stays far below
        # any feature size; `extent` (the geometry's size) only sets a floor near the
        # origin, and a tiny one: a 1 cm bead on a 20 km ground keeps its contact shadow
        # (at 1e-6 of the extent, 2 cm, it had none; Embree showed no self-hits down to 1e-9)
        self.min_offset = float(extent) * 1e-9
        self._scene = None
        if self.triangle_count:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
            verts = np.ascontiguousarray(positions.reshape(-1, 3), np.float32)
            idx = np.arange(verts.shape[0], dtype=np.int32).reshape(-1, 3)
            self._scene = rtcore_scene.EmbreeScene()
            self._mesh = TriangleMesh(self._scene, verts, idx)

    def offset_at(self, points: np.ndarray) -> np.ndarray:
        """(n,) distance to move a spawned ray's origin off the surface at points (n, 3)."""
        return np.maximum(max3(np.abs(points)) * 2e-5, self.min_offset)

    def spawn_origins(self, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Origins of rays leaving points (n, 3) on the side of normals (n, 3)."""
        return points + normals * self.offset_at(points)[:, None]

    def intersect(self, origins: np.ndarray, dirs: np.ndarray, tmax=None) -> Hits:
        """Closest hits before tmax (n,) (default: infinity)."""
        n = origins.shape[0]
        if self._scene is None or n == 0:
            return Hits(np.full(n, -1, np.int64), np.full(n, FAR, np.float32),
                        np.zeros(n, np.float32), np.zeros(n, np.float32))
        prim, t, u, v = [], [], [], []
        for i in range(0, n, CHUNK):
            o = np.ascontiguousarray(origins[i:i + CHUNK], np.float32)
            d = np.ascontiguousarray(dirs[i:i + CHUNK], np.float32)
            dist = (None if tmax is None
                    else np.ascontiguousarray(np.minimum(tmax[i:i + CHUNK], FAR), np.float32))
            r = self._scene.run(o, d, dists=dist, output=1)
            prim.append(r["primID"].astype(np.int64))
            t.append(r["tfar"])
            u.append(r["u"])
            v.append(r["v"])
        return Hits(np.concatenate(prim), np.concatenate(t), np.concatenate(u), np.concatenate(v))

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, tmax=None) -> np.ndarray:
        """True where something lies along the ray before tmax (default: infinity)."""
        n = origins.shape[0]
        if self._scene is None or n == 0:
            return np.zeros(n, bool)
        out = np.empty(n, bool)
        for i in range(0, n, CHUNK):
            o = np.ascontiguousarray(origins[i:i + CHUNK], np.float32)
            d = np.ascontiguousarray(dirs[i:i + CHUNK], np.float32)
            dist = None if tmax is None else np.ascontiguousarray(tmax[i:i + CHUNK], np.float32)
            r = self._scene.run(o, d, dists=dist, query="OCCLUDED")
            out[i:i + CHUNK] = r != -1
        return out


@dataclasses.dataclass
class SurfaceHits:
    """Where rays hit: arrays over the hits taken."""
    position: np.ndarray   # (n, 3) float64
    ng: np.ndarray         # (n, 3) unit geometric normal, turned toward the ray's origin
    flip: np.ndarray       # (n, 1) -1 where the ray meets the back of the triangle (its winding)
    bary: np.ndarray       # (n, 3) barycentric weights of the triangle's corners


def surface_at(triangles: np.ndarray, hits: Hits, idx: np.ndarray, dirs: np.ndarray,
               origins: np.ndarray) -> SurfaceHits:
    """Hit points `idx` of `hits` on `triangles` (T, 3, 3), for rays from `origins` along
    `dirs` (n, 3). A back face is seen as its front (Cycles turns both normals toward the
    ray).

    The point is where the ray meets the triangle's plane, in float64: Embree's float32
    barycentrics place it only to about 1e-7 of the triangle's size (0.6 mm on a 20 km
    ground, as much as the bead sitting on it would notice). Grazing rays, where that
    division is ill-conditioned, keep the barycentric point."""
    tri = hits.prim[idx]
    u, v = hits.u[idx].astype(np.float64), hits.v[idx].astype(np.float64)
    bary = np.stack([1.0 - u - v, u, v], axis=1)
    corners = triangles[tri].astype(np.float64)
    ng = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    ng /= np.maximum(norm3(ng)[:, None], 1e-300)
    cos = dot3(ng, dirs)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = dot3(ng, corners[:, 0] - origins) / cos
    on_plane = origins + dirs * t[:, None]
    steep = (np.abs(cos) > 1e-3) & np.isfinite(t) & (t >= 0)
    position = np.where(steep[:, None], on_plane, weighted_corners(bary, corners))
    flip = np.where(cos > 0, -1.0, 1.0)[:, None]
    return SurfaceHits(position, ng * flip, flip, bary)
