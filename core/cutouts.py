"""Surfaces rays pass through: where a material's Alpha is below 1 (leaves cut out of a
texture, a half-transparent veil), as Cycles treats Principled Alpha; and objects whose
ray visibility hides them from camera rays or from shadow rays (Cycles' Visibility >
Ray Visibility > Camera, Shadow).

Cycles shades alpha as a mix of the BSDF (weight alpha) and a Transparent BSDF (weight
1 - alpha): a camera ray continues straight through with the rest of its weight, and a
shadow ray is dimmed by 1 - alpha at every surface it crosses. Here both are done by
choice, unbiased: a ray passes a surface with probability 1 - alpha (else it stops there
and that surface is shaded, or blocks the light), up to MAX_CROSSINGS surfaces (Cycles'
default Transparent bounces; beyond, the surface counts as opaque). The choices come from
a hash of the ray itself, so an image does not depend on how it was cut into batches.
"""
from __future__ import annotations

import numpy as np

from .rng import mix64
from .scene import RAY_CAMERA, RAY_SHADOW
from .shader_graph import as_value, point_context

MAX_CROSSINGS = 8
# rays that continue a path (a BSDF sample, a mirror's reflection): every object stops
# them, whatever its camera and shadow visibility (alpha aside)
RAY_PATH = 0


class Cutouts:
    """The scene's materials with alpha and its objects' ray visibility, and ray queries
    that pass through what they may."""

    def __init__(self, scene):
        mats = scene.materials
        self.scene = scene
        self.alpha = np.asarray(mats.alpha, np.float64)
        self.graphs = [g.get("alpha") for g in mats.graphs]
        self._graphed = np.array([g is not None for g in self.graphs], bool)
        self.has_alpha = (self.alpha < 1.0) | self._graphed
        flags = scene.ray_flags
        self.flags = None if flags is None else np.asarray(flags, np.uint8)

    @property
    def any(self) -> bool:
        return bool(self.has_alpha.any()) or (
            self.flags is not None and bool(((self.flags & (RAY_CAMERA | RAY_SHADOW))
                                             != (RAY_CAMERA | RAY_SHADOW)).any()))

    def _crossable(self, prim: np.ndarray, kind: int) -> np.ndarray:
        """Hits a ray of `kind` (RAY_CAMERA or RAY_SHADOW) may pass."""
        p = np.maximum(prim, 0)
        out = self.has_alpha[self.scene.material_ids[p]]
        if self.flags is not None and kind != RAY_PATH:
            out = out | ((self.flags[p] & kind) == 0)
        return out & (prim >= 0)

    def _pass_probability(self, prim, u, v, kind: int) -> np.ndarray:
        """1 - alpha, or 1 for an object the ray does not see."""
        through = 1.0 - self.alpha_at(prim, u, v)
        if self.flags is not None and kind != RAY_PATH:
            through = np.where((self.flags[prim] & kind) == 0, 1.0, through)
        return through

    def alpha_at(self, prim: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(n,) alpha at hits on triangles `prim` with barycentrics (u, v) of corners 1, 2."""
        sc = self.scene
        mat = sc.material_ids[prim]
        out = self.alpha[mat].copy()
        for m in np.unique(mat[self._graphed[mat]]):
            sel = np.flatnonzero(mat == m)
            w = np.stack([1.0 - u[sel] - v[sel], u[sel], v[sel]], axis=-1)
            value = as_value(self.graphs[int(m)].evaluate(point_context(sc, w, prim[sel],
                                                                       sc.textures)))
            out[sel] = np.clip(np.nan_to_num(value), 0.0, 1.0)
        return out

    def intersect(self, tracer, origins: np.ndarray, dirs: np.ndarray, tmax=None,
                  kind: int = RAY_CAMERA):
        """Closest hits that stop rays of `kind` (Hits), and the origins they are
        measured from (moved past the surfaces crossed)."""
        origins = np.array(origins, np.float64)
        hits = tracer.intersect(origins, dirs, tmax)
        left = None if tmax is None else np.asarray(tmax, np.float64).copy()
        todo = np.flatnonzero(self._crossable(hits.prim, kind))
        for depth in range(MAX_CROSSINGS):
            if todo.size == 0:
                break
            p = self._pass_probability(hits.prim[todo], hits.u[todo], hits.v[todo], kind)
            through = _uniform(origins[todo], dirs[todo], depth) < p
            todo = todo[through]
            if todo.size == 0:
                break
            t = hits.t[todo].astype(np.float64)
            points = origins[todo] + dirs[todo] * t[:, None]
            origins[todo] = points + dirs[todo] * tracer.offset_at(points)[:, None]
            sub = None
            if left is not None:
                left[todo] = np.maximum(left[todo] - t, 0.0)
                sub = left[todo]
            again = tracer.intersect(origins[todo], dirs[todo], sub)
            for name in ("prim", "t", "u", "v"):
                getattr(hits, name)[todo] = getattr(again, name)
            todo = todo[self._crossable(again.prim, kind)]
        if todo.size and self.flags is not None and kind != RAY_PATH:
            # past MAX_CROSSINGS an alpha surface counts as opaque, but an object the ray
            # does not see must never stop it
            unseen = todo[(self.flags[hits.prim[todo]] & kind) == 0]
            hits.prim[unseen] = -1
        return hits, origins

    def occluded(self, tracer, origins: np.ndarray, dirs: np.ndarray,
                 kind: int = RAY_SHADOW) -> np.ndarray:
        """True where the ray is stopped: by an opaque surface its kind sees (RAY_SHADOW
        or RAY_PATH), or by a cut-out surface by choice, with probability alpha."""
        blocked = tracer.occluded(origins, dirs)
        idx = np.flatnonzero(blocked)
        if idx.size == 0:
            return blocked
        hits, _ = self.intersect(tracer, origins[idx], dirs[idx], kind=kind)
        blocked[idx] = hits.hit
        return blocked


def _uniform(origins: np.ndarray, dirs: np.ndarray, depth: int) -> np.ndarray:
    """(n,) uniforms in [0, 1) from the rays' own bits and the crossing's depth."""
    bits = np.ascontiguousarray(np.concatenate([origins, dirs], axis=1), np.float64).view(np.uint64)
    with np.errstate(over="ignore"):
        k = np.full(bits.shape[0], np.uint64(0x9E3779B97F4A7C15 * (depth + 1) & 0xFFFFFFFFFFFFFFFF))
        for j in range(bits.shape[1]):
            k = mix64(k ^ bits[:, j])
    return (k >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))
