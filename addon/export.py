"""Blender depsgraph -> tessera.core.scene.Scene.

`export_scene(depsgraph)` turns an evaluated depsgraph (the render depsgraph a
RenderEngine receives, or a viewport one) into the plain arrays core/ consumes:
world-space triangles with corner normals, a material table, the camera and the world.
Whatever Tessera cannot render is approximated and reported once in `scene.warnings`
(and through `warnings.warn`); what cannot be approximated raises SceneError.
"""
from __future__ import annotations

import os
import warnings

import bpy
import mathutils
import numpy as np

from ..core.scene import (DIFFUSE, GLOSSY, PRINCIPLED, RAY_CAMERA, RAY_CATCHER, RAY_DEFAULT,
                          RAY_HOLDOUT, RAY_SHADOW, Camera, Materials, Scene, SceneError,
                          World, default_material)
from ..core.color import LUMINANCE, srgb_to_linear
from ..core.frames import det_and_inverse3
from ..core.sun import Sun
from ..core import shader_graph
from ..core.ior import ior_with_specular_level
from ..core.procedural import (BrickTexture, CheckerTexture, GradientTexture, MagicTexture,
                               NoiseTexture, VoronoiTexture, WaveTexture, WhiteNoiseTexture)
from . import image_files, world_bake
from .blender_output import blender_stdout_silenced
from .node_links import follow, surface_node
from ..core.texture import INTERPOLATIONS, ImageTexture, TiledTexture

__all__ = ["export_scene", "export_file", "open_file", "export_open_file", "export_world",
           "ExportWarning"]

# Object types Blender can turn into a mesh with to_mesh().
MESHABLE = {"MESH", "CURVE", "SURFACE", "FONT", "META"}
# Geometry Tessera ignores (reported once per type).
UNSUPPORTED_GEOMETRY = {"CURVES": "hair curves", "POINTCLOUD": "point clouds",
                        "VOLUME": "volumes", "GREASEPENCIL": "grease pencil"}


class ExportWarning(RuntimeWarning):
    """Something in the Blender scene that Tessera approximates or ignores."""


class _Log:
    """Collects warnings, each message once, and emits each through `warnings.warn`."""

    def __init__(self):
        self.messages: list[str] = []
        self._seen: set[str] = set()

    def __call__(self, msg: str) -> None:
        if msg not in self._seen:
            self._seen.add(msg)
            self.messages.append(msg)
            warnings.warn(msg, ExportWarning, stacklevel=3)


# --------------------------------------------------------------------------- public API

def export_scene(depsgraph, disk=None) -> Scene:
    """Export the evaluated depsgraph's scene. Raises SceneError on unrenderable input.
    `disk`: the render's precompute cache (core/precompute_cache.py), which keeps a baked
    World and movies' frames (the default cache without one)."""
    log = _Log()
    scene_eval = depsgraph.scene_eval
    camera = _export_camera(depsgraph, scene_eval, log)
    world = _export_world(scene_eval, log, disk)
    materials = _MaterialTable(log, scene_eval.frame_current, disk)
    (positions, normals, material_ids, object_ids, names, uvs, tangents, flags,
     pass_indices, frames) = _export_geometry(depsgraph, materials, log)
    flags = _concat(flags, (0,), np.uint8)
    if not positions:
        log(f"scene {scene_eval.name!r} has no visible mesh geometry")
    suns = _export_lights(depsgraph, log)
    scene = Scene(
        positions=_concat(positions, (0, 3, 3), np.float32),
        normals=_concat(normals, (0, 3, 3), np.float32),
        material_ids=_concat(material_ids, (0,), np.int32),
        object_ids=_concat(object_ids, (0,), np.int32),
        materials=Materials.from_list(materials.rows),
        camera=camera, world=world, object_names=names, warnings=log.messages, suns=suns,
        object_pass_index=np.array(pass_indices, np.int32) if any(pass_indices) else None,
        # UVs only matter to textured materials and the UV pass: 24 bytes a triangle
        uvs=(_concat([u[""] for u in uvs], (0, 3, 2), np.float32)
             if materials.textures or getattr(depsgraph.view_layer, "use_pass_uv", False)
             else None),
        uv_sets=_named_uv_sets(uvs) if materials.textures else {},
        # object frames only for textures on Object or Generated coordinates, and
        # object-space normal maps
        **(dict(zip(("object_to_local", "object_texspace"), _object_frames(frames)))
           if any(t.coordinates != "UV" for t in materials.textures)
           or any(_object_space_normals(r.get("graphs", {}).get("normal"))
                  for r in materials.rows) else {}),
        **(_tangent_sets(tangents)
           if any(g.get("normal") for g in (r.get("graphs", {}) for r in materials.rows))
           else {}),
        textures=materials.textures,
        # every object seen by the camera, casting shadows, no holdout: nothing to store
        ray_flags=None if (flags == RAY_DEFAULT).all() else flags)
    return scene.validate()


def export_file(path: str, for_render: bool = True, disk=None) -> Scene:
    """Open a .blend (replacing the current file) and export its active scene."""
    open_file(path, for_render)
    return export_open_file(disk)


def export_open_file(disk=None) -> Scene:
    """Export the active scene of the file open now (after `open_file`)."""
    return export_scene(bpy.context.evaluated_depsgraph_get(), disk)


def open_file(path: str, for_render: bool = True):
    """Open a .blend (replacing the current file); returns its active bpy Scene.

    Outside a render only a viewport depsgraph is available, so with `for_render` the
    freshly loaded data is switched to its render settings first (visibility, modifier
    toggles, subdivision levels, curve/metaball resolution) to match what Cycles renders.
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise SceneError(f"no such .blend file: {path}")
    try:
        with blender_stdout_silenced():
            bpy.ops.wm.open_mainfile(filepath=path)
    except RuntimeError as e:     # not a .blend, truncated, or from a newer Blender
        reason = str(e).strip().splitlines()[-1] if str(e).strip() else "unreadable"
        raise SceneError(f"cannot open {path}: {reason}") from None
    if for_render:
        _use_render_settings(bpy.context.scene, bpy.context.view_layer)
    return bpy.context.scene


def _use_render_settings(scene, view_layer) -> None:
    """Make the viewport depsgraph evaluate like a render one (loops per datablock)."""
    for ob in bpy.data.objects:  # all of them: instanced collections need not be in the scene
        ob.hide_viewport = ob.hide_render
        if not ob.hide_render and ob.name in view_layer.objects:
            ob.hide_set(False, view_layer=view_layer)  # the eye icon only affects viewports
        for md in ob.modifiers:
            md.show_viewport = md.show_render
            if md.type in ("SUBSURF", "MULTIRES"):
                md.levels = md.render_levels
        for ps in getattr(ob, "particle_systems", ()):
            ps.settings.display_percentage = 100
            ps.settings.child_percent = ps.settings.rendered_child_count
    for coll in bpy.data.collections:
        coll.hide_viewport = coll.hide_render

    def unhide(layer_collection):
        layer_collection.hide_viewport = False
        for child in layer_collection.children:
            unhide(child)
    unhide(view_layer.layer_collection)
    for curve in bpy.data.curves:
        if curve.render_resolution_u:
            curve.resolution_u = curve.render_resolution_u
        if curve.render_resolution_v:
            curve.resolution_v = curve.render_resolution_v
    for mball in bpy.data.metaballs:
        mball.resolution = mball.render_resolution
    r = scene.render
    r.simplify_subdivision = r.simplify_subdivision_render
    r.simplify_child_particles = r.simplify_child_particles_render


# --------------------------------------------------------------------------- geometry

def _export_geometry(depsgraph, materials: "_MaterialTable", log):
    # Instances are grouped by the geometry they share and transformed in one batch each.
    groups: dict = {}  # geometry key -> _Group
    slots: dict = {}  # (object, data) pointers -> (materials per slot, ray flags)
    # Blender hands the evaluated mesh of a curve, text, surface or metaball over as a
    # MESH instance whose original is that object (this is what Cycles renders); the
    # object's own to_mesh() is only a fallback for when no such instance shows up.
    meshed: set = set()
    viewport = depsgraph.mode == "VIEWPORT"
    pass_indices: dict = {}         # object label -> its Pass Index (the IndexOB pass)

    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type in UNSUPPORTED_GEOMETRY:
            log(f"{UNSUPPORTED_GEOMETRY[obj.type]} are not supported "
                f"(object {obj.name!r}): skipped")
            continue
        if obj.type not in MESHABLE:
            continue
        parent = inst.parent if inst.is_instance else None
        if parent is not None:
            if viewport and _hidden_for_render(inst, parent):
                continue
            # A curve's own mesh is "instanced" by the curve itself: keep its plain name.
            label = obj.name if parent.original == obj.original else f"{parent.name}/{obj.name}"
        else:
            if not inst.show_self or (viewport and obj.original.hide_render):
                continue
            label = obj.name
        _report_visibility(obj, label, log)
        # Evaluated objects are only valid during the iteration: copy everything now.
        data_ptr = obj.data.as_pointer() if obj.data is not None else 0
        slot_key = (obj.as_pointer(), data_ptr)
        if slot_key not in slots:
            _report_modifiers(obj.original, label, log)
            flags = ((RAY_CAMERA if obj.visible_camera else 0)
                     | (RAY_SHADOW if obj.visible_shadow else 0)
                     | (RAY_HOLDOUT if obj.is_holdout else 0)
                     | (RAY_CATCHER if getattr(obj, "is_shadow_catcher", False) else 0))
            slots[slot_key] = ([s.material.original if s.material else None
                                for s in obj.material_slots], flags)
        key = _geometry_key(obj)
        group = groups.get(key)
        if group is None:
            group = groups[key] = _Group(_local_geometry(obj, log), obj.original.as_pointer(),
                                         fallback=obj.type != "MESH",
                                         texspace=_texspace(obj))
        if obj.type == "MESH" and obj.original.type != "MESH":
            meshed.add(obj.original.as_pointer())
        group.matrices.append(np.array(inst.matrix_world, np.float64))
        group.slots.append(slot_key)
        group.labels.append(label)
        pass_indices[label] = int(obj.pass_index)

    positions, normals, material_ids, object_ids, names, uvs, tangents, ray_flags = (
        [], [], [], [], [], [], [], [])
    frames = []         # per object id: (object-to-world matrix, texture space), see Scene
    for group in groups.values():
        if group.fallback and group.source in meshed:
            continue
        for pos, nrm, ids, instances, uv, tan, flags in group.transformed(slots, materials, log):
            labels = [label for label, _ in instances]
            frames.extend((matrix, group.texspace) for _, matrix in instances)
            positions.append(pos)
            ray_flags.append(flags)
            normals.append(nrm)
            uvs.append(uv)
            tangents.append((tan, pos.shape[0]))
            material_ids.append(ids)
            # a chunk holds its instances one after another, the same triangle count each
            object_ids.append(np.repeat(np.arange(len(names), len(names) + len(labels)),
                                        pos.shape[0] // len(labels)))
            names.extend(labels)
    return (positions, normals, material_ids, object_ids, names, uvs, tangents, ray_flags,
            [pass_indices[n] for n in names], frames)


class _Group:
    """One object-space geometry and the instances (transform, slot materials) using it."""

    CHUNK = 1 << 20  # triangles transformed at once: bounds the float64 temporaries

    def __init__(self, geometry, source: int, fallback: bool, texspace=None):
        self.geometry, self.source, self.fallback = geometry, source, fallback
        self.texspace = texspace        # (location, size) of Generated coordinates
        self.matrices, self.slots, self.labels = [], [], []

    def transformed(self, slots: dict, materials: "_MaterialTable", log):
        local_pos, local_nrm, slot_index, local_uv, local_tan = self.geometry
        t_count = local_pos.shape[0]
        if t_count == 0:
            return
        m = np.stack(self.matrices)
        det, inverse = det_and_inverse3(m[:, :3, :3])
        singular = ~np.isfinite(det) | (np.abs(det) < 1e-30)
        for i in np.flatnonzero(singular):
            log(f"object {self.labels[i]!r} has a singular transform (zero scale): skipped")
        keep = np.flatnonzero(~singular)
        # Blender clamps out-of-range material indices to the last slot; all instances of
        # one geometry have the same number of slots. Only used slots get a material row.
        slot_count = max(1, min(len(slots[k][0]) for k in self.slots))
        slot_index = np.clip(slot_index, 0, slot_count - 1)
        used = np.unique(slot_index)
        tables = {}
        for key in set(self.slots):
            mats, flags = slots[key]
            table = np.zeros(slot_count, np.int32)
            for i in used:
                table[i] = materials.id_of(mats[i] if i < len(mats) else None,
                                           bool(flags & RAY_HOLDOUT))
            tables[key] = table
        step = max(1, self.CHUNK // t_count)
        for start in range(0, len(keep), step):
            sel = keep[start:start + step]
            m3, t = m[sel, :3, :3], m[sel, :3, 3]
            pos = np.einsum("nij,tcj->ntci", m3, local_pos) + t[:, None, None, :]
            # Normals transform by the inverse transpose: n' = M^-T n (n @ M^-1 as rows).
            nrm = np.einsum("tcj,nji->ntci", local_nrm, inverse[sel])
            nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-30)
            mirror = det[sel] < 0
            if mirror.any():
                # A mirroring transform reverses the winding; swap two corners to keep the
                # geometric normal on the side of the shading normals.
                pos[mirror] = pos[mirror][:, :, [0, 2, 1]]
                nrm[mirror] = nrm[mirror][:, :, [0, 2, 1]]
            ids = np.stack([tables[self.slots[i]] for i in sel])[:, slot_index]
            uv = {}
            for key, corner_uv in local_uv.items():
                uv[key] = np.broadcast_to(corner_uv, (len(sel),) + corner_uv.shape)
                if mirror.any():
                    uv[key] = uv[key].copy()
                    uv[key][mirror] = uv[key][mirror][:, :, [0, 2, 1]]
            tan = {}
            for key, corner_tan in (local_tan or {}).items():
                # tangents are directions (M t); a mirror flips the bitangent's handedness
                t = tan[key] = np.empty((len(sel),) + corner_tan.shape)
                # unit length, as in object space where Cycles applies the map (exact for
                # rotations and uniform scales)
                t_world = np.einsum("nij,tcj->ntci", m3, corner_tan[..., :3])
                t[..., :3] = t_world / np.maximum(
                    np.linalg.norm(t_world, axis=-1, keepdims=True), 1e-30)
                t[..., 3] = corner_tan[None, ..., 3] * np.where(mirror, -1.0, 1.0)[:, None, None]
                if mirror.any():
                    t[mirror] = t[mirror][:, :, [0, 2, 1]]
            yield (pos.reshape(-1, 3, 3).astype(np.float32),
                   nrm.reshape(-1, 3, 3).astype(np.float32),
                   ids.reshape(-1).astype(np.int32),
                   [(self.labels[i], m[i]) for i in sel],
                   {k: v.reshape(-1, 3, 2).astype(np.float32) for k, v in uv.items()},
                   {k: v.reshape(-1, 3, 4).astype(np.float32) for k, v in tan.items()},
                   np.repeat(np.array([slots[self.slots[i]][1] for i in sel], np.uint8),
                             t_count))


def _hidden_for_render(inst, parent) -> bool:
    """In a viewport depsgraph, instances a render depsgraph would not have.

    An instancer hidden for render makes no instances; objects hidden for render inside
    an instanced collection are not instanced (geometry-nodes and particle instances of
    hidden objects do render, so only collection instances check the object itself)."""
    if parent.original.hide_render:
        return True
    return parent.original.instance_type == "COLLECTION" and inst.object.original.hide_render


def _report_visibility(obj, label: str, log) -> None:
    linking = getattr(obj, "light_linking", None)
    if linking is not None and (linking.receiver_collection or linking.blocker_collection):
        log(f"object {label!r}: light linking is ignored (every light reaches every surface)")
    # camera and shadow visibility are honoured (Scene.ray_flags); these are not
    off = [name for name in ("diffuse", "glossy")
           if not getattr(obj, "visible_" + name, True)]
    if off:
        log(f"object {label!r}: ray visibility ({', '.join(off)} off) is ignored")


def _report_modifiers(obj, label: str, log) -> None:
    """Warn about modifiers whose render Tessera cannot reproduce: particles drawn as
    strands (hair), and adaptive subdivision, which Cycles dices to the pixel size."""
    for md in obj.modifiers:
        if not md.show_render:
            continue
        if md.type == "PARTICLE_SYSTEM" and md.particle_system.settings.render_type == "PATH":
            log(f"object {label!r}: particle system {md.particle_system.name!r} renders as "
                "strands (hair curves), which Tessera does not render: skipped")
        elif md.type == "SUBSURF" and getattr(md, "use_adaptive_subdivision", False):
            log(f"object {label!r}: modifier {md.name!r} adaptive subdivision is rendered "
                f"at its render levels ({md.render_levels}), not diced to the pixel size")


def _geometry_key(obj):
    # An evaluated MESH object's data is its evaluated mesh (modifiers applied), shared by
    # every instance of it; other types are converted with to_mesh(), per object.
    if obj.type == "MESH":
        return "mesh", obj.data.as_pointer()
    return "obj", obj.as_pointer(), obj.data.as_pointer() if obj.data is not None else 0


def _local_geometry(obj, log):
    """(T,3,3) float64 positions and normals in object space, (T,) slot indices."""
    if obj.type == "MESH":
        return _mesh_arrays(obj.data, _tangent_maps(obj), obj.name, log, _named_uv_maps(obj))
    mesh = obj.to_mesh()
    try:
        return (_mesh_arrays(mesh, _tangent_maps(obj), obj.name, log, _named_uv_maps(obj))
                if mesh is not None else _empty_geometry())
    finally:
        obj.to_mesh_clear()


def _empty_geometry():
    return (np.zeros((0, 3, 3)), np.zeros((0, 3, 3)), np.zeros(0, np.int32),
            {"": np.zeros((0, 3, 2))}, None)


def _tangent_maps(obj) -> set:
    """The UV maps whose tangents the object's materials' tangent-space Normal Map nodes
    read ("": the render UV map); MikkTSpace is computed for those only."""
    names = set()
    for slot in obj.material_slots:
        tree = slot.material.node_tree if slot.material is not None else None
        if tree is not None:
            names |= {n.uv_map for n in tree.nodes
                      if n.type == "NORMAL_MAP" and n.space == "TANGENT"}
    return names


def _named_uv_maps(obj) -> set:
    """The UV maps the object's materials name in UV Map nodes (read beside the render one)."""
    names = set()
    for slot in obj.material_slots:
        tree = slot.material.node_tree if slot.material is not None else None
        if tree is not None:
            names |= {n.uv_map for n in tree.nodes if n.type == "UVMAP" and n.uv_map}
    return names


def _mesh_arrays(mesh, tangent_maps=(), name: str = "", log=None, uv_maps=()):
    """(T,3,3) object-space positions and normals, (T,) slot indices, {"": the render UV
    map, name: each of `uv_maps`} (T,3,2) per corner, and {"" or a name of `tangent_maps`:
    (T,3,4) that UV map's tangents} (None: no tangents)."""
    tris = mesh.loop_triangles
    n = len(tris)
    if n == 0:
        return _empty_geometry()
    verts = np.empty(3 * n, np.int32)
    tris.foreach_get("vertices", verts)
    loops = np.empty(3 * n, np.int32)
    tris.foreach_get("loops", loops)
    slots = np.empty(n, np.int32)
    tris.foreach_get("material_index", slots)
    co = np.empty(3 * len(mesh.vertices), np.float32)
    mesh.vertices.foreach_get("co", co)
    # corner_normals (4.1+) already encodes flat/smooth shading, sharp edges and custom normals.
    cn = np.empty(3 * len(mesh.loops), np.float32)
    mesh.corner_normals.foreach_get("vector", cn)
    pos = co.reshape(-1, 3)[verts].reshape(n, 3, 3).astype(np.float64)
    nrm = cn.reshape(-1, 3)[loops].reshape(n, 3, 3).astype(np.float64)
    # the UV map Cycles renders with (no map: UV (0, 0), as Cycles reads a missing one)
    layer = next((uv for uv in mesh.uv_layers if uv.active_render), None)

    def corners(uv_layer):
        if uv_layer is None or len(uv_layer.uv) != len(mesh.loops):
            return np.zeros((n, 3, 2), np.float32)
        flat = np.empty(2 * len(mesh.loops), np.float32)
        uv_layer.uv.foreach_get("vector", flat)
        return flat.reshape(-1, 2)[loops].reshape(n, 3, 2)
    uv = {"": corners(layer), **{m: corners(mesh.uv_layers.get(m)) for m in uv_maps}}
    tan = {}
    for key in sorted(tangent_maps):
        # MikkTSpace tangents of the UV map, per corner, with the bitangent's sign
        uv_layer = layer if key == "" else mesh.uv_layers.get(key)
        if uv_layer is None:        # no such map: the Normal Map leaves the normal as is
            continue
        try:
            mesh.calc_tangents(uvmap=uv_layer.name)
        except RuntimeError as exc:         # n-gons: Blender computes tangents for tris/quads
            log(f"object {name!r}: no tangents for its normal map ({str(exc).strip()}): "
                "the normal map is ignored")
            break
        t = np.empty(3 * len(mesh.loops), np.float32)
        mesh.loops.foreach_get("tangent", t)
        sign = np.empty(len(mesh.loops), np.float32)
        mesh.loops.foreach_get("bitangent_sign", sign)
        corner = np.concatenate([t.reshape(-1, 3), sign[:, None]], axis=1)[loops]
        tan[key] = corner.reshape(n, 3, 4)
    return pos, nrm, slots, uv, tan or None


def _object_space_normals(graph) -> bool:
    """A material's normal graph holds an object-space Normal Map."""
    return graph is not None and shader_graph.contains(graph, lambda g: isinstance(
        g, shader_graph.NormalMap) and g.space.endswith("OBJECT"))


def _texspace(obj):
    """(location, size) of the object's texture space (Generated coordinates map it to
    [0, 1]^3; auto texture space: its bounding box)."""
    data = obj.data
    loc = getattr(data, "texspace_location", None)
    size = getattr(data, "texspace_size", None)
    if loc is None or size is None:
        return np.zeros(3), np.ones(3)
    return np.array(loc, np.float64), np.array(size, np.float64)


def _object_frames(frames: list) -> tuple[np.ndarray, np.ndarray]:
    """Per object id: (objects, 3, 4) its world-to-object transform, and (objects, 2, 3)
    its texture space's location and size."""
    to_local = np.array([np.linalg.inv(matrix)[:3] for matrix, _ in frames], np.float64)
    texspace = np.array([np.stack(t) for _, t in frames], np.float64)
    return to_local.reshape(-1, 3, 4), texspace.reshape(-1, 2, 3)


def _named_uv_sets(chunks: list) -> dict:
    """{name: (T,3,2)} of the UV maps UV Map nodes name, over every chunk of triangles
    (UV (0, 0) where a mesh has no map of that name, as Cycles reads a missing one)."""
    names = sorted({k for c in chunks for k in c if k})
    return {name: _concat([c.get(name, np.zeros_like(c[""])) for c in chunks], (0, 3, 2),
                          np.float32) for name in names}


def _tangent_sets(chunks: list) -> dict:
    """Scene's tangents (the render UV map's) and tangent_sets (the named maps') over
    every chunk ({UV map: (T,3,4)}, its triangle count) of triangles; zero where a chunk
    has none (no Normal Map of its materials reads them)."""
    def over_chunks(name):
        return _concat([c.get(name, np.zeros((c_len, 3, 4), np.float32))
                        for c, c_len in chunks], (0, 3, 4), np.float32)
    names = sorted({k for c, _ in chunks for k in c if k})
    return {"tangents": over_chunks(""),
            "tangent_sets": {name: over_chunks(name) for name in names}}


def _concat(parts: list, empty_shape, dtype) -> np.ndarray:
    if not parts:
        return np.zeros(empty_shape, dtype)
    return np.concatenate(parts).astype(dtype, copy=False)


# --------------------------------------------------------------------------- lights

def _export_lights(depsgraph, log) -> list:
    """Sun lamps as core.sun.Sun; every other lamp is named in one warning (Tessera
    renders World and sun light only)."""
    suns, others = [], []
    viewport = depsgraph.mode == "VIEWPORT"
    for inst in depsgraph.object_instances:
        obj = inst.object
        if obj.type != "LIGHT":
            continue
        parent = inst.parent if inst.is_instance else None
        if viewport and (obj.original.hide_render
                         or (parent is not None and _hidden_for_render(inst, parent))):
            continue
        if parent is None and not inst.show_self:
            continue
        label = obj.name if parent is None else f"{parent.name}/{obj.name}"
        light = obj.data
        if light.type != "SUN":
            others.append(f"{label!r} ({light.type.lower()})")
            continue
        color = np.array(_rgb(light.color), np.float64)
        if light.use_temperature:
            color = color * np.array(_rgb(light.temperature_color), np.float64)
        strength = color * float(light.energy) * 2.0 ** float(light.exposure)
        m = np.array(inst.matrix_world, np.float64)
        # a sun shines along its local -Z: the direction toward it is the +Z axis
        suns.append(Sun(direction=m[:3, 2], strength=strength, angle=float(light.angle),
                        visible_to_camera=bool(obj.visible_camera),
                        normalized=bool(getattr(light, "normalize", True)), name=label))
        ignored = [name for name in ("diffuse", "glossy") if not getattr(obj, "visible_" + name)]
        if not light.use_shadow:
            ignored.append("shadow (Cast Shadow off)")
        if ignored:
            log(f"sun {label!r}: ray visibility ({', '.join(ignored)} off) is ignored")
        if light.use_nodes and not _plain_light_tree(light.node_tree):
            log(f"sun {label!r}: its node tree is ignored (colour and strength are used)")
    if others:
        shown = ", ".join(others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        log(f"lamps {shown} are not rendered: Tessera renders only World and sun light")
    return suns


def _plain_light_tree(tree) -> bool:
    """A lamp node tree that changes nothing: none, or a white Emission of strength 1
    into the output (what enabling nodes on a lamp makes)."""
    if tree is None:
        return True
    for node in tree.nodes:
        if node.type == "OUTPUT_LIGHT":
            continue
        if node.type != "EMISSION" or node.mute:
            return False
        color, strength = node.inputs["Color"], node.inputs["Strength"]
        if (follow(color) is not None or follow(strength) is not None
                or tuple(color.default_value[:3]) != (1.0, 1.0, 1.0)
                or strength.default_value != 1.0):
            return False
    return True


# --------------------------------------------------------------------------- materials

class _MaterialTable:
    """Material rows deduplicated per datablock; index 0.. into Materials."""

    def __init__(self, log, frame: int = 1, disk=None):
        self.log = log
        self.frame = frame                  # the scene's frame, for sequences and movies
        self.disk = disk                    # the precompute cache, for movies' frames
        self.rows: list[dict] = []
        self._index: dict = {}
        # core.texture.ImageTexture / TiledTexture, core.procedural's textures, shared
        self.textures: list = []
        self._texture_index: dict = {}
        self._images: dict = {}             # image -> its pixels, read once per export

    def image_data(self, image, owner: str, user=None):
        """(pixels, sRGB-encoded) of an image, or {tile: (pixels, sRGB-encoded)} of a UDIM
        one (addon/image_files.py), read once per export; `user`: the Image Texture
        node's image user (a sequence's or movie's frame settings)."""
        number = image_files.frame_number(image, user, self.frame)
        key = (image.name_full, number)
        if key not in self._images:
            self._images[key] = (image_files.udim_tiles(image, owner, self.log)
                                 if image.source == "TILED" else
                                 image_files.pixels_of(image, owner, self.log, number, self.disk))
        return self._images[key]

    def texture_id(self, key, make) -> int:
        """Index of the texture `key` (made by make() on first use)."""
        if key not in self._texture_index:
            self._texture_index[key] = len(self.textures)
            self.textures.append(make())
        return self._texture_index[key]

    def forget_textures_from(self, count: int) -> None:
        """Drop the textures made after the first `count`: those of a graph that was
        given up, which nothing reads."""
        del self.textures[count:]
        self._texture_index = {k: i for k, i in self._texture_index.items() if i < count}

    def id_of(self, mat, holdout: bool = False) -> int:
        if holdout:
            key, make = "<holdout>", lambda: dict(default_material("holdout"), base_color=(0, 0, 0))
        elif mat is None:
            key, make = None, default_material
        else:
            key, make = ("mat", mat.name_full), lambda: _material_row(mat, self.log, self)
        if key not in self._index:
            self._index[key] = len(self.rows)
            row = make()
            if mat is not None and not holdout:
                row["pass_index"] = int(mat.pass_index)      # the IndexMA pass
            self.rows.append(row)
        return self._index[key]


def _report_unused_outputs(tree, owner: str, sockets: tuple, log) -> None:
    """Warn about what feeds an output's Volume or Displacement: Tessera renders surfaces only."""
    out = tree.get_output_node("CYCLES")
    if out is None:
        return
    used = [name for name in sockets if name in out.inputs and follow(out.inputs[name]) is not None]
    if used:
        log(f"{owner}: {' and '.join(used)} output ignored (Tessera renders surfaces only)")


def _inputs(mat_name: str, node, names: list[str], log, textured=()) -> dict:
    """Default values of the named inputs; linked ones are reported (only the `textured`
    ones, fed by an image texture Tessera reads, are not)."""
    values, linked = {}, []
    for name in names:
        sock = node.inputs.get(name)
        if sock is None:
            continue
        if follow(sock) is not None and name not in textured:
            linked.append(name)
        v = sock.default_value
        values[name] = tuple(float(x) for x in v) if hasattr(v, "__len__") else float(v)
    if linked:
        log(f"material {mat_name!r}: node {node.name!r} ({node.type}) has linked "
            f"input(s) {', '.join(linked)}; Tessera reads no node graph there, using "
            "the socket default value(s)")
    return values


class _Unsupported(Exception):
    """A node Tessera cannot evaluate feeds an input: the input keeps its default value."""


# BSDF input -> the graph it feeds, per shader
_GRAPH_INPUTS = {
    "BSDF_PRINCIPLED": {"Base Color": "base_color", "Roughness": "roughness",
                        "Metallic": "metallic", "Specular IOR Level": "specular_level",
                        "Normal": "normal", "Alpha": "alpha"},
    "BSDF_DIFFUSE": {"Color": "base_color", "Normal": "normal"},
    "BSDF_GLOSSY": {"Color": "base_color", "Roughness": "roughness", "Normal": "normal"},
}


def _input_graphs(mat_name: str, node, table: "_MaterialTable", log) -> tuple[dict, dict]:
    """({graph input: node graph} of the BSDF's linked inputs that vary over the surface,
    {socket name: constant value} of those whose graph is constant). A link Tessera
    cannot evaluate is left out (then _inputs warns that its default is used)."""
    graphs, constants = {}, {}
    for sock_name, key in _GRAPH_INPUTS[node.type].items():
        sock = node.inputs.get(sock_name)
        if sock is None or follow(sock) is None:
            continue
        made = len(table.textures)
        try:
            graph = _socket_graph(mat_name, sock, table, log)
        except _Unsupported as e:
            log(f"material {mat_name!r}: {sock_name} of {node.name!r}: {e}; using the "
                "socket default value")
            table.forget_textures_from(made)
            constants[sock_name] = None
            continue
        if shader_graph.texture_indices(graph):
            graphs[key] = graph
        elif shader_graph.contains(graph, lambda g: isinstance(g, shader_graph.Coordinates)):
            log(f"material {mat_name!r}: {sock_name} of {node.name!r}: coordinates straight "
                "into a shader input are not supported; using the socket default value")
            constants[sock_name] = None
        elif key == "normal":
            # a constant height bumps nothing; a normal map of one colour: flat (0.5, 0.5,
            # 1) changes nothing, another tilts every normal alike (Tessera does not)
            flat = isinstance(graph, shader_graph.Bump) or (
                isinstance(graph.color, shader_graph.Constant)
                and np.allclose(graph.color.value, (0.5, 0.5, 1.0)))
            if not flat:
                log(f"material {mat_name!r}: a Normal Map of one colour is ignored")
            constants[sock_name] = None
        else:           # no image behind it: fold it to its value
            constants[sock_name] = tuple(float(x) for x in shader_graph.constant_value(graph))
    return graphs, constants


def _socket_graph(mat_name: str, sock, table, log):
    """The graph of what feeds an input socket (its default value when unlinked)."""
    src = follow(sock)
    if src is None:
        v = sock.default_value
        return shader_graph.Constant(tuple(float(x) for x in v[:3]) if hasattr(v, "__len__")
                                     else (float(v),))
    node, out = src
    if node.mute:
        raise _Unsupported(f"muted node {node.name!r}")

    def inp(key):
        """An input of `node` by identifier or name."""
        for s in node.inputs:
            if s.identifier == key:
                return _socket_graph(mat_name, s, table, log)
        return _socket_graph(mat_name, node.inputs[key], table, log)
    t = node.type
    if t == "TEX_IMAGE":
        if out.name not in ("Color", "Alpha"):
            raise _Unsupported(f"Image Texture {node.name!r} output {out.name!r}")
        if node.image is None:
            raise _Unsupported(f"Image Texture {node.name!r} has no image")
        vector = _vector_graph(mat_name, node, table, log)
        return shader_graph.Texture(_image_texture(mat_name, node, table, log, vector is not None),
                                    out.name, vector)
    if t in _PROCEDURALS:
        if t == "TEX_VORONOI" and out.name not in ("Distance", "Color", "Radius"):
            raise _Unsupported(f"Voronoi Texture {node.name!r} output {out.name!r}")
        if t == "TEX_VORONOI" and (out.name == "Radius") != (node.feature == "N_SPHERE_RADIUS"):
            return shader_graph.Constant((0.0,))    # an output this feature leaves at 0
        vector = _vector_graph(mat_name, node, table, log)
        return shader_graph.Texture(
            _procedural_texture(mat_name, node, table, log, vector is not None),
            "Color" if out.name == "Color" else "Fac", vector)
    if t == "RGB":
        return shader_graph.Constant(tuple(float(x) for x in out.default_value[:3]))
    if t == "VALUE":
        return shader_graph.Constant((float(out.default_value),))
    if t in ("MIX", "MIX_RGB"):
        legacy = t == "MIX_RGB"
        if not legacy and node.data_type == "VECTOR" and node.factor_mode == "UNIFORM":
            return shader_graph.MixValue(inp("Factor_Float"), inp("A_Vector"), inp("B_Vector"),
                                         bool(node.clamp_factor), vector=True)
        if not legacy and node.data_type not in ("RGBA", "FLOAT"):
            raise _Unsupported(f"Mix {node.name!r} of type {node.data_type}")
        if legacy or node.data_type == "RGBA":
            if node.blend_type not in shader_graph.MIX_BLENDS:
                raise _Unsupported(f"Mix {node.name!r} blend {node.blend_type}")
            if legacy:
                return shader_graph.Mix(node.blend_type, inp("Fac"), inp("Color1"),
                                        inp("Color2"), True, bool(node.use_clamp))
            return shader_graph.Mix(node.blend_type, inp("Factor_Float"), inp("A_Color"),
                                    inp("B_Color"), bool(node.clamp_factor),
                                    bool(node.clamp_result))
        return shader_graph.MixValue(inp("Factor_Float"), inp("A_Float"), inp("B_Float"),
                                     bool(node.clamp_factor))
    if t == "INVERT":
        return shader_graph.Invert(inp("Fac"), inp("Color"))
    if t == "GAMMA":
        return shader_graph.Gamma(inp("Color"), inp("Gamma"))
    if t == "BRIGHTCONTRAST":
        return shader_graph.BrightContrast(inp("Color"), inp("Bright"), inp("Contrast"))
    if t == "MATH":
        if node.operation not in shader_graph.MATH_OPS:
            raise _Unsupported(f"Math {node.name!r} operation {node.operation}")
        a, b, c = (_socket_graph(mat_name, node.inputs[k], table, log) for k in range(3))
        return shader_graph.Math(node.operation, a, b, c, bool(node.use_clamp))
    if t == "MAP_RANGE":
        if node.data_type != "FLOAT" or node.interpolation_type != "LINEAR":
            raise _Unsupported(f"Map Range {node.name!r} ({node.data_type}, "
                               f"{node.interpolation_type})")
        ends = []
        for key in ("From Min", "From Max", "To Min", "To Max"):
            sock_in = next(x for x in node.inputs if x.name == key and x.type == "VALUE")
            if follow(sock_in) is not None:
                raise _Unsupported(f"Map Range {node.name!r} with a linked {key}")
            ends.append(float(sock_in.default_value))
        value = next(x for x in node.inputs if x.name == "Value")
        return shader_graph.MapRange(_socket_graph(mat_name, value, table, log), *ends,
                                     clamp=bool(node.clamp))
    if t == "VALTORGB":
        if out.name != "Color":
            raise _Unsupported(f"Color Ramp {node.name!r} output {out.name!r}")
        ramp = node.color_ramp
        # Cycles bakes the ramp into this many entries (RAMP_TABLE_SIZE) and reads them
        positions = np.linspace(0.0, 1.0, 256)
        table_rgb = np.array([ramp.evaluate(float(x))[:3] for x in positions], np.float64)
        return shader_graph.ColorRamp(inp("Fac"), table_rgb,
                                      interpolate=ramp.interpolation != "CONSTANT")
    if t == "RGBTOBW":
        return shader_graph.ToValue(inp("Color"))
    if t == "HUE_SAT":
        return shader_graph.HueSaturationValue(inp("Hue"), inp("Saturation"), inp("Value"),
                                               inp("Fac"), inp("Color"))
    if t == "NORMAL_MAP":
        if node.space != "TANGENT":
            return shader_graph.NormalMap(inp("Color"), _number_or_graph(inp("Strength")),
                                          node.space)
        return shader_graph.NormalMap(inp("Color"), _number_or_graph(inp("Strength")),
                                      uv_map=node.uv_map)
    if t == "BUMP":
        normal = node.inputs.get("Normal")
        normal = inp("Normal") if normal is not None and follow(normal) is not None else None
        return shader_graph.Bump(inp("Height"), _number_or_graph(inp("Strength")),
                                 _number_or_graph(inp("Distance")), bool(node.invert), normal)
    if t == "TEX_COORD" and out.name in ("UV", "Object", "Generated"):
        if out.name == "Object" and node.object is not None:
            log(f"material {mat_name!r}: Texture Coordinate {node.name!r} reads object "
                f"{node.object.name!r}'s space; the shaded object's own is used")
        return shader_graph.Coordinates(out.name)
    if t == "UVMAP":
        return shader_graph.Coordinates("UV", node.uv_map)
    if t == "NEW_GEOMETRY" and out.name == "Position":
        return shader_graph.Coordinates("Position")
    if t == "MAPPING":
        rotation, scale, location, linked = _mapping_settings(node)
        if linked:
            raise _Unsupported(f"Mapping {node.name!r} with a linked {linked[0]}")
        return shader_graph.MappingVector(inp("Vector"), node.vector_type, rotation, scale,
                                          location)
    if t == "SEPXYZ":
        return shader_graph.SeparateXYZ(inp("Vector"), "XYZ".index(out.name))
    if t == "COMBXYZ":
        return shader_graph.CombineXYZ(inp("X"), inp("Y"), inp("Z"))
    if t == "VECT_MATH":
        gives_value = node.operation in ("LENGTH", "DOT_PRODUCT", "DISTANCE")
        if (node.operation not in shader_graph.VECTOR_OPS
                or out.name != ("Value" if gives_value else "Vector")):
            raise _Unsupported(f"Vector Math {node.name!r} operation {node.operation}")
        a, b, c = (_socket_graph(mat_name, node.inputs[k], table, log) for k in range(3))
        scale = node.inputs.get("Scale")
        if scale is not None and follow(scale) is not None:
            raise _Unsupported(f"Vector Math {node.name!r} with a linked Scale")
        return shader_graph.VectorMath(node.operation, a, b, c,
                                       float(scale.default_value) if scale is not None else 1.0)
    raise _Unsupported(f"{t} node {node.name!r} is not supported")


def _number_or_graph(graph):
    """A value input as a number where nothing varies it (a default or a folded chain),
    else its graph."""
    if shader_graph.texture_indices(graph):
        return graph
    v = shader_graph.constant_value(graph)
    return float(v[0] if v.size == 1 else shader_graph.as_value(v[None])[0])


def _image_texture(mat_name: str, node, table: "_MaterialTable", log,
                   given_vectors: bool = False) -> int:
    """Index in the scene's textures of an Image Texture node (its image read once);
    `given_vectors`: its Vector is a graph of its own (_vector_graph), read as is."""
    owner = f"material {mat_name!r}"
    _report_texture_mapping(owner, node, log)
    if node.projection != "FLAT":
        log(f"{owner}: Image Texture {node.name!r} {node.projection} projection is read as FLAT")
    # Smart is Cubic in Cycles' CPU kernel (it picks by magnification only under OSL)
    interpolation = "Cubic" if node.interpolation == "Smart" else node.interpolation
    if interpolation not in INTERPOLATIONS:
        log(f"{owner}: Image Texture {node.name!r} {interpolation} interpolation is read as Linear")
        interpolation = "Linear"
    rotation, scale, location, uv_map, coordinates = (
        _given(given_vectors) or _uv_mapping(owner, node, log))
    image = node.image
    user = node.image_user
    key = (image.name_full, interpolation, node.extension, rotation.tobytes(), scale.tobytes(),
           location.tobytes(), uv_map, coordinates, (user.frame_duration, user.frame_start,
                                        user.frame_offset, user.use_cyclic)
           if image.source in ("SEQUENCE", "MOVIE") else None)

    def make():
        if image.source == "TILED":
            tiles = {n: ImageTexture(pixels, interpolation=interpolation,
                                     extension=node.extension, srgb_encoded=srgb,
                                     name=f"{image.name} {n}")
                     for n, (pixels, srgb) in table.image_data(image, owner).items()}
            return TiledTexture(tiles, rotation=rotation, scale=scale, location=location,
                                name=image.name, uv_map=uv_map, coordinates=coordinates)
        pixels, srgb = table.image_data(image, owner, user)
        return ImageTexture(pixels, interpolation=interpolation, extension=node.extension,
                            rotation=rotation, scale=scale, location=location,
                            srgb_encoded=srgb, name=image.name, uv_map=uv_map,
                            coordinates=coordinates)
    return table.texture_id(key, make)


# procedural texture nodes: their core.procedural class and settings (node properties)
_PROCEDURALS = {
    "TEX_NOISE": (NoiseTexture, lambda n: dict(dimensions=int(n.noise_dimensions[0]),
                                                noise_type=n.noise_type,
                                                normalize=bool(n.normalize))),
    "TEX_CHECKER": (CheckerTexture, lambda n: {}),
    "TEX_BRICK": (BrickTexture, lambda n: dict(offset=float(n.offset),
                                              offset_frequency=int(n.offset_frequency),
                                              squash=float(n.squash),
                                              squash_frequency=int(n.squash_frequency))),
    "TEX_GRADIENT": (GradientTexture, lambda n: dict(gradient_type=n.gradient_type)),
    "TEX_MAGIC": (MagicTexture, lambda n: dict(turbulence_depth=int(n.turbulence_depth))),
    "TEX_WHITE_NOISE": (WhiteNoiseTexture,
                        lambda n: dict(dimensions=int(n.noise_dimensions[0]))),
    "TEX_VORONOI": (VoronoiTexture, lambda n: dict(dimensions=int(n.voronoi_dimensions[0]),
                                                  feature=n.feature, distance=n.distance,
                                                  normalize=bool(n.normalize))),
    "TEX_WAVE": (WaveTexture, lambda n: dict(wave_type=n.wave_type,
                                            bands_direction=n.bands_direction,
                                            rings_direction=n.rings_direction,
                                            wave_profile=n.wave_profile)),
}


def _procedural_texture(mat_name: str, node, table: "_MaterialTable", log,
                        given_vectors: bool = False) -> int:
    """Index in the scene's textures of a procedural texture node (its inputs other than
    the Vector constant); `given_vectors` as for _image_texture."""
    owner = f"material {mat_name!r}"
    cls, properties = _PROCEDURALS[node.type]
    settings = properties(node)
    for sock in node.inputs:
        if sock.identifier == "Vector" or not sock.enabled:
            continue
        value = sock.default_value
        if follow(sock) is not None:
            # a chain of constants (a Value node, maths on it) is folded to its value
            graph = _socket_graph(mat_name, sock, table, log)
            if shader_graph.texture_indices(graph):
                raise _Unsupported(f"{node.bl_label} {node.name!r} with {sock.name} varying "
                                   "over the surface")
            value = shader_graph.constant_value(graph)
        value = np.ravel(np.asarray(value, np.float64))     # (1,) or a colour (3+,)
        settings[sock.identifier.lower().replace(" ", "_")] = (
            tuple(float(x) for x in value[:3]) if value.size > 1 else float(value[0]))
    _report_texture_mapping(owner, node, log)
    rotation, scale, location, uv_map, coordinates = (
        _given(given_vectors) or _uv_mapping(owner, node, log, "Generated"))
    key = (node.type, tuple(sorted(settings.items())), rotation.tobytes(), scale.tobytes(),
           location.tobytes(), uv_map, coordinates)
    return table.texture_id(key, lambda: cls(
        **settings, rotation=rotation, mapping_scale=scale, location=location,
        name=node.name, uv_map=uv_map, coordinates=coordinates))


def _report_texture_mapping(owner: str, node, log) -> None:
    """A texture node's own mapping (its sidebar's Texture Mapping) is not read."""
    m = node.texture_mapping
    if (any(m.translation) or any(m.rotation) or tuple(m.scale) != (1.0, 1.0, 1.0)
            or (m.mapping_x, m.mapping_y, m.mapping_z) != ("X", "Y", "Z")
            or m.use_min or m.use_max):
        log(f"{owner}: the Texture Mapping of {node.name!r} (node sidebar) is ignored; "
            "a Mapping node is read")


def _given(given_vectors: bool):
    """A texture's own mapping when a vector graph feeds it: none, the vectors as given."""
    return (np.eye(3), np.ones(3), np.zeros(3), "", "Vector") if given_vectors else None


def _simple_vector(tex) -> bool:
    """Whether a texture's Vector is a coordinate output, alone or through one Mapping
    node of constant POINT settings: what the texture's own mapping holds."""
    src = follow(tex.inputs["Vector"])
    if src is None:
        return True
    node, sock = src
    if node.type == "MAPPING" and not node.mute:
        if node.vector_type != "POINT" or any(
                follow(s) is not None for s in node.inputs if s.name != "Vector"):
            return False
        src = follow(node.inputs["Vector"])
        if src is None:
            return True
        node, sock = src
    return ((node.type == "TEX_COORD" and sock.name in ("UV", "Object", "Generated")
             and node.object is None)
            or node.type == "UVMAP" or (node.type == "NEW_GEOMETRY" and sock.name == "Position"))


def _vector_graph(mat_name: str, tex, table, log):
    """The graph of a texture's Vector where it is more than _simple_vector's (vector
    maths, a mix with another texture's colour, Mapping of other kinds), or None (then
    _uv_mapping reads it, and reports what it cannot)."""
    if _simple_vector(tex):
        return None
    made = len(table.textures)
    try:
        return _socket_graph(mat_name, tex.inputs["Vector"], table, log)
    except _Unsupported:
        table.forget_textures_from(made)
        return None


def _uv_mapping(owner: str, tex, log, default: str = "UV"):
    """Rotation, scale and location (POINT form) of the texture's Vector, the UV map it
    reads ("": the render one, else a UV Map node's) and its coordinates ("UV", or a
    Texture Coordinate's "Object" or "Generated"; `default` where the Vector is
    unlinked), optionally through a Mapping node."""
    eye, ones, zeros = np.eye(3), np.ones(3), np.zeros(3)
    src = follow(tex.inputs["Vector"])
    if src is None:
        return eye, ones, zeros, "", default
    node, sock = src
    mapping, uv_map, coordinates = None, "", "UV"
    if node.type == "MAPPING" and not node.mute:
        mapping, src = node, follow(node.inputs["Vector"])
        node, sock = src if src is not None else (None, None)
    if node is None:
        log(f"{owner}: Mapping {mapping.name!r} has no Vector input; reading the UV map")
    elif node.type == "UVMAP":
        uv_map = node.uv_map
    elif node.type == "NEW_GEOMETRY" and sock.name == "Position":
        coordinates = "Position"
    elif node.type == "TEX_COORD" and sock.name in ("Object", "Generated"):
        coordinates = sock.name
        if sock.name == "Object" and node.object is not None:
            log(f"{owner}: Texture Coordinate {node.name!r} reads object "
                f"{node.object.name!r}'s space; the shaded object's own is used")
    elif not (node.type == "TEX_COORD" and sock.name == "UV"):
        log(f"{owner}: {node.type} {sock.name} coordinates for {tex.name!r} are not "
            "supported; reading the UV map")
    if mapping is None:
        return eye, ones, zeros, uv_map, coordinates
    if mapping.vector_type != "POINT":
        log(f"{owner}: Mapping {mapping.name!r} of type {mapping.vector_type} is read as POINT")
    rotation, scale, location, linked = _mapping_settings(mapping)
    for key in linked:
        log(f"{owner}: linked {key} of Mapping {mapping.name!r} is not supported; "
            "using its value")
    return rotation, scale, location, uv_map, coordinates


def _mapping_settings(mapping):
    """(rotation matrix, scale, location, the names of those linked) of a Mapping node:
    its socket values (a Vector-type Mapping has no Location)."""
    v, linked = {}, []
    for key in ("Location", "Rotation", "Scale"):
        s = mapping.inputs.get(key)
        if s is None:
            continue
        if follow(s) is not None:
            linked.append(key)
        v[key] = np.array(s.default_value, np.float64)
    rotation = np.array(mathutils.Euler(v.get("Rotation", np.zeros(3))).to_matrix(), np.float64)
    return rotation, v.get("Scale", np.ones(3)), v.get("Location", np.zeros(3)), linked


def _rgb(v) -> tuple:
    return tuple(float(x) for x in v[:3])


def _material_row(mat, log, table: "_MaterialTable") -> dict:
    name = mat.name
    tree = mat.node_tree
    if tree is None or len(tree.nodes) == 0:
        return dict(name=name, kind=DIFFUSE, base_color=_rgb(mat.diffuse_color),
                    roughness=0.5, metallic=0.0, ior=1.5)
    _report_unused_outputs(tree, f"material {name!r}", ("Volume", "Displacement"), log)
    node, problem = surface_node(tree)
    if node is None:
        log(f"material {name!r} {problem}: rendered black as in Cycles")
        return dict(name=name, kind=DIFFUSE, base_color=(0.0, 0.0, 0.0),
                    roughness=0.5, metallic=0.0, ior=1.5)
    kind = node.type  # bl_idname is unreliable: Glossy BSDF is ShaderNodeBsdfAnisotropic
    if kind == "EMISSION" and not node.mute:
        return _emission_row(name, node, log)
    if node.mute or kind not in ("BSDF_DIFFUSE", "BSDF_GLOSSY", "BSDF_PRINCIPLED"):
        what = f"muted {kind}" if node.mute else kind
        if kind == "GROUP" and node.node_tree is not None:
            what += f" {node.node_tree.name!r}"
        log(f"material {name!r}: node {node.name!r} of type {what} is not supported; "
            "rendered as grey diffuse (0.8)")
        return dict(default_material(name))

    common = ["Normal"]
    graphs, folded = _input_graphs(name, node, table, log)
    # inputs with a graph, or whose link was judged (folded or warned), are not warned again
    textured = tuple(folded) + tuple(k for k, g in _GRAPH_INPUTS[kind].items() if g in graphs)
    if kind == "BSDF_DIFFUSE":
        v = _inputs(name, node, ["Color", "Roughness"] + common, log, textured)
        v.update({k: x for k, x in folded.items() if x is not None})
        if v.get("Roughness", 0.0) > 0.0:
            log(f"material {name!r}: Diffuse BSDF roughness (Oren-Nayar) is ignored: Lambert")
        return dict(name=name, kind=DIFFUSE, base_color=_rgb(_as_rgb(v["Color"])),
                    roughness=0.5, metallic=0.0, ior=1.5, graphs=graphs)

    if kind == "BSDF_GLOSSY":
        v = _inputs(name, node, ["Color", "Roughness", "Anisotropy"] + common, log, textured)
        v.update({k: x for k, x in folded.items() if x is not None})
        if v.get("Anisotropy", 0.0) != 0.0:
            log(f"material {name!r}: Glossy BSDF anisotropy is ignored (isotropic GGX)")
        if node.distribution != "GGX":
            log(f"material {name!r}: Glossy BSDF distribution {node.distribution} is "
                "rendered as GGX")
        return dict(name=name, kind=GLOSSY, base_color=_rgb(_as_rgb(v["Color"])),
                    roughness=_as_value(v["Roughness"]), metallic=0.0, ior=1.5, graphs=graphs)

    features = {  # input: (ignored when it differs from this default, label)
        "Subsurface Weight": (0.0, "subsurface"), "Transmission Weight": (0.0, "transmission"),
        "Coat Weight": (0.0, "coat"), "Sheen Weight": (0.0, "sheen"),
        "Anisotropic": (0.0, "anisotropy"), "Thin Film Thickness": (0.0, "thin film"),
        "Specular Tint": ((1.0, 1.0, 1.0, 1.0), "specular tint"),
        "Diffuse Roughness": (0.0, "diffuse roughness"),
    }
    v = _inputs(name, node, ["Base Color", "Roughness", "Metallic", "IOR", "Alpha",
                             "Specular IOR Level"] + common, log, textured)
    v.update({k: x for k, x in folded.items() if x is not None})
    ignored = []
    for sock_name, (default, label) in features.items():
        sock = node.inputs.get(sock_name)
        if sock is None:
            continue
        value = sock.default_value
        value = tuple(value) if hasattr(value, "__len__") else value
        differs = (follow(sock) is not None
                   or not np.allclose(np.asarray(value, float), np.asarray(default, float)))
        if differs:
            ignored.append(label)
    # Specular IOR Level scales the dielectric layer's F0, i.e. changes its IOR: a textured
    # level per point (shader_graph), the IOR kept here as it is for that
    ior = v["IOR"]
    if "specular_level" not in graphs and "Specular IOR Level" in v:
        ior = ior_with_specular_level(ior, _as_value(v["Specular IOR Level"]))
    if ignored:
        log(f"material {name!r}: Principled BSDF {', '.join(ignored)} not supported, ignored")
    if node.distribution != "GGX":
        log(f"material {name!r}: Principled BSDF distribution {node.distribution} is "
            "rendered as GGX")
    return dict(name=name, kind=PRINCIPLED, base_color=_rgb(_as_rgb(v["Base Color"])),
                roughness=_as_value(v["Roughness"]), metallic=_as_value(v["Metallic"]),
                ior=ior, graphs=graphs, alpha=_as_value(v.get("Alpha", 1.0)),
                emission=_emission(name, node, "Emission Color", "Emission Strength", log))


def _emission(mat_name: str, node, color_name: str, strength_name: str, log) -> tuple:
    """Colour x Strength of a node's emission (linked sockets: their defaults, warned);
    emission is seen by the camera and reflects nothing, but lights nothing either."""
    color, strength = node.inputs[color_name], node.inputs[strength_name]
    linked = [s.name for s in (color, strength) if follow(s) is not None]
    if linked:
        log(f"material {mat_name!r}: linked emission {', '.join(linked)} of {node.name!r}: "
            "using the socket default value")
    value = tuple(float(c) * float(strength.default_value) for c in color.default_value[:3])
    if max(value) > 0.0:
        log(f"material {mat_name!r} emits light: the camera sees it, but it lights "
            "nothing (Tessera renders only World and sun light)")
    return value


def _emission_row(mat_name: str, node, log) -> dict:
    """An Emission shader: a black surface that the camera sees glowing."""
    return dict(name=mat_name, kind=DIFFUSE, base_color=(0.0, 0.0, 0.0), roughness=0.5,
                metallic=0.0, ior=1.5, emission=_emission(mat_name, node, "Color", "Strength", log))


def _as_rgb(v) -> tuple:
    """A socket value or folded graph value as RGB (a value is grey)."""
    v = tuple(v) if hasattr(v, "__len__") else (v,)
    return v[:3] if len(v) >= 3 else (v[0],) * 3


def _as_value(v) -> float:
    """A socket value or folded graph value as one number (a colour's luminance)."""
    v = tuple(v) if hasattr(v, "__len__") else (v,)
    return float(v[0]) if len(v) < 3 else float(np.dot(v[:3], LUMINANCE))


# --------------------------------------------------------------------------- camera

def _export_camera(depsgraph, scene_eval, log) -> Camera:
    cam_obj = scene_eval.camera
    if cam_obj is None:
        raise SceneError(f"scene {scene_eval.name!r} has no camera")
    cam_obj = cam_obj.evaluated_get(depsgraph)
    # Cycles renders from the camera's location and orientation only: drop its scale.
    m = np.array(cam_obj.matrix_world, np.float64)
    lengths = np.linalg.norm(m[:3, :3], axis=0)
    if not np.all(lengths > 1e-12):
        raise SceneError(f"camera {cam_obj.name!r} has zero scale")
    m[:3, :3] /= lengths
    r = scene_eval.render
    cam = Camera(matrix_world=m, resolution_x=int(r.resolution_x),
                 resolution_y=int(r.resolution_y),
                 resolution_percentage=int(r.resolution_percentage),
                 pixel_aspect_x=float(r.pixel_aspect_x), pixel_aspect_y=float(r.pixel_aspect_y))
    if cam_obj.type != "CAMERA":
        log(f"scene camera {cam_obj.name!r} is a {cam_obj.type} object: default lens used")
        return cam
    data = cam_obj.data
    if data.type not in ("PERSP", "ORTHO"):
        raise SceneError(f"camera {cam_obj.name!r} is {data.type} "
                         "(panoramic/custom cameras are not supported; use PERSP or ORTHO)")
    cam.type = data.type
    cam.lens = float(data.lens)
    cam.sensor_width, cam.sensor_height = float(data.sensor_width), float(data.sensor_height)
    cam.sensor_fit = data.sensor_fit
    cam.shift_x, cam.shift_y = float(data.shift_x), float(data.shift_y)
    cam.ortho_scale = float(data.ortho_scale)
    cam.clip_start, cam.clip_end = float(data.clip_start), float(data.clip_end)
    if data.dof.use_dof:
        log(f"camera {cam_obj.name!r}: depth of field is ignored (pinhole camera)")
    if r.use_motion_blur:
        log("motion blur is ignored")
    return cam


# --------------------------------------------------------------------------- world

def export_world(scene, disk=None) -> World:
    """The scene's World as export_scene exports it, cleaned as Scene.validate cleans it
    (camera and geometry not needed). Approximations are reported through
    `warnings.warn` (ExportWarning); raises SceneError on a world that cannot be rendered."""
    from ..core.scene import clean_world
    log = _Log()
    return clean_world(_export_world(scene, log, disk), log)


def _export_world(scene_eval, log, disk=None) -> World:
    world = scene_eval.world
    if world is None:
        return World(color=np.zeros(3, np.float32), name="(no world)")
    name = world.name
    tree = world.node_tree
    if tree is None or len(tree.nodes) == 0:
        return World(color=np.array(_rgb(world.color), np.float32), name=name)
    _report_unused_outputs(tree, f"world {name!r}", ("Volume",), log)
    if world_bake.needs_bake(tree):
        # not a plain Environment Texture: Cycles renders it to a map (cached)
        lighting, camera, bands = world_bake.bake_world(world, log, disk)
        return World(color=np.zeros(3, np.float32), image=lighting, camera_image=camera,
                     camera_bands=bands, strength=1.0, name=name)
    # what is left is Background (or Emission) <- [Environment Texture <- [Mapping]]
    node, problem = surface_node(tree)
    if node is None:
        log(f"world {name!r} {problem}: black")
        return World(color=np.zeros(3, np.float32), name=name)
    strength = float(node.inputs["Strength"].default_value)
    color_sock = node.inputs["Color"]
    constant = np.array(_rgb(color_sock.default_value), np.float32)
    src = follow(color_sock)
    if src is None:
        return World(color=constant, strength=strength, name=name)
    tex = src[0]
    image = tex.image
    if image is None:
        raise SceneError(f"world {name!r}: Environment Texture {tex.name!r} has no image")
    rotation, scale, location = _mapping(name, tex, log)
    number = image_files.frame_number(image, tex.image_user, scene_eval.frame_current)
    pixels = _image_pixels(image, f"world {name!r}", log, number, disk)
    return World(color=constant, image=pixels, strength=strength,
                 rotation=rotation, mapping_scale=scale, mapping_location=location, name=name)


def _mapping(world_name: str, tex, log):
    """Rotation (3x3), scale and location of an optional Mapping node before the texture,
    in the POINT form lookup = R (v * scale) + location. Anything else feeding the
    Vector (other coordinates, linked Mapping inputs) made world_bake.needs_bake bake the
    world instead."""
    eye, ones, zeros = np.eye(3), np.ones(3), np.zeros(3)
    src = follow(tex.inputs["Vector"])
    if src is None or src[0].type == "TEX_COORD":
        return eye, ones, zeros  # the ray direction (Generated)
    node = src[0]
    v = {}
    for key in ("Location", "Rotation", "Scale"):
        s = node.inputs.get(key)
        if s is not None:       # VECTOR/NORMAL types have no Location input
            v[key] = np.array(s.default_value, np.float64)
    loc = v.get("Location", zeros)
    scale = v.get("Scale", ones)
    rot = np.array(mathutils.Euler(tuple(v.get("Rotation", zeros)), "XYZ").to_matrix(), np.float64)
    if follow(node.inputs["Vector"]) is None:
        log(f"world {world_name!r}: Mapping {node.name!r} has no input vector (Cycles would "
            "look up one constant direction); assuming Generated coordinates")
    kind = node.vector_type
    if kind == "POINT":
        return rot, scale, loc
    if kind == "VECTOR":
        return rot, scale, zeros
    if kind == "NORMAL":
        # normalize(R (v / scale)): the lookup ignores the length.
        return rot, 1.0 / np.where(scale == 0, 1e-30, scale), zeros
    # TEXTURE is the inverse: R^T (v - location) / scale; exact in POINT form when the
    # scale is uniform (a uniform factor commutes with the rotation).
    if not np.allclose(scale, scale[0]):
        log(f"world {world_name!r}: Mapping {node.name!r} of type TEXTURE with non-uniform "
            "scale is approximated with its mean scale")
    s = float(np.mean(scale)) or 1e-30
    return rot.T, np.full(3, 1.0 / s), -(rot.T @ loc) / s


def _image_pixels(image, owner: str, log, number=None, disk=None) -> np.ndarray:
    """(H, W, 3) float32 linear RGB, row 0 at the top; of a sequence's or movie's frame
    `number` (image_files.frame_number)."""
    rgb, srgb = image_files.pixels_of(image, owner, log, number, disk)
    rgb = np.ascontiguousarray(rgb[..., :3])
    return srgb_to_linear(rgb) if srgb else rgb


