"""Material inputs that vary over a surface: small node graphs evaluated per shading point.

The exporter turns what feeds a BSDF's Base Color, Roughness, Metallic, Specular IOR
Level, Alpha or Normal (an image or procedural texture, and the colour and maths nodes
artists put between it and the shader) into a tree of these nodes; `evaluate` runs it
over a batch of points, vectorised, with Cycles' formulas (kernel/svm). A colour is
(n, 3), a value (n,); a colour read as a value is its luminance (Cycles' rgb_to_gray,
Rec.709 scene linear), a value read as a colour is grey.

`MaterialInputs.apply` writes the results into the per-point SurfaceParams.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .color import luminance
from .frames import frame_from_normal, valid_specular_normal
from .ior import ior_with_specular_level
from .texture import as_vectors, mapped_vectors

MIX_BLENDS = ("MIX", "ADD", "MULTIPLY", "SUBTRACT", "SCREEN", "DIVIDE", "DIFFERENCE",
              "DARKEN", "LIGHTEN", "OVERLAY")
MATH_OPS = ("ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "POWER", "MINIMUM", "MAXIMUM",
            "ABSOLUTE", "LESS_THAN", "GREATER_THAN", "MULTIPLY_ADD", "SQRT", "ONE_MINUS")


def as_color(x: np.ndarray) -> np.ndarray:
    return x if x.ndim == 2 else np.repeat(x[:, None], 3, axis=1)


def as_value(x: np.ndarray) -> np.ndarray:
    return x if x.ndim == 1 else luminance(x.astype(np.float64))


@dataclasses.dataclass
class Context:
    uv: np.ndarray                  # (n, 2) float64, the render UV map at the points
    textures: list                  # the scene's textures (core/texture.py, procedural.py)
    # {name: (n, 2)} other UV maps at the points, for textures that read one (uv_map)
    uv_sets: dict = dataclasses.field(default_factory=dict)
    # (n, 3) the Texture Coordinate node's Object and Generated vectors, where known,
    # and the Geometry node's Position (world space)
    object_coords: np.ndarray | None = None
    generated: np.ndarray | None = None
    position: np.ndarray | None = None
    # for bump (world space): the surface gradients of the render UV map's u and v (on a
    # mesh without UVs, an orthonormal tangent pair standing in for them)
    grad_u: np.ndarray | None = None
    grad_v: np.ndarray | None = None
    # (n, 3) d(Generated)/d(Object): 1 / (2 x the texture space's size), where known
    generated_scale: np.ndarray | None = None
    # (n, 3, 3) world-to-object linear parts: an object-space normal n goes to M^T n
    world_to_object: np.ndarray | None = None
    # for normal maps (world space): {UV map name ("" the render one): (tangent (n, 3),
    # the bitangent's sign (n,))}, interpolated, unnormalised, as Cycles reads them
    tangents: dict = dataclasses.field(default_factory=dict)
    normal: np.ndarray | None = None        # (n, 3) the smooth normal
    geometric_normal: np.ndarray | None = None  # (n, 3) unit, on the shading normal's side
    shading_normal: np.ndarray | None = None  # (n, 3) unit, toward the viewer
    # {(texture, output): values} read at these points: the graphs of one material share
    # a texture's outputs (a noise on colour, roughness and bump is evaluated once)
    memo: dict = dataclasses.field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.uv.shape[0]

    def coordinates(self, kind: str, uv_map: str = "") -> np.ndarray:
        """Object, Generated or Position coordinates (n, 3) where known, else a UV map
        (n, 2): the one named, or the render one."""
        known = {"Object": self.object_coords, "Generated": self.generated,
                 "Position": self.position}.get(kind)
        if known is not None:
            return known
        return self.uv_sets[uv_map] if uv_map and uv_map in self.uv_sets else self.uv

    def uv_of(self, texture) -> np.ndarray:
        """The vectors `texture` reads at the points (its coordinates and UV map)."""
        return self.coordinates(getattr(texture, "coordinates", "UV"),
                                getattr(texture, "uv_map", ""))


def constant_value(graph) -> np.ndarray:
    """The value (1,) or colour (3,) of a graph that reads no texture (its nodes folded)."""
    return np.ravel(np.asarray(graph.evaluate(Context(np.zeros((1, 2)), []))[0], np.float64))


def values_of(x, ctx: Context) -> np.ndarray:
    """(n,) a value input at the points: a number shared by all, or a graph's values."""
    if isinstance(x, (int, float)):
        return np.full(ctx.n, float(x))
    return as_value(x.evaluate(ctx))


@dataclasses.dataclass
class Constant:
    value: tuple                    # 1 value or an RGB triple

    def evaluate(self, ctx: Context) -> np.ndarray:
        v = np.asarray(self.value, np.float64).reshape(-1)
        return np.full(ctx.n, v[0]) if v.size == 1 else np.tile(v[:3], (ctx.n, 1))


@dataclasses.dataclass
class Texture:
    """An output of one of the scene's textures: an image's Color or Alpha, or a
    procedural texture's (core/procedural.py) Color or Fac. `vector`: a graph of the
    vectors it reads (a noise-distorted UV, vector maths), or None for the texture's own
    coordinates."""
    texture: int                    # index into the scene's textures
    output: str = "Color"           # or "Alpha", "Fac"
    vector: object = None

    def evaluate(self, ctx: Context) -> np.ndarray:
        key = (self.texture, self.output, None if self.vector is None else id(self.vector))
        if key not in ctx.memo:
            tex = ctx.textures[self.texture]
            vectors = ctx.uv_of(tex) if self.vector is None else as_color(
                self.vector.evaluate(ctx))
            outputs = getattr(tex, "lookup_outputs", None)   # both from one evaluation
            if outputs is not None and self.output in ("Fac", "Color"):
                for output, values in outputs(vectors).items():
                    ctx.memo[(self.texture, output) + key[2:]] = values.astype(np.float64)
                return ctx.memo[key]
            if self.output == "Alpha":
                values = tex.lookup_alpha(vectors)
            elif self.output == "Fac":
                values = tex.lookup_value(vectors)
            else:
                values = tex.lookup(vectors)
            ctx.memo[key] = values.astype(np.float64)   # (never changed in place)
        return ctx.memo[key]


@dataclasses.dataclass
class Coordinates:
    """A Texture Coordinate, UV Map or Geometry output as a vector (n, 3): UV (u, v, 0)
    of the render map or a named one, Object, Generated, or Position (world)."""
    kind: str = "UV"
    uv_map: str = ""

    def evaluate(self, ctx: Context) -> np.ndarray:
        return as_vectors(ctx.coordinates(self.kind, self.uv_map))


@dataclasses.dataclass
class MappingVector:
    """The Mapping node (Cycles' svm_mapping): POINT R (v s) + L, TEXTURE its inverse,
    VECTOR R (v s), NORMAL normalize(R (v / s)); R from the Euler rotation."""
    vector: object
    kind: str = "POINT"
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    scale: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))
    location: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))

    def evaluate(self, ctx: Context) -> np.ndarray:
        v = as_color(self.vector.evaluate(ctx))
        r = np.asarray(self.rotation, np.float64)
        scale = np.asarray(self.scale, np.float64)
        inverse = np.where(scale != 0, 1.0 / np.where(scale != 0, scale, 1.0), 0.0)
        if self.kind == "TEXTURE":          # (Cycles' safe_divide: 0 for a 0 scale)
            return ((v - self.location) @ r) * inverse
        if self.kind == "NORMAL":
            return _unit((v * inverse) @ r.T, np.zeros_like(v))
        return mapped_vectors(v, r, scale, self.location if self.kind == "POINT" else 0.0)


VECTOR_OPS = ("ADD", "SUBTRACT", "MULTIPLY", "DIVIDE", "SCALE", "NORMALIZE", "ABSOLUTE",
              "MINIMUM", "MAXIMUM", "FLOOR", "FRACTION", "SINE", "COSINE", "MULTIPLY_ADD",
              "LENGTH", "DOT_PRODUCT", "DISTANCE")      # (the last three give a value)


@dataclasses.dataclass
class VectorMath:
    """Vector Math's vector operations (Cycles' svm_vector_math)."""
    op: str
    a: object
    b: object
    c: object
    scale: float = 1.0

    def evaluate(self, ctx: Context) -> np.ndarray:
        a = as_color(self.a.evaluate(ctx))
        b, c = as_color(self.b.evaluate(ctx)), as_color(self.c.evaluate(ctx))
        op = self.op
        with np.errstate(divide="ignore", invalid="ignore"):
            if op == "DIVIDE":          # Cycles' safe_divide: 0 where b is 0
                return np.where(b != 0, a / np.where(b != 0, b, 1.0), 0.0)
            if op == "LENGTH":
                return np.sqrt((a * a).sum(-1))
            if op == "DOT_PRODUCT":
                return (a * b).sum(-1)
            if op == "DISTANCE":
                return np.sqrt(((a - b) ** 2).sum(-1))
            return {"ADD": lambda: a + b, "SUBTRACT": lambda: a - b,
                    "MULTIPLY": lambda: a * b, "SCALE": lambda: a * self.scale,
                    "NORMALIZE": lambda: _unit(a, np.zeros_like(a)),
                    "ABSOLUTE": lambda: np.abs(a), "MINIMUM": lambda: np.minimum(a, b),
                    "MAXIMUM": lambda: np.maximum(a, b), "FLOOR": lambda: np.floor(a),
                    "FRACTION": lambda: a - np.floor(a), "SINE": lambda: np.sin(a),
                    "COSINE": lambda: np.cos(a), "MULTIPLY_ADD": lambda: a * b + c}[op]()


@dataclasses.dataclass
class SeparateXYZ:
    vector: object
    axis: int                       # 0, 1, 2 for X, Y, Z

    def evaluate(self, ctx: Context) -> np.ndarray:
        return as_color(self.vector.evaluate(ctx))[:, self.axis]


@dataclasses.dataclass
class CombineXYZ:
    x: object
    y: object
    z: object

    def evaluate(self, ctx: Context) -> np.ndarray:
        return np.stack([as_value(c.evaluate(ctx)) for c in (self.x, self.y, self.z)], axis=-1)


@dataclasses.dataclass
class Mix:
    """Mix (colour) and the legacy MixRGB: svm_mix_* of Cycles' color_util.h."""
    blend: str
    factor: object
    a: object
    b: object
    clamp_factor: bool = True
    clamp_result: bool = False

    def evaluate(self, ctx: Context) -> np.ndarray:
        t = as_value(self.factor.evaluate(ctx))
        if self.clamp_factor:
            t = np.clip(t, 0.0, 1.0)
        t = t[:, None]
        a, b = as_color(self.a.evaluate(ctx)), as_color(self.b.evaluate(ctx))
        m = self.blend
        if m == "MIX":
            out = a + t * (b - a)
        elif m == "ADD":
            out = a + t * b
        elif m == "MULTIPLY":
            out = a * (1.0 - t + t * b)
        elif m == "SUBTRACT":
            out = a - t * b
        elif m == "SCREEN":
            out = 1.0 - (1.0 - t + t * (1.0 - b)) * (1.0 - a)
        elif m == "DIVIDE":
            safe = np.where(b != 0.0, b, 1.0)
            out = np.where(b != 0.0, (1.0 - t) * a + t * a / safe, a)
        elif m == "DIFFERENCE":
            out = a + t * (np.abs(a - b) - a)
        elif m == "DARKEN":
            out = a + t * (np.minimum(a, b) - a)
        elif m == "LIGHTEN":
            out = a + t * (np.maximum(a, b) - a)
        elif m == "OVERLAY":
            low = a * (1.0 - t + 2.0 * t * b)
            high = 1.0 - (1.0 - t + 2.0 * t * (1.0 - b)) * (1.0 - a)
            out = np.where(a < 0.5, low, high)
        else:
            raise ValueError(f"mix blend {m!r}")
        return np.clip(out, 0.0, 1.0) if self.clamp_result else out


@dataclasses.dataclass
class MixValue:
    """Mix of data type Float, or (`vector`) Vector with a uniform factor: a + t (b - a)."""
    factor: object
    a: object
    b: object
    clamp_factor: bool = True
    vector: bool = False

    def evaluate(self, ctx: Context) -> np.ndarray:
        t = as_value(self.factor.evaluate(ctx))
        if self.clamp_factor:
            t = np.clip(t, 0.0, 1.0)
        read = as_color if self.vector else as_value
        a, b = read(self.a.evaluate(ctx)), read(self.b.evaluate(ctx))
        return a + (t[:, None] if self.vector else t) * (b - a)


@dataclasses.dataclass
class Invert:
    factor: object
    color: object

    def evaluate(self, ctx: Context) -> np.ndarray:
        t = np.clip(as_value(self.factor.evaluate(ctx)), 0.0, 1.0)[:, None]
        c = as_color(self.color.evaluate(ctx))
        return c + t * ((1.0 - c) - c)


@dataclasses.dataclass
class Gamma:
    color: object
    gamma: object

    def evaluate(self, ctx: Context) -> np.ndarray:
        c = as_color(self.color.evaluate(ctx))
        g = as_value(self.gamma.evaluate(ctx))[:, None]
        with np.errstate(all="ignore"):
            p = np.power(np.where(c > 0.0, c, 1.0), g)
        return np.where(c > 0.0, p, c)


@dataclasses.dataclass
class BrightContrast:
    color: object
    bright: object
    contrast: object

    def evaluate(self, ctx: Context) -> np.ndarray:
        c = as_color(self.color.evaluate(ctx))
        bright = as_value(self.bright.evaluate(ctx))[:, None]
        contrast = as_value(self.contrast.evaluate(ctx))[:, None]
        return np.maximum((1.0 + contrast) * c + (bright - 0.5 * contrast), 0.0)


@dataclasses.dataclass
class HueSaturationValue:
    """Hue/Saturation/Value, Cycles' svm_node_hsv."""
    hue: object
    saturation: object
    value: object
    factor: object
    color: object

    def evaluate(self, ctx: Context) -> np.ndarray:
        c = as_color(self.color.evaluate(ctx))
        h, s, v = _rgb_to_hsv(c)
        h = np.mod(h + as_value(self.hue.evaluate(ctx)) + 0.5, 1.0)
        s = np.clip(s * as_value(self.saturation.evaluate(ctx)), 0.0, 1.0)
        v = v * as_value(self.value.evaluate(ctx))
        t = as_value(self.factor.evaluate(ctx))[:, None]
        out = t * _hsv_to_rgb(h, s, v) + (1.0 - t) * c
        return np.maximum(out, 0.0)


def _rgb_to_hsv(c: np.ndarray):
    cmax, cmin = c.max(axis=1), c.min(axis=1)
    delta = cmax - cmin
    s = np.where(cmax != 0.0, delta / np.where(cmax != 0.0, cmax, 1.0), 0.0)
    safe = np.where(delta != 0.0, delta, 1.0)
    d = (cmax[:, None] - c) / safe[:, None]
    h = np.where(c[:, 0] == cmax, d[:, 2] - d[:, 1],
                 np.where(c[:, 1] == cmax, 2.0 + d[:, 0] - d[:, 2], 4.0 + d[:, 1] - d[:, 0]))
    h = h / 6.0
    h = np.where(h < 0.0, h + 1.0, h)
    return np.where(s != 0.0, h, 0.0), s, cmax


def _hsv_to_rgb(h: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    h6 = np.where(h == 1.0, 0.0, h) * 6.0
    i = np.floor(h6)
    f = h6 - i
    p, q, t = v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f))
    choices = [np.stack(x, axis=-1) for x in ((v, t, p), (q, v, p), (p, v, t), (p, q, v),
                                              (t, p, v), (v, p, q))]
    k = np.clip(i, 0, 5).astype(np.int64)
    rgb = np.choose(k[:, None], choices)
    return np.where((s != 0.0)[:, None], rgb, np.stack([v, v, v], axis=-1))


@dataclasses.dataclass
class Math:
    op: str
    a: object
    b: object
    c: object = None                # MULTIPLY_ADD's addend
    clamp: bool = False

    def evaluate(self, ctx: Context) -> np.ndarray:
        a, b = as_value(self.a.evaluate(ctx)), as_value(self.b.evaluate(ctx))
        op = self.op
        with np.errstate(all="ignore"):
            if op == "ADD":
                out = a + b
            elif op == "SUBTRACT":
                out = a - b
            elif op == "MULTIPLY":
                out = a * b
            elif op == "DIVIDE":                     # Cycles' safe_divide
                out = np.where(b != 0.0, a / np.where(b != 0.0, b, 1.0), 0.0)
            elif op == "POWER":                      # Cycles' safe_powf
                neg_ok = (a >= 0.0) | (b == np.round(b))
                out = np.where(neg_ok, np.power(np.abs(a), b)
                               * np.where((a < 0) & (np.mod(b, 2) == 1), -1.0, 1.0), 0.0)
            elif op == "MINIMUM":
                out = np.minimum(a, b)
            elif op == "MAXIMUM":
                out = np.maximum(a, b)
            elif op == "ABSOLUTE":
                out = np.abs(a)
            elif op == "LESS_THAN":
                out = (a < b).astype(np.float64)
            elif op == "GREATER_THAN":
                out = (a > b).astype(np.float64)
            elif op == "MULTIPLY_ADD":
                out = a * b + as_value(self.c.evaluate(ctx))
            elif op == "SQRT":                       # safe_sqrtf
                out = np.where(a > 0.0, np.sqrt(np.maximum(a, 0.0)), 0.0)
            elif op == "ONE_MINUS":
                out = 1.0 - a
            else:
                raise ValueError(f"math operation {op!r}")
        out = np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0)
        return np.clip(out, 0.0, 1.0) if self.clamp else out


@dataclasses.dataclass
class MapRange:
    """Map Range, Float, Linear."""
    value: object
    from_min: float
    from_max: float
    to_min: float
    to_max: float
    clamp: bool = True

    def evaluate(self, ctx: Context) -> np.ndarray:
        v = as_value(self.value.evaluate(ctx))
        span = self.from_max - self.from_min
        if span == 0.0:
            return np.zeros(ctx.n)
        out = self.to_min + (v - self.from_min) / span * (self.to_max - self.to_min)
        if self.clamp:
            lo, hi = sorted((self.to_min, self.to_max))
            out = np.clip(out, lo, hi)
        return out


@dataclasses.dataclass
class ColorRamp:
    """A colour ramp as Cycles reads it: a table of the ramp at `table.shape[0]` evenly
    spaced positions (Blender evaluates it), read linearly (or by nearest entry for the
    Constant interpolation) at the factor clamped to [0, 1]."""
    factor: object
    table: np.ndarray               # (k, 3) RGB
    interpolate: bool = True

    def evaluate(self, ctx: Context) -> np.ndarray:
        f = np.clip(np.nan_to_num(as_value(self.factor.evaluate(ctx))), 0.0, 1.0)
        k = self.table.shape[0]
        x = f * (k - 1)
        if not self.interpolate:
            return self.table[np.clip(np.floor(x + 0.5).astype(np.int64), 0, k - 1)]
        i = np.clip(np.floor(x).astype(np.int64), 0, k - 1)
        j = np.minimum(i + 1, k - 1)
        t = (x - i)[:, None]
        return (1.0 - t) * self.table[i] + t * self.table[j]


@dataclasses.dataclass
class ToValue:
    """A colour read as a value (RGB to BW, or a colour socket into a value one)."""
    color: object

    def evaluate(self, ctx: Context) -> np.ndarray:
        return as_value(self.color.evaluate(ctx))


@dataclasses.dataclass
class NormalMap:
    """Normal Map, Cycles' svm_node_normal_map. Tangent space: the colour's 2c - 1, its
    x and y scaled by Strength (z toward 1 below strength 1), in the (tangent,
    sign * normal x tangent, normal) frame. Object and World space: 2c - 1 itself (the
    Blender variants negate y and z), an object's turned into the world as normals are,
    then mixed with the shading normal by Strength (a number, or a graph read per point)."""
    color: object
    strength: object = 1.0
    space: str = "TANGENT"     # or OBJECT, WORLD, BLENDER_OBJECT, BLENDER_WORLD
    uv_map: str = ""           # tangent space: whose tangents ("" the render UV map's)

    def evaluate(self, ctx: Context) -> np.ndarray:
        if self.space != "TANGENT":
            return self._object_or_world(ctx)
        if self.uv_map not in ctx.tangents:     # no such UV map: no tangents to map in
            return ctx.shading_normal
        c = 2.0 * as_color(self.color.evaluate(ctx)) - 1.0
        s = np.maximum(values_of(self.strength, ctx), 0.0)
        c = np.stack([c[:, 0] * s, c[:, 1] * s, 1.0 + (c[:, 2] - 1.0) * np.minimum(s, 1.0)],
                     axis=-1)
        (t, sign), n = ctx.tangents[self.uv_map], ctx.normal
        b = sign[:, None] * np.cross(n, t)
        normal = _unit(c[:, 0:1] * t + c[:, 1:2] * b + c[:, 2:3] * n, ctx.shading_normal)
        return normal * _facing(ctx)

    def _object_or_world(self, ctx: Context) -> np.ndarray:
        c = 2.0 * as_color(self.color.evaluate(ctx)) - 1.0
        if self.space.startswith("BLENDER_"):
            c[:, 1:] *= -1.0
        if self.space.endswith("OBJECT"):
            if ctx.world_to_object is None:
                return ctx.shading_normal
            c = np.einsum("nji,nj->ni", ctx.world_to_object, c)
        s = ctx.shading_normal
        normal = _unit(c, s) * _facing(ctx)
        strength = np.maximum(values_of(self.strength, ctx), 0.0)[:, None]
        return np.where(strength != 1.0, _unit(s + (normal - s) * strength, s), normal)


def _facing(ctx: Context) -> np.ndarray:
    """(n, 1) -1 on back faces, else 1: the points' shading normals face the viewer (a
    back face's was turned), so a normal map's normal must turn with them."""
    if ctx.normal is None:
        return np.ones((ctx.shading_normal.shape[0], 1))
    return np.where((ctx.normal * ctx.shading_normal).sum(-1) < 0, -1.0, 1.0)[:, None]


@dataclasses.dataclass
class Bump:
    """Bump, Cycles' svm_node_set_bump: the height at the hit and a filter width along
    each ray differential, |det| N - Distance sign(det) (the differences' surface
    gradient, built from the differentials crossed with N). For a height smooth at that
    scale the differentials cancel, leaving N' = normalize(N - Distance g'), where g is
    the height's gradient in the surface (its UV derivatives, by central differences,
    through the UV map's surface gradients) and g' = g - (g.N)/(Ng.N) Ng its projection
    along the geometric normal Ng onto N's plane (g itself where N is Ng); then mixed
    with N by Strength. N is the Normal input (another Normal Map or Bump) or the
    shading normal. Invert negates Distance, and so does an N facing away from Ng.
    Strength and Distance are numbers or graphs read at the point itself. A UV step
    moves the point on the surface too (along the UVs' dual tangents), so that heights
    on Object or Generated coordinates (procedural textures) bump as well."""
    height: object
    strength: object = 1.0
    distance: object = 1.0
    invert: bool = False
    normal: object = None           # the graph of the Normal input, or None
    STEP = 1e-4                     # UV step of the differences

    def evaluate(self, ctx: Context) -> np.ndarray:
        n = ctx.shading_normal if self.normal is None else self.normal.evaluate(ctx)
        if ctx.grad_u is None:
            return n

        along_u, along_v = _dual_tangents(ctx.grad_u, ctx.grad_v)

        def height(du: float, dv: float) -> np.ndarray:
            moved = dataclasses.replace(ctx, uv=ctx.uv + np.array([du, dv]), memo={})
            world_step = du * along_u + dv * along_v
            if ctx.position is not None:
                moved.position = ctx.position + world_step
            if ctx.object_coords is not None and ctx.world_to_object is not None:
                step = np.einsum("nij,nj->ni", ctx.world_to_object, world_step)
                moved.object_coords = ctx.object_coords + step
                if ctx.generated is not None and ctx.generated_scale is not None:
                    moved.generated = ctx.generated + step * ctx.generated_scale
            return as_value(self.height.evaluate(moved))
        # forward differences, as Cycles' (its centre read once for all the graphs)
        h = self.STEP
        centre = as_value(self.height.evaluate(ctx))
        dh_du = (height(h, 0.0) - centre) / h
        dh_dv = (height(0.0, h) - centre) / h
        grad = np.nan_to_num(dh_du[:, None] * ctx.grad_u + dh_dv[:, None] * ctx.grad_v)
        if ctx.geometric_normal is not None:
            ng = ctx.geometric_normal
            cos_n = (ng * n).sum(-1)
            along = np.divide((grad * n).sum(-1), cos_n, out=np.zeros_like(cos_n),
                              where=np.abs(cos_n) > 1e-6)
            # sign(det): an N facing away from Ng turns the bump around
            grad = (grad - along[:, None] * ng) * np.where(cos_n < 0, -1.0, 1.0)[:, None]
        distance = values_of(self.distance, ctx)[:, None] * (-1.0 if self.invert else 1.0)
        bent = _unit(n - distance * grad, n)
        s = np.maximum(values_of(self.strength, ctx), 0.0)[:, None]
        return _unit(s * bent + (1.0 - s) * n, n)


def _dual_tangents(grad_u: np.ndarray, grad_v: np.ndarray):
    """The surface vectors (n, 3) along which u alone and v alone change by 1: the dual
    basis of the two gradients in their plane (0 where they are parallel)."""
    a, b, c = (grad_u * grad_u).sum(-1), (grad_u * grad_v).sum(-1), (grad_v * grad_v).sum(-1)
    det = a * c - b * b
    ok = det > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    return ((c[:, None] * grad_u - b[:, None] * grad_v) * inv,
            (a[:, None] * grad_v - b[:, None] * grad_u) * inv)


def bump_gradients(scene, tri: np.ndarray, ng: np.ndarray):
    """What a Bump steps along at points on triangles `tri`: the render UV map's surface
    gradients, and where a triangle has no UV area (or the mesh no UVs) an orthonormal
    tangent pair of the plane of ng, so that a height on 3D coordinates still bumps."""
    t, b = frame_from_normal(ng)
    if scene.uvs is None:
        return t, b
    gu, gv = uv_gradients(scene.positions.take(tri, axis=0), scene.uvs.take(tri, axis=0))
    flat = ~((gu != 0).any(-1) | (gv != 0).any(-1))[:, None]
    return np.where(flat, t, gu), np.where(flat, b, gv)


def uv_gradients(corners: np.ndarray, uvs: np.ndarray):
    """The surface gradients (n, 3) of u and of v over triangles with corner positions
    (n, 3, 3) and UVs (n, 3, 2): the vectors in each triangle's plane whose dot with an
    edge is the UV change along it (0 for a triangle without UV area)."""
    p = corners.astype(np.float64)
    q = uvs.astype(np.float64)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    a, b, c = (e1 * e1).sum(-1), (e1 * e2).sum(-1), (e2 * e2).sum(-1)
    det = a * c - b * b
    ok = det > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)

    def gradient(f1, f2):        # [e1 e2] G^-1 [f1 f2]^T, with G the edges' Gram matrix
        x = (c * f1 - b * f2) * inv
        y = (a * f2 - b * f1) * inv
        return x[:, None] * e1 + y[:, None] * e2
    return gradient(d1[:, 0], d2[:, 0]), gradient(d1[:, 1], d2[:, 1])


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    length = np.sqrt((v * v).sum(-1, keepdims=True))
    ok = np.isfinite(length) & (length > 1e-12)
    return np.where(ok, v / np.where(ok, length, 1.0), fallback)


def interpolated(w: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Barycentric interpolation: w (m, 3), corners (m, 3, k) -> (m, k) float64."""
    c = corners.astype(np.float64)
    return w[:, 0:1] * c[:, 0] + w[:, 1:2] * c[:, 1] + w[:, 2:3] * c[:, 2]


def contains(node, test) -> bool:
    """Whether `test` holds for the graph's node or any node under it."""
    return test(node) or any(contains(v, test) for v in vars(node).values()
                             if dataclasses.is_dataclass(v))


def tangent_maps(node) -> set:
    """The UV maps ("" the render one) whose tangents the graph's tangent-space Normal
    Maps read."""
    if isinstance(node, NormalMap) and node.space == "TANGENT":
        return {node.uv_map} | tangent_maps(node.color)
    return set().union(*(tangent_maps(v) for v in vars(node).values()
                         if dataclasses.is_dataclass(v)))


def texture_indices(node) -> list:
    """The scene textures a graph reads."""
    if isinstance(node, Texture):
        return [node.texture]
    return [t for v in vars(node).values() if dataclasses.is_dataclass(v)
            for t in texture_indices(v)]


def reads_position(graphs, textures: list) -> bool:
    """Whether any of the graphs reads the world Position (a texture on it, or a vector
    graph's Coordinates)."""
    def test(g):
        return ((isinstance(g, Coordinates) and g.kind == "Position")
                or (isinstance(g, Texture)
                    and getattr(textures[g.texture], "coordinates", "") == "Position"))
    return any(contains(g, test) for g in graphs)


def point_context(scene, w: np.ndarray, tri: np.ndarray, textures: list,
                  position: bool = True) -> "Context":
    """The Context of points with barycentrics w (n, 3) on triangles tri: their render UV
    (0, 0 without a UV map), the named UV maps, and, when the scene keeps object frames,
    the Object (object-space position) and Generated (its texture space mapped to
    [0, 1]^3) coordinates; with `position`, the world position."""
    uv = (np.zeros((tri.size, 2)) if scene.uvs is None
          else interpolated(w, scene.uvs.take(tri, axis=0)))
    uv_sets = {name: interpolated(w, v.take(tri, axis=0))
               for name, v in (scene.uv_sets or {}).items()}
    ctx = Context(uv, textures, uv_sets)
    frames = scene.object_to_local is not None and scene.object_ids is not None
    world = (interpolated(w, scene.positions.take(tri, axis=0)) if position or frames
             else None)
    ctx.position = world if position else None
    if frames:
        obj = scene.object_ids[tri]
        m = scene.object_to_local[obj]
        ctx.world_to_object = m[:, :, :3]
        ctx.object_coords = np.einsum("nij,nj->ni", m[:, :, :3], world) + m[:, :, 3]
        location, size = scene.object_texspace[obj, 0], scene.object_texspace[obj, 1]
        size = np.where(size != 0, size, 1.0)
        ctx.generated_scale = 1.0 / (2.0 * size)
        ctx.generated = (ctx.object_coords - location + size) * ctx.generated_scale
    return ctx


class MaterialInputs:
    """Per material, the graphs of its varying inputs ({} for a constant material)."""

    def __init__(self, graphs: list, textures: list):
        self.graphs, self.textures = graphs, textures

    @property
    def any(self) -> bool:
        return any(self.graphs)

    def apply(self, params, material_of: np.ndarray, triangles: np.ndarray, bary: np.ndarray,
              scene, ns: np.ndarray, ng: np.ndarray, wo: np.ndarray) -> np.ndarray:
        """Overwrite params' base_color / roughness / metallic / ior (arrays over the points)
        where the points' materials (material_of, (n,)) have graphs; return the shading
        normals (n, 3), bent where a normal map says (and, for a specular lobe, raised so
        that the view's reflection leaves the surface, as Cycles' Bump Map Correction
        does; a Principled diffuse lobe then shares that normal). UV (0, 0) without a UV
        map."""
        out_ns = ns
        for mat in np.unique(material_of):
            graphs = self.graphs[int(mat)] if int(mat) < len(self.graphs) else None
            if not graphs:
                continue
            sel = np.flatnonzero(material_of == mat)
            w, tri = bary.take(sel, axis=0), triangles[sel]
            ctx = point_context(scene, w, tri, self.textures,
                                reads_position(graphs.values(), self.textures))
            for name, node in graphs.items():
                if name in ("normal", "alpha"):     # alpha: core/cutouts.py
                    continue
                value = node.evaluate(ctx)
                if name == "base_color":
                    params.base_color[sel] = np.maximum(np.nan_to_num(as_color(value)), 0.0)
                elif name == "specular_level":      # the material's IOR at this level
                    params.ior[sel] = ior_with_specular_level(params.ior[sel],
                                                              np.nan_to_num(as_value(value)))
                else:
                    getattr(params, name)[sel] = np.clip(np.nan_to_num(as_value(value)), 0.0, 1.0)
            if "normal" in graphs:
                # only what the graph reads: a tangent-space map its tangents, a Bump the
                # UV map's surface gradients
                normal_graph = graphs["normal"]
                for uv_map in tangent_maps(normal_graph):
                    corners = (scene.tangents if uv_map == ""
                               else (scene.tangent_sets or {}).get(uv_map))
                    if corners is not None:
                        corners = corners.take(tri, axis=0)
                        ctx.tangents[uv_map] = (
                            interpolated(w, corners[..., :3]),
                            np.where(interpolated(w, corners[..., 3:])[:, 0] < 0, -1.0, 1.0))
                if contains(normal_graph, lambda g: isinstance(g, Bump)):
                    ctx.grad_u, ctx.grad_v = bump_gradients(scene, tri, ng[sel])
                ctx.normal = interpolated(w, scene.normals.take(tri, axis=0))
                ctx.geometric_normal = ng[sel]
                ctx.shading_normal = ns[sel]
                bent = normal_graph.evaluate(ctx)
                specular = np.asarray(params.take(sel).has_specular)
                if specular.any():
                    raised = valid_specular_normal(ng[sel], wo[sel], bent)
                    bent = np.where(specular[:, None], raised, bent)
                if out_ns is ns:
                    out_ns = np.array(ns)
                out_ns[sel] = bent
        return out_ns

    def roughness_samples(self, mat: int, surfaces=None, count: int = 4096) -> np.ndarray:
        """The material's roughness as its texture lays it on the surfaces that use it
        (`surfaces`: the core.scene.Scene; `count` points, area-weighted, from a fixed
        seed so that a scene always gives the same values), or, without them, over a
        grid of UVs in [0, 1]²; empty without a roughness graph. For the region plan's
        levels."""
        graphs = self.graphs[mat] if mat < len(self.graphs) else None
        if not graphs or "roughness" not in graphs:
            return np.zeros(0)
        graph = graphs["roughness"]
        tris = (np.zeros(0, np.int64) if surfaces is None
                else np.flatnonzero(np.asarray(surfaces.material_ids) == mat))
        if tris.size:
            p = surfaces.positions[tris].astype(np.float64)
            area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
            rng = np.random.default_rng(0)
            weights = area / area.sum() if area.sum() > 0 else None
            tri = rng.choice(tris, size=count, p=weights)
            r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
            w = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=-1)
            ctx = point_context(surfaces, w, tri, self.textures)
        else:
            side = int(np.sqrt(count))
            g = (np.arange(side) + 0.5) / side
            ctx = Context(np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2), self.textures)
        return np.clip(np.nan_to_num(as_value(graph.evaluate(ctx))), 0.0, 1.0)
