"""Ray queries against the scene's triangles with Embree (embreex), batched.

Rays are sent in chunks of CHUNK so that a call never holds more than a few tens of MB of
ray data. An empty scene needs no Embree scene: everything misses.
"""
from __future__ import annotations

import dataclasses

import numpy as np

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
        # any feature size; `extent` (the geometry's size) only sets a floor near the origin.
        self.min_offset = float(extent) * 1e-6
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
        return np.maximum(np.abs(points).max(axis=1) * 2e-5, self.min_offset)

    def intersect(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        n = origins.shape[0]
        if self._scene is None or n == 0:
            return Hits(np.full(n, -1, np.int64), np.full(n, FAR, np.float32),
                        np.zeros(n, np.float32), np.zeros(n, np.float32))
        prim, t, u, v = [], [], [], []
        for i in range(0, n, CHUNK):
            o = np.ascontiguousarray(origins[i:i + CHUNK], np.float32)
            d = np.ascontiguousarray(dirs[i:i + CHUNK], np.float32)
            r = self._scene.run(o, d, output=1)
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
