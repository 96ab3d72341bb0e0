"""What one camera sample computes.

A camera sample is one jittered primary ray; at its hit point the strategy draws K
directions per technique (the light samples, which share the point's setup), shadow rays
test visibility, and delta (mirror) lobes add their reflection exactly. The random numbers
are core/sample_pattern.py's, keyed by (seed, pixel, sample index), so a sample's value
does not depend on the batch it is shaded in.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from . import brdf, jit, light_samples_compiled, rng
from .camera import clip_lengths, generate_rays
from .color import luminance
from .frames import any3, dot3, norm3, weighted_corners
from .cutouts import RAY_PATH, Cutouts
from .environment import Environment
from .render_passes import BACKGROUND_DEPTH, PASSES
from .sample_pattern import SampleNumbers
from .scene import RAY_CATCHER, RAY_HOLDOUT, RAY_SHADOW
from .shader_graph import MaterialInputs
from .shading import ShadingPoints
from .strategies import DIMS_PER_TECHNIQUE, estimate, technique_dims
from .sun import Sky
from .tracing import Tracer, surface_at

# points shaded together are capped so that per-point region tables (points x triangles)
# stay near this many entries: bounded memory (tens of MB per thread). Not smaller: each
# chunk's many NumPy calls hold Python's lock, and at 1 M entries (4096 points at M = 256)
# a second thread added 1.5x, at 2 M 1.8x (metal_sun)
_REGION_TABLE_ENTRIES = 1 << 21
_MIN_REGION_CHUNK = 1024
# and so that points x light samples stays under this many directions per technique: at
# 2 light samples a whole batch of today's largest (128 x 128 pixels x 8 samples), at 16
# an eighth of it, so memory_budget's bytes per camera sample hold for any count
_DIRECTIONS_PER_CHUNK = 1 << 18


def _diffuse_part(points, wi, contrib) -> np.ndarray:
    """The part of light samples' contributions contrib (n, K, 3) along wi that the
    diffuse lobe reflects: in proportion to the lobes' values there, channel by channel."""
    f = points.eval_pdf(wi)[0]
    share = np.divide(brdf.diffuse_value_prepared(points.bsdf, wi), f,
                      out=np.zeros_like(f), where=f > 0)
    return contrib * np.minimum(share, 1.0)


def _where_seen(seen: np.ndarray, part: np.ndarray) -> np.ndarray:
    """part (..., 3) where `seen` (the visible contributions, same shape) is not 0."""
    shape = seen.shape
    return np.where(any3(seen.reshape(-1, 3))[:, None], part.reshape(-1, 3), 0.0).reshape(shape)


def _light(seen: np.ndarray, contrib: np.ndarray, control) -> np.ndarray:
    """(n, 3) the mean over K light samples of what they add: the visible contributions
    seen (n * K, 3), or on `control` points (n,) minus the blocked ones, contrib (n, K, 3)
    (their known unshadowed light is added apart)."""
    seen = seen.reshape(contrib.shape)
    if control is not None:
        seen = np.where(control[:, None, None], seen - contrib, seen)
    return seen.mean(axis=1)


def _first_of_each_pixel(pixel_of: np.ndarray) -> np.ndarray:
    """(n,) for each point, the first point (in batch order) of the same pixel."""
    _, first, inverse = np.unique(pixel_of, return_index=True, return_inverse=True)
    return first[inverse]


class CameraSampleShader:
    """Shades camera samples of a scene with one strategy (thread-safe: it keeps no
    per-batch state)."""

    def __init__(self, scene, settings, tracer, environment, strategy, region_plan=None,
                 irradiance=None):
        self.scene, self.settings = scene, settings
        # core/irradiance.py's E(n), the control variate of Lambert points, or None
        self.irradiance = irradiance
        self.tracer, self.environment, self.strategy = tracer, environment, strategy
        # the radiance along escaping rays: the World and the suns' cones
        camera_world = scene.world.as_seen_by_the_camera()
        bands = scene.world.camera_bands
        self.sky = Sky(environment, scene.suns,
                       None if camera_world is scene.world and not bands
                       else Environment(camera_world, bands))
        self._chunk = None if region_plan is None else max(
            _MIN_REGION_CHUNK, _REGION_TABLE_ENTRIES // region_plan.tessellation.triangles.shape[0])
        self.params_table = brdf.SurfaceParams.from_materials(
            scene.materials, np.arange(len(scene.materials)))
        self.material_inputs = MaterialInputs(scene.materials.graphs, scene.textures)
        self.has_emission = bool(np.any(scene.materials.emission > 0))
        cutouts = Cutouts(scene)
        self.cutouts = cutouts if cutouts.any else None
        # a roughness texture may reach 0 (a mirror) wherever it likes
        self.has_delta = bool(np.any(brdf.has_delta_lobe(self.params_table))) or any(
            "roughness" in g for g in scene.materials.graphs)
        # the shadow catchers alone: what the light they receive would be without the rest
        catchers = (None if scene.ray_flags is None
                    else np.flatnonzero(scene.ray_flags & RAY_CATCHER))
        self.catcher_tracer = (Tracer(scene.positions[catchers], scene.extent())
                               if catchers is not None and catchers.size else None)
        m = np.asarray(scene.camera.matrix_world, np.float64)
        self._camera_origin = m[:3, 3]
        self._camera_forward = -m[:3, 2] / np.linalg.norm(m[:3, 2])   # for the Depth pass

    def shade(self, pixel_ids: np.ndarray, sample_idx: np.ndarray, seed: Optional[int] = None,
              passes=(), controlled: Optional[np.ndarray] = None):
        """Radiance, albedo, normal and alpha (1: a surface, or the world unless the film
        is transparent; 0: a holdout) of one camera sample per entry, the camera and
        shadow ray counts, and {name: (m, width)} of the render passes asked for
        (core/render_passes.py). `seed`: the settings' unless given. `controlled` (m,)
        bool: the samples whose Lambert points may take the irradiance control variate
        (None: none)."""
        sc, cam = self.scene, self.scene.camera
        m = pixel_ids.shape[0]
        numbers = SampleNumbers(self.settings.sample_pattern,
                                self.settings.seed if seed is None else seed, pixel_ids,
                                sample_idx)
        jitter = numbers.draw(None, rng.Dimensions.PIXEL, 2)
        origins, dirs = generate_rays(cam, (pixel_ids % cam.width).astype(np.float64),
                                      (pixel_ids // cam.width).astype(np.float64), jitter)
        if self.cutouts is None:
            hits = self.tracer.intersect(origins, dirs, clip_lengths(cam, dirs))
        else:       # through the cut-out parts of alpha surfaces
            hits, origins = self.cutouts.intersect(self.tracer, origins, dirs,
                                                   clip_lengths(cam, dirs))
        value = np.zeros((m, 3))
        albedo = np.zeros((m, 3))
        normal = np.zeros((m, 3))
        extra = {name: np.zeros((m, PASSES[name].width)) for name in passes}
        if "Depth" in extra:
            extra["Depth"][:] = BACKGROUND_DEPTH
        miss = ~hits.hit
        if not self.settings.transparent_background:
            value[miss] = self.sky.camera_radiance(dirs[miss])
        if "Environment" in extra or "catcher light" in extra:
            # written with a transparent film too, as Cycles does
            world = (self.sky.camera_radiance(dirs[miss])
                     if self.settings.transparent_background else value[miss])
            for name in ("Environment", "catcher light", "catcher free light"):
                if name in extra:
                    extra[name][miss] = world
        holdout = np.zeros(m, bool)
        catcher = np.zeros(m, bool)
        if sc.ray_flags is not None:    # a holdout is a hole in the frame: no colour, alpha 0
            flags = sc.ray_flags[hits.prim[hits.hit]]
            holdout[hits.hit] = (flags & RAY_HOLDOUT) != 0
            # and so is a shadow catcher, whose shadows are the Shadow Catcher pass
            catcher[hits.hit] = (flags & RAY_CATCHER) != 0
        # the sample's alpha: with a transparent film the world is a hole too
        opaque = hits.hit if self.settings.transparent_background else np.ones(m, bool)
        coverage = (opaque & ~holdout & ~catcher).astype(np.float64)
        shadow_rays = 0
        h = np.nonzero(hits.hit)[0]
        if h.size:
            tri = hits.prim[h]
            surface = surface_at(sc.positions, hits, h, dirs[h], origins[h])
            position, ng = surface.position, surface.ng
            ns = weighted_corners(surface.bary, sc.normals[tri].astype(np.float64))
            length = norm3(ns)[:, None]
            # corner normals that cancel leave no shading normal: use the geometric one;
            # a back face is shaded as its front, both normals turned toward the ray
            ns = np.where(length > 1e-12, ns / np.maximum(length, 1e-300) * surface.flip, ng)
            wo = -dirs[h]
            params = self.params_table.take(sc.material_ids[tri])
            smooth = ns
            if self.material_inputs.any:        # textures and the nodes after them
                ns = self.material_inputs.apply(params, sc.material_ids[tri], tri, surface.bary,
                                                sc, ns, ng, wo)
            params = params.expand()
            total = np.zeros((h.size, 3))
            # the diffuse lobe's share of total, for the Diffuse and Glossy Direct passes
            diffuse = (np.zeros((h.size, 3)) if {"Diffuse Direct", "Glossy Direct"} & set(extra)
                       else None)
            # on shadow catchers, the light that would arrive without the other objects
            free = (np.zeros((h.size, 3)) if "catcher light" in extra and catcher[h].any()
                    else None)
            catchers = self.catcher_tracer
            counts = self.strategy.counts()
            k = max(counts)
            share = self._chunk is not None and self.settings.use_pixel_region_tables
            step = max(1, _DIRECTIONS_PER_CHUNK // k)
            for part in self._chunks(pixel_ids[h], min(step, self._chunk or step), share):
                points = ShadingPoints(position[part], ng[part], ns[part], wo[part],
                                       params.take(part), h[part],
                                       unbent=None if ns is smooth else smooth[part])
                if share:
                    points.table_of = _first_of_each_pixel(pixel_ids[h[part]])
                eligible, control, known = self._controlled(
                    points, None if controlled is None else controlled[h[part]])
                lost = None if eligible is None else np.zeros((len(points), 3))
                # each technique's own block of dimensions, only as many as it reads
                u_dir = numbers.draw_blocks(
                    h[part], rng.Dimensions.STRATEGY, DIMS_PER_TECHNIQUE,
                    [technique_dims(t) for t in self.strategy.techniques], counts)
                # compiled: the rays of the lit samples and their sum, added into total's
                # rows (a view); else NumPy, and the cut-outs' rays
                fused = jit.enabled and self.cutouts is None
                for tech, (wi, contrib) in zip(self.strategy.techniques,
                                               estimate(self.strategy, points, self.sky, u_dir)):
                    lambert = None if diffuse is None else _diffuse_part(points, wi, contrib)
                    if fused:
                        also = ([] if lambert is None else [(diffuse[part], lambert, None)]) + (
                            [] if free is None else [(free[part], contrib, catchers)])
                        shadow_rays += self._add_visible_compiled(
                            total[part], position[part], ng[part], wi, contrib, also, control,
                            lost)
                        continue
                    kind = RAY_PATH if getattr(tech, "continues_path", False) else RAY_SHADOW
                    origin = np.repeat(position[part], wi.shape[1], axis=0)
                    normal_g = np.repeat(ng[part], wi.shape[1], axis=0)
                    seen = self._visible(origin, normal_g, wi.reshape(-1, 3),
                                         contrib.reshape(-1, 3), kind)
                    total[part] += _light(seen, contrib, control)
                    if lost is not None:
                        lost += (contrib - seen.reshape(contrib.shape)).mean(axis=1)
                    if lambert is not None:
                        diffuse[part] += _light(_where_seen(seen, lambert), lambert, control)
                    if free is not None:
                        free[part] += _light(self._visible(origin, normal_g, wi.reshape(-1, 3),
                                                           contrib.reshape(-1, 3), kind, catchers),
                                             contrib, control)
                    shadow_rays += int(np.count_nonzero(any3(contrib)))
                if eligible is not None:
                    # what the control variate knows, and what the light samples found
                    # blocked of it: the share that decides where it is used
                    # (a sample may then come out below 0, more found blocked than there
                    # is: the film's image is clamped, not the sample, which would bias
                    # every pixel whose samples spread across 0)
                    rows = np.arange(part.start, part.stop)[control]
                    for sums in (total, diffuse, free):
                        if sums is not None:
                            sums[rows] += known[control]
                    if "sky known" in extra:
                        at = h[part][eligible]
                        extra["sky known"][at, 0] = luminance(known[eligible])
                        extra["sky blocked"][at, 0] = luminance(lost[eligible])
                for sun in self.sky.delta_suns:
                    # no direction sampler hits a delta light: its term, exactly, once
                    wi = np.broadcast_to(sun.direction, (len(points), 1, 3))
                    contrib = points.eval_pdf(wi)[0][:, 0] * sun.strength
                    seen = self._visible(position[part], ng[part], wi[:, 0], contrib)
                    total[part] += seen
                    if diffuse is not None:
                        diffuse[part] += _where_seen(seen, brdf.diffuse_value_prepared(
                            points.bsdf, wi)[:, 0] * sun.strength)
                    if free is not None:
                        free[part] += self._visible(position[part], ng[part], wi[:, 0], contrib,
                                                    RAY_SHADOW, catchers)
                    shadow_rays += int(np.count_nonzero(any3(contrib)))
                albedo[h[part]] = brdf.albedo_prepared(points.bsdf)[:, 0]
                if "Diffuse Color" in extra or "Glossy Color" in extra:
                    colors = brdf.lobe_colors_prepared(points.bsdf)
                    for name, color in zip(("Diffuse Color", "Glossy Color"), colors):
                        if name in extra:
                            extra[name][h[part]] = np.broadcast_to(
                                color, (len(points), 1, 3))[:, 0]
            if self.has_delta:
                wi, throughput, mask = brdf.delta_lobe(params, ns[:, None], wo[:, None])
                wi, throughput, mask = wi[:, 0], throughput[:, 0], mask[:, 0]
                contrib = np.where(mask[:, None], throughput * self.sky.radiance(wi), 0.0)
                total += self._visible(position, ng, wi, contrib, RAY_PATH)
                if free is not None:
                    free += self._visible(position, ng, wi, contrib, RAY_PATH, catchers)
                shadow_rays += int(np.count_nonzero(any3(contrib)))
            if "Diffuse Direct" in extra:
                extra["Diffuse Direct"][h] = diffuse
            if "Glossy Direct" in extra:         # what the diffuse lobe did not reflect
                extra["Glossy Direct"][h] = total - diffuse
            if free is not None:
                on = catcher[h]
                extra["catcher light"][h[on]] = total[on]
                extra["catcher free light"][h[on]] = free[on]
            # emission is seen along camera rays (from either side, as Cycles' Emission)
            if self.has_emission:
                emitted = sc.materials.emission[sc.material_ids[tri]]
                total += emitted
                if "Emission" in extra:
                    extra["Emission"][h] = emitted
            value[h] = total
            normal[h] = ns
            self._data_passes(extra, h, tri, position, surface.bary)
        value[holdout | catcher] = 0.0
        # non-finite values never reach the image (a guard; each stage already avoids them)
        value = np.where(np.isfinite(value), value, 0.0)
        for name, v in extra.items():
            if PASSES[name].kind == "COLOR" and not PASSES[name].internal:
                v[holdout | catcher] = 0.0
            np.nan_to_num(v, copy=False, nan=0.0, posinf=0.0, neginf=0.0)
        return value, albedo, normal, coverage, m, shadow_rays, extra

    def _data_passes(self, extra: dict, h, tri, position, bary) -> None:
        """Depth, Position, UV and the index passes of the hits h (triangles tri)."""
        sc = self.scene
        if "UV" in extra:
            extra["UV"][h, 2] = 1.0
            if sc.uvs is not None:
                extra["UV"][h, :2] = weighted_corners(bary, sc.uvs[tri].astype(np.float64))
        if "Depth" in extra:
            extra["Depth"][h, 0] = (position - self._camera_origin) @ self._camera_forward
        if "Position" in extra:
            extra["Position"][h] = position
        if "Object Index" in extra and sc.object_pass_index is not None and sc.object_ids is not None:
            extra["Object Index"][h, 0] = sc.object_pass_index[sc.object_ids[tri]]
        if "Material Index" in extra:
            extra["Material Index"][h, 0] = sc.materials.pass_index[sc.material_ids[tri]]

    @staticmethod
    def _chunks(pixel_of: np.ndarray, step: int, aligned: bool) -> list[slice]:
        """Slices of the hit points shaded together, of about `step` points; `aligned` moves
        each cut to the next change of pixel, so a pixel's samples share a chunk whatever
        the tile (pixel-major order)."""
        n = pixel_of.size
        cuts = list(range(step, n, step))
        if aligned and cuts:
            starts = np.flatnonzero(np.r_[True, pixel_of[1:] != pixel_of[:-1]])
            at = np.searchsorted(starts, cuts)
            cuts = sorted({int(starts[i]) if i < starts.size else n for i in at} - {0, n})
        bounds = [0] + cuts + [n]
        return [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]

    def _controlled(self, points, allowed):
        """(eligible, control, known), or Nones: the points the irradiance control
        variate can serve (n,) bool (Lambert alone and unbent: a normal map's bump
        shadowing is not in E), those of them it serves (also `allowed`, (n,) bool or
        None: none), and their unshadowed light E(n) ρ / π (n, 3), 0 elsewhere."""
        if self.irradiance is None:
            return None, None, None
        lo = points.bsdf
        eligible = lo.diffuse_on[:, 0] & ~lo.spec_on[:, 0]
        if lo.unbent is not None or not eligible.any():
            return None, None, None
        known = np.zeros((len(points), 3))
        known[eligible] = (lo.diffuse[eligible, 0] * self.irradiance(lo.n[eligible, 0])
                           * (1.0 / np.pi))
        control = eligible & (False if allowed is None else allowed)
        return eligible, control, known

    def _add_visible_compiled(self, total, position, ng, wi, contrib, also=(),
                              control=None, lost=None) -> int:
        """total (n, 3) += the mean over the K light samples of contrib (n, K, 3) where the
        shadow ray along wi (n, K, 3) escapes, by light_samples_compiled's kernels (no
        cut-outs); returns the rays traced. `also`: (total2, part (n, K, 3), tracer) each,
        a part of contrib added into total2 where the same shadow rays escape `tracer`'s
        geometry (None: the scene's). `control` (n,) bool: on those points the blocked
        contributions are taken away instead (_light); `lost` (n, 3) += the blocked ones'
        mean."""
        n, K = wi.shape[:2]
        origins, dirs = np.empty((n * K, 3), np.float32), np.empty((n * K, 3), np.float32)
        index = np.empty(n * K, np.int64)
        contrib = np.require(contrib, np.float64, ("C", "W"))
        position = np.require(position, np.float64, ("C", "W"))
        m = light_samples_compiled.shadow_rays_kernel(
            position, np.require(ng, np.float64, ("C", "W")),
            np.require(self.tracer.offset_at(position), np.float64, ("C", "W")),
            np.require(wi, np.float64, ("C", "W")), contrib, origins, dirs, index)
        blocked = self.tracer.occluded(origins[:m], dirs[:m])
        control = np.zeros(n, np.bool_) if control is None else control
        light_samples_compiled.add_light_kernel(total, contrib, index[:m], blocked, control,
                                                np.zeros((n, 3)) if lost is None else lost)
        for total2, part, tracer in also:
            light_samples_compiled.add_light_kernel(
                total2, np.require(part, np.float64, ("C", "W")), index[:m],
                blocked if tracer is None else tracer.occluded(origins[:m], dirs[:m]), control,
                np.zeros((n, 3)))
        return int(m)

    def _visible(self, position, ng, wi, contrib, kind=RAY_SHADOW, tracer=None):
        """contrib where the shadow ray along wi escapes to the world, else 0; `tracer`:
        escapes that geometry only (opaque: its prims are not the scene's)."""
        lit = any3(contrib)
        active = np.flatnonzero(lit)
        if active.size == 0:
            return np.zeros_like(contrib)
        if active.size < lit.size:      # take(): several times faster than x[active]
            position, ng, wi = (a.take(active, axis=0) for a in (position, ng, wi))
        side = np.where(dot3(ng, wi) >= 0, 1.0, -1.0)[:, None]
        origin = self.tracer.spawn_origins(position, ng * side)
        if tracer is not None:
            lit[active] = ~tracer.occluded(origin, wi)
        else:
            lit[active] = ~(self.tracer.occluded(origin, wi) if self.cutouts is None
                            else self.cutouts.occluded(self.tracer, origin, wi, kind))
        return np.where(lit[:, None], contrib, 0.0)
