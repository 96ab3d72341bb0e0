"""The scene as plain NumPy arrays: what every other core module consumes.

A scene is a triangle soup (positions and corner shading normals per triangle, one
material id per triangle), a table of materials, a camera and an environment. The
exporter in addon/ builds one from a Blender depsgraph; tests build them from arrays.
"""
from __future__ import annotations

import dataclasses
import warnings
from typing import Optional

import numpy as np

from .shader_graph import texture_indices
from .sun import clean_suns

# Material kinds. Values are stored in arrays, so they are small ints, not an Enum.
DIFFUSE = 0     # Diffuse BSDF (Lambert)
GLOSSY = 1      # Glossy BSDF, GGX, no Fresnel
PRINCIPLED = 2  # Principled BSDF approximation: diffuse + GGX specular + metallic
KIND_NAMES = {DIFFUSE: "diffuse", GLOSSY: "glossy", PRINCIPLED: "principled"}

# Scene.ray_flags bits: seen by camera rays, casts shadows, a holdout (a hole in the frame)
RAY_CAMERA, RAY_SHADOW, RAY_HOLDOUT = 1, 2, 4
RAY_CATCHER = 8         # a shadow catcher: shows only the shadows others cast on it
RAY_DEFAULT = RAY_CAMERA | RAY_SHADOW

# vertices at or beyond this are Blender's stand-in for infinity (FLT_MAX), or near it
HUGE_COORDINATE = 1e30
# a triangle whose doubled area is at most this share of its longest edge squared has
# collinear corners and no face normal (far above float64's rounding of the cross
# product, far below the thinnest real sliver)
DEGENERATE_SINE = 1e-12


class SceneError(ValueError):
    """Input that cannot be rendered; the message names the offending object."""


@dataclasses.dataclass
class Materials:
    """One row per material, as arrays (struct of arrays)."""
    names: list
    kind: np.ndarray        # (K,) int32, one of DIFFUSE / GLOSSY / PRINCIPLED
    base_color: np.ndarray  # (K, 3) float32, linear
    roughness: np.ndarray   # (K,) float32 in [0, 1] (Blender's roughness, alpha = r^2)
    metallic: np.ndarray    # (K,) float32 in [0, 1]
    ior: np.ndarray         # (K,) float32 >= 1
    # per material, {input: core.shader_graph node} for the inputs that vary over the
    # surface (base_color, roughness, metallic); {} for a constant material
    graphs: Optional[list] = None
    # (K, 3) float32 emitted radiance (colour x strength), seen by camera rays only
    emission: Optional[np.ndarray] = None
    # (K,) float32 Alpha in [0, 1] (rays pass a surface with probability 1 - alpha)
    alpha: Optional[np.ndarray] = None
    pass_index: Optional[np.ndarray] = None     # (K,) int32: Blender's Pass Index (IndexMA)

    def __post_init__(self):
        if self.graphs is None:
            self.graphs = [{} for _ in self.names]
        if self.emission is None:
            self.emission = np.zeros((len(self.names), 3), np.float32)
        if self.alpha is None:
            self.alpha = np.ones(len(self.names), np.float32)
        if self.pass_index is None:
            self.pass_index = np.zeros(len(self.names), np.int32)

    @staticmethod
    def from_list(rows: list[dict]) -> "Materials":
        """Build from dicts with keys name, kind, base_color, roughness, metallic, ior and
        optionally graphs."""
        if not rows:
            rows = [default_material()]
        return Materials(
            names=[r.get("name", f"material_{i}") for i, r in enumerate(rows)],
            kind=np.array([r.get("kind", DIFFUSE) for r in rows], np.int32),
            base_color=np.array([r.get("base_color", (0.8, 0.8, 0.8)) for r in rows],
                                np.float32).reshape(-1, 3),
            roughness=np.array([r.get("roughness", 0.5) for r in rows], np.float32),
            metallic=np.array([r.get("metallic", 0.0) for r in rows], np.float32),
            ior=np.array([r.get("ior", 1.5) for r in rows], np.float32),
            graphs=[dict(r.get("graphs", {})) for r in rows],
            emission=np.array([r.get("emission", (0.0, 0.0, 0.0)) for r in rows],
                              np.float32).reshape(-1, 3),
            alpha=np.array([r.get("alpha", 1.0) for r in rows], np.float32),
            pass_index=np.array([r.get("pass_index", 0) for r in rows], np.int32),
        )

    def __len__(self) -> int:
        return len(self.names)


def default_material(name: str = "default") -> dict:
    """Blender's look for faces with no material: grey diffuse."""
    return dict(name=name, kind=DIFFUSE, base_color=(0.8, 0.8, 0.8),
                roughness=0.5, metallic=0.0, ior=1.5)


@dataclasses.dataclass
class Camera:
    """A Blender camera, in Blender's own terms (see core/camera.py for rays)."""
    matrix_world: np.ndarray          # (4, 4) camera-to-world; camera looks down -Z, +Y up
    type: str = "PERSP"               # "PERSP" or "ORTHO"
    lens: float = 50.0                # focal length, mm
    sensor_width: float = 36.0        # mm
    sensor_height: float = 24.0       # mm
    sensor_fit: str = "AUTO"          # "AUTO", "HORIZONTAL", "VERTICAL"
    shift_x: float = 0.0              # fraction of the larger frame side
    shift_y: float = 0.0
    ortho_scale: float = 6.0          # frame size along the fitted side, scene units
    clip_start: float = 0.1
    clip_end: float = 1000.0
    resolution_x: int = 640
    resolution_y: int = 480
    resolution_percentage: int = 100
    pixel_aspect_x: float = 1.0
    pixel_aspect_y: float = 1.0

    @property
    def width(self) -> int:
        return max(1, int(self.resolution_x * self.resolution_percentage / 100))

    @property
    def height(self) -> int:
        return max(1, int(self.resolution_y * self.resolution_percentage / 100))


@dataclasses.dataclass
class FineBand:
    """A band of latitudes of the camera's view of a baked world, in finer rows than its
    map: where the world changes faster than the map's rows follow (a Sky Texture's
    horizon), so that the camera sees it sharp. The band spans Cycles' v (1 at the top,
    0 at the bottom) from `v_min` to `v_max`; `image` (h, W, 3) float32 has row 0 at
    `v_max`, and columns as the map's."""
    v_min: float
    v_max: float
    image: np.ndarray


@dataclasses.dataclass
class World:
    """Light from infinitely far away, a function of direction only (claim 24).

    Either an equirectangular image (linear RGB, row 0 at the top, as OpenImageIO reads
    it) or a constant colour; both scaled by the Background strength. `rotation` is the
    3x3 matrix of the Mapping node (applied to the lookup vector, as Cycles does);
    `mapping_scale` and `mapping_location` follow the Mapping node of type POINT.
    """
    color: np.ndarray = dataclasses.field(
        default_factory=lambda: np.zeros(3, np.float32))          # used when image is None
    image: Optional[np.ndarray] = None                               # (H, W, 3) float32
    strength: float = 1.0
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    mapping_scale: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    mapping_location: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    name: str = "World"
    # what camera rays see where it differs from what lights the scene (a Light Path
    # "Is Camera Ray" world, baked twice): (H, W, 3) float32 in the image's layout
    camera_image: Optional[np.ndarray] = None
    # latitude bands of what the camera sees in finer rows than the image (FineBand)
    camera_bands: tuple = ()

    @property
    def is_constant(self) -> bool:
        return self.image is None

    def as_seen_by_the_camera(self) -> "World":
        """This world with the camera's image in place of the lighting one."""
        if self.camera_image is None:
            return self
        return dataclasses.replace(self, image=self.camera_image, camera_image=None)


@dataclasses.dataclass
class Scene:
    positions: np.ndarray     # (T, 3, 3) float32: triangle, corner, xyz (world space)
    normals: np.ndarray       # (T, 3, 3) float32: shading normal per corner
    material_ids: np.ndarray  # (T,) int32 into materials
    materials: Materials
    camera: Camera
    world: World
    object_names: list = dataclasses.field(default_factory=list)  # for messages
    object_ids: Optional[np.ndarray] = None  # (T,) int32 into object_names, if known
    # (len(object_names),) int32: each object's Pass Index (IndexOB); None: all 0
    object_pass_index: Optional[np.ndarray] = None
    # per object id, for textures on Object or Generated coordinates (None: none reads
    # them): (objects, 3, 4) world-to-object transform, and (objects, 2, 3) the texture
    # space's location and size (Generated = (p - location + size) / (2 size))
    object_to_local: Optional[np.ndarray] = None
    object_texspace: Optional[np.ndarray] = None
    warnings: list = dataclasses.field(default_factory=list)     # collected by validate()
    suns: list = dataclasses.field(default_factory=list)         # core.sun.Sun lamps
    uvs: Optional[np.ndarray] = None  # (T, 3, 2) float32 UV per corner (the render UV map)
    # {name: (T, 3, 2) float32} the UV maps that UV Map nodes name, beside the render one
    uv_sets: dict = dataclasses.field(default_factory=dict)
    # (T, 3, 4) float32 per corner: the UV map's tangent (world space) and bitangent sign
    tangents: Optional[np.ndarray] = None
    # {name: (T, 3, 4) float32} the same of the UV maps that Normal Map nodes name
    tangent_sets: dict = dataclasses.field(default_factory=dict)
    # (T,) uint8 ray visibility of each triangle's object (RAY_* bits); None: all visible
    ray_flags: Optional[np.ndarray] = None
    textures: list = dataclasses.field(default_factory=list)     # core.texture.ImageTexture

    @property
    def triangle_count(self) -> int:
        return int(self.positions.shape[0])

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.triangle_count == 0:
            return np.zeros(3), np.zeros(3)
        p = self.positions.reshape(-1, 3)
        return p.min(axis=0).astype(np.float64), p.max(axis=0).astype(np.float64)

    def extent(self) -> float:
        """Size of the geometry's bounding box (the camera's position plays no part)."""
        lo, hi = self.bounds()
        return float(max((hi - lo).max(), 1e-6))

    def validate(self) -> "Scene":
        """Check shapes and clean bad data in place; raise SceneError on what can't be fixed.

        Cleaning (each with a warning): non-finite vertices drop their triangle,
        zero-area triangles are dropped, zero or non-finite normals fall back to the
        face normal, material ids out of range use a grey diffuse, non-finite or
        negative environment pixels become zero, material parameters are clamped.
        """
        def warn(msg: str) -> None:
            self.warnings.append(msg)
            warnings.warn(msg, RuntimeWarning, stacklevel=3)

        pos = np.asarray(self.positions, np.float32)
        nrm = np.asarray(self.normals, np.float32)
        if pos.ndim != 3 or pos.shape[1:] != (3, 3):
            raise SceneError(f"positions must have shape (T, 3, 3), got {pos.shape}")
        if nrm.shape != pos.shape:
            raise SceneError(f"normals must match positions {pos.shape}, got {nrm.shape}")
        mids = np.asarray(self.material_ids, np.int32).reshape(-1)
        if mids.shape[0] != pos.shape[0]:
            raise SceneError(f"material_ids has {mids.shape[0]} entries for {pos.shape[0]} triangles")
        T = pos.shape[0]
        uvs = _per_triangle(self.uvs, "uvs", (T, 3, 2), np.float32)
        uv_sets = {name: _per_triangle(v, f"UV map {name!r}", (T, 3, 2), np.float32)
                   for name, v in dict(self.uv_sets or {}).items()}
        flags = _per_triangle(self.ray_flags, "ray_flags", (T,), np.uint8)
        tangents = _per_triangle(self.tangents, "tangents", (T, 3, 4), np.float32)
        tangent_sets = {name: _per_triangle(v, f"tangents of UV map {name!r}", (T, 3, 4),
                                            np.float32)
                        for name, v in dict(self.tangent_sets or {}).items()}
        oids = self.object_ids
        if oids is not None:
            oids = np.asarray(oids, np.int32).reshape(-1)
            if oids.shape[0] != pos.shape[0]:
                raise SceneError(f"object_ids has {oids.shape[0]} entries for {pos.shape[0]} triangles")

        def objects(mask: np.ndarray) -> str:
            """' in objects 'A', 'B'' for the triangles in mask, when names are known."""
            if oids is None or not self.object_names:
                return ""
            ids = np.unique(oids[mask])
            ids = ids[(ids >= 0) & (ids < len(self.object_names))]
            shown = ", ".join(repr(self.object_names[i]) for i in ids[:3])
            more = f" and {len(ids) - 3} more" if len(ids) > 3 else ""
            return f" (in {shown}{more})" if shown else ""

        # Blender stores an infinite coordinate as FLT_MAX: such a vertex is as unusable
        # as a NaN, and must not take part in any other triangle's judgement
        with np.errstate(invalid="ignore"):
            finite = (np.abs(pos) < HUGE_COORDINATE).all(axis=(1, 2))
        # a triangle is degenerate by its own shape, judged in float64 (its area against
        # its longest edge), never by the size of the rest of the scene
        p64 = np.where(finite[:, None, None], pos, 0.0).astype(np.float64)
        e1, e2 = p64[:, 1] - p64[:, 0], p64[:, 2] - p64[:, 0]
        face_n = np.cross(e1, e2)
        area2 = np.linalg.norm(face_n, axis=1)
        longest2 = np.maximum(np.maximum((e1 * e1).sum(1), (e2 * e2).sum(1)),
                              ((e2 - e1) ** 2).sum(1))
        nondegenerate = (area2 > DEGENERATE_SINE * longest2) & (longest2 > 0)
        keep = finite & nondegenerate
        if (~finite).any():
            warn(f"{int((~finite).sum())} triangles with non-finite or infinite "
                 f"(|x| >= {HUGE_COORDINATE:g}) vertices were dropped" + objects(~finite))
        if (finite & ~nondegenerate).any():
            warn(f"{int((finite & ~nondegenerate).sum())} zero-area triangles were dropped"
                 + objects(finite & ~nondegenerate))
        pos, nrm, mids, face_n, area2 = pos[keep], nrm[keep], mids[keep], face_n[keep], area2[keep]
        if oids is not None:
            oids = oids[keep]
        if uvs is not None:
            uvs = np.nan_to_num(uvs[keep], nan=0.0, posinf=0.0, neginf=0.0)
        uv_sets = {name: np.nan_to_num(v[keep], nan=0.0, posinf=0.0, neginf=0.0)
                   for name, v in uv_sets.items()}
        if tangents is not None:
            tangents = np.nan_to_num(tangents[keep], nan=0.0, posinf=0.0, neginf=0.0)
        tangent_sets = {name: np.nan_to_num(v[keep], nan=0.0, posinf=0.0, neginf=0.0)
                        for name, v in tangent_sets.items()}
        if flags is not None:
            flags = flags[keep]
        face_n = (face_n / np.maximum(area2, 1e-300)[:, None]).astype(np.float32)

        nlen = np.linalg.norm(nrm, axis=2)
        bad_n = ~np.isfinite(nlen) | (nlen < 1e-12)
        if bad_n.any():
            warn(f"{int(bad_n.sum())} zero or non-finite shading normals replaced by face normals"
                 + objects(bad_n.any(axis=1)))
            nrm = np.where(bad_n[..., None], face_n[:, None, :], nrm)
            nlen = np.linalg.norm(nrm, axis=2)
        nrm = nrm / nlen[..., None]

        mats = self.materials
        if len(mats) == 0:
            self.materials = mats = Materials.from_list([])
        out_of_range = (mids < 0) | (mids >= len(mats))
        if out_of_range.any():
            warn(f"{int(out_of_range.sum())} triangles have no valid material: grey diffuse"
                 + objects(out_of_range))
            rows = [material_row(mats, i) for i in range(len(mats))] + [default_material()]
            self.materials = mats = Materials.from_list(rows)
            mids = np.where(out_of_range, len(mats) - 1, mids).astype(np.int32)
        for field, lo, hi in (("roughness", 0.0, 1.0), ("metallic", 0.0, 1.0), ("ior", 1.0, 1e3)):
            arr = getattr(mats, field)
            clean = np.clip(np.nan_to_num(arr, nan=lo), lo, hi).astype(np.float32)
            if not np.array_equal(clean, arr):
                warn(f"material {field} outside [{lo}, {hi}] was clamped")
            setattr(mats, field, clean)
        bc = np.clip(np.nan_to_num(mats.base_color, nan=0.0, posinf=1.0), 0.0, None)
        mats.base_color = bc.astype(np.float32)
        em = np.asarray(mats.emission, np.float32).reshape(-1, 3)
        mats.emission = np.clip(np.nan_to_num(em, nan=0.0, posinf=0.0), 0.0, None)
        mats.alpha = np.clip(np.nan_to_num(np.asarray(mats.alpha, np.float32).reshape(-1),
                                           nan=1.0), 0.0, 1.0).astype(np.float32)
        for name, graphs in zip(mats.names, mats.graphs):
            for node in graphs.values():
                if any(not 0 <= t < len(self.textures) for t in texture_indices(node)):
                    raise SceneError(f"material {name!r} refers to a texture the scene "
                                     "does not have")
        unknown = ~np.isin(mats.kind, list(KIND_NAMES))
        if unknown.any():
            raise SceneError(f"material {mats.names[int(np.argmax(unknown))]!r} has an unknown kind")

        self.positions, self.normals, self.material_ids = pos, nrm.astype(np.float32), mids
        self.object_ids = oids
        for field, shape in (("object_to_local", (3, 4)), ("object_texspace", (2, 3))):
            value = getattr(self, field)
            if value is not None:
                value = np.asarray(value, np.float64)
                if value.shape != (len(self.object_names),) + shape or oids is None:
                    raise SceneError(f"{field} must have shape {(len(self.object_names),) + shape}"
                                     " beside object_ids")
                setattr(self, field, value)
        if self.object_pass_index is not None:
            index = np.asarray(self.object_pass_index, np.int32).reshape(-1)
            if index.shape[0] != len(self.object_names):
                raise SceneError(f"object_pass_index has {index.shape[0]} entries for "
                                 f"{len(self.object_names)} objects")
            self.object_pass_index = index
        self.uvs, self.tangents, self.ray_flags = uvs, tangents, flags
        self.uv_sets, self.tangent_sets = uv_sets, tangent_sets
        self.world = clean_world(self.world, warn)
        self.suns = clean_suns(list(self.suns), warn)
        cam = self.camera
        if not np.isfinite(np.asarray(cam.matrix_world, np.float64)).all():
            raise SceneError("camera matrix is not finite")
        if cam.type not in ("PERSP", "ORTHO"):
            raise SceneError(f"camera type {cam.type!r} is not supported (PERSP or ORTHO)")
        if cam.width < 1 or cam.height < 1:
            raise SceneError("resolution must be at least 1x1")
        return self


def _per_triangle(value, name: str, shape: tuple, dtype) -> Optional[np.ndarray]:
    """An optional per-triangle array as `dtype`, or SceneError when its shape is wrong."""
    if value is None:
        return None
    a = np.asarray(value, dtype)
    if a.shape != shape:
        raise SceneError(f"{name} must have shape {shape}, got {a.shape}")
    return a


def material_row(mats: Materials, i: int) -> dict:
    return dict(name=mats.names[i], kind=int(mats.kind[i]), base_color=tuple(mats.base_color[i]),
                roughness=float(mats.roughness[i]), metallic=float(mats.metallic[i]),
                ior=float(mats.ior[i]), graphs=dict(mats.graphs[i]),
                emission=tuple(float(x) for x in mats.emission[i]),
                alpha=float(mats.alpha[i]), pass_index=int(mats.pass_index[i]))


def clean_world(world: World, warn) -> World:
    """Make the environment safe to sample: finite, non-negative radiance."""
    if not np.isfinite(world.strength) or world.strength < 0:
        warn(f"world {world.name!r}: strength {world.strength} replaced by 0")
        world.strength = 0.0
    world.color = np.clip(np.nan_to_num(np.asarray(world.color, np.float32)[:3], nan=0.0,
                                        posinf=0.0), 0.0, None)
    for field, what in (("image", "environment"), ("camera_image", "camera-view")):
        img = getattr(world, field)
        if img is None:
            continue
        img = np.asarray(img, np.float32)
        if img.ndim == 2:
            img = img[..., None]
        if img.shape[2] == 1:
            img = np.repeat(img, 3, axis=2)
        img = img[..., :3]
        bad = ~np.isfinite(img) | (img < 0)
        if bad.any():
            warn(f"world {world.name!r}: {int(bad.any(axis=2).sum())} NaN/Inf/negative "
                 f"{what} pixels set to 0")
            img = np.where(bad, 0.0, img).astype(np.float32)
        setattr(world, field, np.ascontiguousarray(img))
    if world.camera_image is not None and world.image is None:
        world.camera_image = None           # a constant world has no image to pair with
    world.camera_bands = tuple(_clean_band(b, world, warn) for b in world.camera_bands
                               if world.image is not None)
    return world


def _clean_band(band: FineBand, world: World, warn) -> FineBand:
    """`band` with finite, non-negative pixels; a band that is not one raises SceneError."""
    img = np.asarray(band.image, np.float32)
    if (img.ndim != 3 or img.shape[0] < 1 or img.shape[2] != 3
            or not 0.0 <= band.v_min < band.v_max <= 1.0):
        raise SceneError(f"world {world.name!r}: a fine band of shape {img.shape} over v "
                         f"{band.v_min}..{band.v_max}")
    bad = ~np.isfinite(img) | (img < 0)
    if bad.any():
        warn(f"world {world.name!r}: {int(bad.any(axis=2).sum())} NaN/Inf/negative "
             "fine-band pixels set to 0")
        img = np.where(bad, 0.0, img).astype(np.float32)
    return FineBand(float(band.v_min), float(band.v_max), np.ascontiguousarray(img))
