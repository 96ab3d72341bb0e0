"""Reflection models of Tessera's three material kinds, matched to Cycles (Blender 5.0).

Every shading point is one generic model, with no per-kind code paths:

    f cos = diffuse_rgb * cos_l / pi  +  F(v.h) * D(h) G2(v, l) / (4 cos_v)

Diffuse BSDF sets only `diffuse_rgb`; Glossy BSDF (GGX) only the GGX lobe with
F = colour; Principled BSDF both lobes, with F = (1 - metallic) F_dielectric(ior)
+ metallic F_schlick(base colour). Both Principled specular closures share alpha,
normal and sampling, so summing their Fresnel terms is exact. Directions: `wo` is
toward the viewer (Cycles' `wi`), `wi` toward the light (Cycles' `wo`).

Cycles facts used (files in intern/cycles/kernel of Blender 5.0):
- closure/bsdf_diffuse.h: Lambert eval = max(cos_l, 0)/pi, cosine sampling. Its eval
  does not test the view side, so neither do we (DIFFUSE_ACCEPTS_BACKFACING_VIEW).
- svm/closure.h: Glossy: alpha = saturate(roughness)^2, colour is the closure weight,
  Fresnel NONE (distribution GGX). Principled: alpha = roughness^2; metallic closure
  (weight metallic, if metallic > 1e-5) uses F82-tint with f0 = min(base colour, 1),
  which at the default Specular Tint (white) has B = 0, i.e. exactly Schlick; every
  other component is then scaled by (1 - metallic). The dielectric specular (exists if
  ior != 1) uses generalised Schlick with exponent -ior, which at IOR Level 0.5 and
  white tint is the exact dielectric Fresnel F(v.h, ior), floored at F0. The diffuse
  below it is weighted by closure_layering_weight = 1 - E_spec, where E_spec =
  mix(F0, 1, s(roughness, cos_v, sqrt((ior-1)/(ior+1)))) is read from Cycles' 16^3
  table ggx_gen_schlick_ior_s (trilinear, lookup_table.h).
- closure/bsdf_microfacet.h: D = a2 / (pi (1 - c^2 + a2 c^2)^2); Smith Lambda =
  (sqrt(1 + a2 tan^2) - 1)/2; G2 is the height-correlated 1/(1 + L_v + L_l) (not the
  separable G1 G1); eval = F D G2 / (4 cos_v) (cosine of the light included);
  pdf = D / (4 cos_v (1 + L_v)) from VNDF sampling (Heitz 2018). View below the
  shading normal gives nothing. alpha_x * alpha_y <= BSDF_ROUGHNESS_SQ_THRESH = 2e-10
  (svm/types.h; roughness <= 0.00376) is singular: a mirror about N, weight F(cos_v).
- Lobe choice is by Cycles' sample weights: average(closure weight * albedo estimate),
  where bsdf_microfacet_estimate_albedo assumes a microfacet albedo of 1 and uses the
  s tables (for the metallic closure ggx_gen_schlick_s read at z = 0.5, i.e. the mean
  of the Schlick-exponent 5.71 and 4.38 slices). We rebuild both tables on first use
  with our own stratified VNDF integration (same grid and parameterisation as
  app/cycles_precompute.cpp); they agree with Cycles' shipped tables
  (scene/shader.tables) to 5e-3 (mean 3e-4).

Differences to Cycles (to be measured against Cycles renders):
- Single-scatter GGX only. Blender 4+/5 defaults Glossy and Principled to Multiscatter
  GGX, which scales the lobe by 1 + (1 - E)/E (energy compensation) and, for
  Fresnel, a multi-bounce tint; scenes must use distribution 'GGX' to match.
- Our albedo tables are our own integration, not Cycles' numbers: the Principled
  diffuse layering weight 1 - E_spec can differ from Cycles' by up to ~5e-3.
- Lambert evaluates for a view below the shading normal, as Cycles does (the brief
  asked for 0 there; flip DIFFUSE_ACCEPTS_BACKFACING_VIEW to get that).
- Principled: no coat, sheen, transmission, subsurface, emission, alpha, thin film or
  anisotropy; white Specular Tint assumed (then F82-tint is plain Schlick and the
  dielectric Fresnel is exact). A Specular IOR Level other than 0.5 is Cycles' F0
  scaling, applied to the IOR at export (ior_with_specular_level). Diffuse Roughness 0 assumed
  (Lambert; Cycles uses Oren-Nayar above 0). ior < 1 is clamped to 1.
- Diffuse BSDF roughness is ignored (Cycles: Oren-Nayar when roughness > 1e-5).
- No geometric normal here: Cycles also rejects samples below Ng, bends specular
  normals with ensure_valid_specular_reflection (when Bump Map Correction is on) and
  applies the shadow-terminator/bump smoothing terms; those belong to the integrator.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from . import brdf_compiled, jit
from .frames import dot, frame_from_normal, reflect, safe_normalize, to_local, to_world
from .ior import f0_from_ior, ior_from_f0
from .scene import DIFFUSE, GLOSSY, PRINCIPLED

ROUGHNESS_SQ_THRESH = 2e-10   # Cycles BSDF_ROUGHNESS_SQ_THRESH on alpha_x * alpha_y
WEIGHT_CUTOFF = 1e-5          # Cycles CLOSURE_WEIGHT_CUTOFF (metallic closure threshold)
# Cycles' Lambert evaluates even when the view is below the shading normal (smooth
# normals at silhouettes); microfacet lobes never do.
DIFFUSE_ACCEPTS_BACKFACING_VIEW = True

_INV_PI = brdf_compiled.INV_PI
_COS_FLOOR = brdf_compiled.COS_FLOOR


@dataclasses.dataclass
class SurfaceParams:
    """Material inputs per shading point; arrays broadcast against each other."""
    kind: np.ndarray        # (...,) int: DIFFUSE / GLOSSY / PRINCIPLED
    base_color: np.ndarray  # (..., 3)
    roughness: np.ndarray   # (...,) Blender roughness in [0, 1]
    metallic: np.ndarray    # (...,)
    ior: np.ndarray         # (...,)

    @staticmethod
    def from_materials(materials, material_ids: np.ndarray) -> "SurfaceParams":
        ids = np.asarray(material_ids, np.int64)
        return SurfaceParams(kind=np.asarray(materials.kind)[ids],
                             base_color=np.asarray(materials.base_color)[ids],
                             roughness=np.asarray(materials.roughness)[ids],
                             metallic=np.asarray(materials.metallic)[ids],
                             ior=np.asarray(materials.ior)[ids])

    def expand(self, axis: int = -1) -> "SurfaceParams":
        """Insert a sample axis into every array ((N,) -> (N, 1), (N, 3) -> (N, 1, 3))."""
        def scalar(x):
            return np.expand_dims(np.asarray(x), axis)

        def color(x):
            return np.expand_dims(np.asarray(x), axis - 1 if axis < 0 else axis)
        return SurfaceParams(kind=scalar(self.kind), base_color=color(self.base_color),
                             roughness=scalar(self.roughness), metallic=scalar(self.metallic),
                             ior=scalar(self.ior))

    def take(self, index) -> "SurfaceParams":
        """Rows `index` (int array or slice) along the first axis of every per-point array.
        0-d scalars and a single (3,) colour are shared by all points and kept as they are."""
        def rows(x, shared_ndim):
            x = np.asarray(x)
            return x if x.ndim <= shared_ndim else x[index]
        return SurfaceParams(kind=rows(self.kind, 0), base_color=rows(self.base_color, 1),
                             roughness=rows(self.roughness, 0), metallic=rows(self.metallic, 0),
                             ior=rows(self.ior, 0))

    @property
    def alpha2(self) -> np.ndarray:
        """alpha_x * alpha_y = roughness^4 (Blender: alpha = roughness^2)."""
        r = np.clip(np.nan_to_num(np.asarray(self.roughness, np.float64)), 0.0, 1.0)
        return (r * r) ** 2

    @property
    def has_specular(self) -> np.ndarray:
        """Points with a GGX lobe (Glossy, or Principled with metal or ior != 1)."""
        kind = np.asarray(self.kind)
        m = np.nan_to_num(np.asarray(self.metallic, np.float64))
        principled_spec = (m > WEIGHT_CUTOFF) | (_ior(self) != 1.0)
        return (kind == GLOSSY) | ((kind == PRINCIPLED) & principled_spec)

    @property
    def is_delta(self) -> np.ndarray:
        """Points whose GGX lobe is a perfect mirror (Cycles' singular threshold)."""
        return self.has_specular & (self.alpha2 <= ROUGHNESS_SQ_THRESH)


def _ior(p: SurfaceParams) -> np.ndarray:
    # scenes clamp ior to >= 1; Cycles' ior < 1 (inverted Principled) is not supported
    return np.maximum(np.nan_to_num(np.asarray(p.ior, np.float64), nan=1.5), 1.0)


@dataclasses.dataclass
class BsdfSample:
    wi: np.ndarray      # (..., 3) sampled direction toward the light
    weight: np.ndarray  # (..., 3) throughput / pdf of the whole sampler
    pdf: np.ndarray     # (...,) bsdf_pdf(wi) for non-delta picks, 0 for delta picks
    delta: np.ndarray   # (...,) bool, came from a mirror lobe
    valid: np.ndarray   # (...,) bool, invalid samples have weight 0


# --- Fresnel -------------------------------------------------------------------------

def fresnel_dielectric(cos_i: np.ndarray, ior: np.ndarray) -> np.ndarray:
    """Unpolarised Fresnel reflectance from outside (ior >= 1), as Cycles' fresnel_dielectric."""
    c = np.clip(np.abs(cos_i), 0.0, 1.0)
    eta = np.maximum(np.asarray(ior, np.float64), 1e-5)
    eta_cos_t2 = eta * eta - (1.0 - c * c)
    tir = eta_cos_t2 <= 0.0
    eta_cos_t = np.sqrt(np.maximum(eta_cos_t2, 0.0))    # = eta * cos_t
    cos_t = eta_cos_t / eta
    # amplitudes; denominators are 0 only at grazing with eta = 1, where F -> 1 (TIR branch)
    ds = c + eta_cos_t
    dp = eta * c + cos_t
    rs = np.divide(c - eta_cos_t, ds, out=np.ones_like(ds), where=ds > 0)
    rp = np.divide(eta * c - cos_t, dp, out=np.ones_like(dp), where=dp > 0)
    return np.where(tir, 1.0, 0.5 * (rs * rs + rp * rp))


def fresnel_principled_dielectric(cos_i, ior) -> np.ndarray:
    """Cycles' generalised Schlick with exponent -ior, f0 = F0(ior), f90 = 1: F floored at F0."""
    f0 = f0_from_ior(ior)
    s = np.clip(np.divide(fresnel_dielectric(cos_i, ior) - f0, 1.0 - f0,
                          out=np.zeros(np.broadcast(cos_i, f0).shape), where=f0 < 1.0), 0.0, 1.0)
    return f0 + (1.0 - f0) * s


def fresnel_schlick(cos_i: np.ndarray, f0: np.ndarray) -> np.ndarray:
    """Cycles' fresnel_f82 with B = 0 (F82-tint at white tint); cos_i (...,), f0 (..., 3)."""
    s = np.clip(1.0 - np.asarray(cos_i, np.float64), 0.0, 1.0)[..., None]
    s5 = (s * s) * (s * s) * s
    return np.clip(f0 + (1.0 - f0) * s5, 0.0, 1.0)


# --- GGX -----------------------------------------------------------------------------

def ggx_d(alpha2: np.ndarray, cos_nh: np.ndarray) -> np.ndarray:
    c2 = np.minimum(cos_nh * cos_nh, 1.0)
    den = 1.0 - c2 + alpha2 * c2
    return alpha2 / (np.pi * np.maximum(den * den, 1e-300))


def ggx_lambda(alpha2: np.ndarray, cos_n: np.ndarray) -> np.ndarray:
    c2 = np.maximum(cos_n * cos_n, _COS_FLOOR * _COS_FLOOR)
    tan2 = np.maximum(1.0 / c2 - 1.0, 0.0)
    return 0.5 * (np.sqrt(1.0 + alpha2 * tan2) - 1.0)


def _vec3(x, y, z) -> np.ndarray:
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def sample_ggx_vndf(v_local: np.ndarray, alpha: np.ndarray, u1: np.ndarray,
                    u2: np.ndarray) -> np.ndarray:
    """Microfacet normal from the GGX distribution of visible normals, local frame (z = n).

    Spherical-cap form (Dupuy & Benyoub 2023) of Heitz 2018: in the stretched
    configuration visible normals are v + a uniform point on the unit sphere's cap
    z > -v.z; same distribution as Cycles' Heitz 2018 sampler.
    """
    alpha = np.asarray(alpha, np.float64)
    vh = safe_normalize(_vec3(alpha * v_local[..., 0], alpha * v_local[..., 1], v_local[..., 2]))
    phi = 2.0 * np.pi * u1
    z = (1.0 - u2) * (1.0 + vh[..., 2]) - vh[..., 2]
    sin_t = np.sqrt(np.clip(1.0 - z * z, 0.0, 1.0))
    h = _vec3(sin_t * np.cos(phi), sin_t * np.sin(phi), z) + vh
    return safe_normalize(_vec3(alpha * h[..., 0], alpha * h[..., 1], np.maximum(h[..., 2], 0.0)))


# --- albedo tables (rebuilt from Cycles' precompute recipe) --------------------------

_TABLE_SIZE = 16
_TABLE_STRATA = 16            # 16 x 16 stratified VNDF samples per cell
_tables: Optional[tuple[np.ndarray, np.ndarray]] = None


def _build_tables() -> tuple[np.ndarray, np.ndarray]:
    """s tables of Cycles' cycles_precompute.cpp: mean over VNDF-sampled reflections of the
    F0 -> 1 interpolation factor (invalid reflections count 0). Layout [z][mu][rough]."""
    n, k = _TABLE_SIZE, _TABLE_STRATA
    grid = np.arange(n) / (n - 1)
    rough = np.clip(grid, 1e-4, 1.0)
    mu = np.clip(grid, 1e-4, 1.0)
    rng = np.random.default_rng(0x7e55e7a)
    i, j = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    u1 = ((i.ravel() + rng.random(k * k)) / k)
    u2 = ((j.ravel() + rng.random(k * k)) / k)

    alpha = (rough * rough)[:, None, None]                                  # (rough, 1, 1)
    v = np.stack([np.sqrt(1.0 - mu * mu), np.zeros(n), mu], axis=-1)[None, :, None, :]
    h = sample_ggx_vndf(v, alpha, u1, u2)                                   # (rough, mu, s, 3)
    singular = (alpha * alpha <= ROUGHNESS_SQ_THRESH)[..., None]
    h = np.where(singular, np.array([0.0, 0.0, 1.0]), h)
    cos_vh = dot(v, h)
    valid = 2.0 * cos_vh * h[..., 2] - v[..., 2] >= 0.0                     # reflected z >= 0

    z = np.clip(grid, 1e-4, 0.99)
    f0 = z ** 4
    # float32 like Cycles, so the first slice is ior == 1 exactly (no reflection)
    ior = ior_from_f0(f0).astype(np.float32).astype(np.float64)[:, None, None, None]
    f = fresnel_dielectric(cos_vh[None], ior)
    f0b = f0[:, None, None, None]
    s_ior = np.where(valid[None], np.clip((f - f0b) / (1.0 - f0b), 0.0, 1.0), 0.0)
    table_ior = s_ior.mean(axis=-1).transpose(0, 2, 1)                     # [z][mu][rough]

    one_minus = np.clip(1.0 - cos_vh, 0.0, 1.0)
    exps = [5.0 * (1.0 - zz) / zz for zz in (7.0 / 15.0, 8.0 / 15.0)]      # slices around z=0.5
    s5 = np.mean([np.where(valid, one_minus ** e, 0.0).mean(axis=-1) for e in exps], axis=0)
    table_schlick = s5.T[None]                                              # [1][mu][rough]
    return np.clip(table_ior, 0.0, 1.0), np.clip(table_schlick, 0.0, 1.0)


def albedo_tables() -> tuple[np.ndarray, np.ndarray]:
    global _tables
    if _tables is None:
        _tables = _build_tables()
    return _tables


def _lut_axis(x, size):
    x = np.clip(np.nan_to_num(np.asarray(x, np.float64)), 0.0, 1.0) * (size - 1)
    i0 = np.minimum(x.astype(np.int64), size - 1)
    return i0, np.minimum(i0 + 1, size - 1), x - i0


def lut_read(table: np.ndarray, x, y, z=0.0) -> np.ndarray:
    """Trilinear read of table[z][y][x] with coordinates in [0, 1] (Cycles' lookup_table)."""
    nz, ny, nx = table.shape
    x0, x1, tx = _lut_axis(x, nx)
    y0, y1, ty = _lut_axis(y, ny)
    z0, z1, tz = _lut_axis(z, nz)

    def plane(zi):
        row0 = table[zi, y0, x0] * (1 - tx) + table[zi, y0, x1] * tx
        row1 = table[zi, y1, x0] * (1 - tx) + table[zi, y1, x1] * tx
        return row0 * (1 - ty) + row1 * ty
    return plane(z0) * (1 - tz) + plane(z1) * tz


# --- per-view setup ------------------------------------------------------------------

@dataclasses.dataclass
class _Lobes:
    n: np.ndarray           # (..., 3) unit shading normal
    v: np.ndarray           # (..., 3) unit view direction
    cos_v: np.ndarray       # (...,)
    alpha2: np.ndarray      # (...,)
    singular: np.ndarray    # (...,) bool
    diffuse: np.ndarray     # (..., 3) Lambert weight (layering included)
    f_const: np.ndarray     # (..., 3) Fresnel NONE weight (Glossy colour)
    w_diel: np.ndarray      # (...,) weight of the dielectric Fresnel
    ior: np.ndarray         # (...,)
    w_metal: np.ndarray     # (...,) weight of the Schlick conductor
    f0_metal: np.ndarray    # (..., 3)
    spec_albedo: np.ndarray  # (..., 3) Cycles-style estimate of the GGX lobe's albedo
    diffuse_on: np.ndarray  # (...,) bool, Lambert may contribute for this view
    spec_on: np.ndarray     # (...,) bool, GGX may contribute for this view
    p_diffuse: np.ndarray   # (...,) lobe-selection probabilities
    p_spec: np.ndarray
    # (..., 3) the smooth normal n was bent from by a normal map, or None: the diffuse
    # lobe then takes Cycles' bump shadowing term
    unbent: np.ndarray | None = None

    def fresnel(self, cos_vh: np.ndarray) -> np.ndarray:
        f = self.f_const + np.zeros(np.shape(cos_vh) + (1,))
        # whole-batch skips: most batches have no Principled points
        if np.any(self.w_diel > 0.0):
            f = f + (self.w_diel * fresnel_principled_dielectric(cos_vh, self.ior))[..., None]
        if np.any(self.w_metal > 0.0):
            f = f + self.w_metal[..., None] * fresnel_schlick(cos_vh, self.f0_metal)
        return f


def _lobes(p: SurfaceParams, n: np.ndarray, wo: np.ndarray) -> _Lobes:
    if jit.enabled and np.ndim(n) == 3 and np.shape(n)[1] == 1:
        return _lobes_compiled(p, n, wo)
    n = safe_normalize(n)
    v = safe_normalize(wo, fallback=(0.0, 0.0, 0.0))     # a zero view kills every lobe
    cos_v = dot(n, v)
    kind = np.asarray(p.kind)
    base = np.maximum(np.nan_to_num(np.asarray(p.base_color, np.float64)), 0.0)
    rough = np.clip(np.nan_to_num(np.asarray(p.roughness, np.float64)), 0.0, 1.0)
    metallic = np.clip(np.nan_to_num(np.asarray(p.metallic, np.float64)), 0.0, 1.0)
    ior = _ior(p)
    alpha2 = p.alpha2
    is_g = kind == GLOSSY
    is_p = kind == PRINCIPLED

    metal_on = is_p & (metallic > WEIGHT_CUTOFF)
    w_metal = np.where(metal_on, metallic, 0.0)
    rest = np.where(metal_on, 1.0 - metallic, 1.0)          # weight left below the metal
    w_diel = np.where(is_p & (ior != 1.0), rest, 0.0)
    f0_metal = np.minimum(base, 1.0)
    f_const = np.where(is_g[..., None], base, 0.0)

    # Cycles' albedo estimates at the view angle (cos clamped into the table range)
    mu = np.clip(cos_v, 0.0, 1.0)
    t_ior, t_schlick = albedo_tables()
    f0_d = f0_from_ior(ior)
    e_diel = f0_d + (1.0 - f0_d) * lut_read(t_ior, rough, mu, np.sqrt((ior - 1.0) / (ior + 1.0)))
    s_metal = lut_read(t_schlick, rough, mu)[..., None]
    e_metal = f0_metal + (1.0 - f0_metal) * s_metal
    spec_albedo = (f_const + (w_diel * e_diel)[..., None] + w_metal[..., None] * e_metal)

    # diffuse under the dielectric layer: closure_layering_weight = weight * (1 - E)
    layer = np.where(w_diel > 0.0, 1.0 - e_diel, 1.0)
    diffuse = np.where((kind == DIFFUSE)[..., None], base,
                       np.where(is_p[..., None], base * (rest * layer)[..., None], 0.0))

    view_up = cos_v > 0.0
    has_diffuse = kind != GLOSSY
    diffuse_on = has_diffuse & (dot(v, v) > 0.5)
    if not DIFFUSE_ACCEPTS_BACKFACING_VIEW:
        diffuse_on = diffuse_on & view_up
    spec_on = view_up & np.asarray(p.has_specular)
    a_d = np.where(diffuse_on, diffuse.mean(axis=-1), 0.0)
    a_s = np.where(spec_on, spec_albedo.mean(axis=-1), 0.0)
    total = a_d + a_s
    # with zero albedo the lobe still exists (weight 0); pick whichever lobe is present
    p_diffuse = np.where(total > 0.0, a_d / np.where(total > 0.0, total, 1.0),
                         np.where(spec_on, 0.0, 1.0))
    p_diffuse = np.where(diffuse_on, p_diffuse, 0.0)
    p_spec = np.where(spec_on, 1.0 - p_diffuse, 0.0)
    return _Lobes(n=n, v=v, cos_v=cos_v, alpha2=alpha2, singular=alpha2 <= ROUGHNESS_SQ_THRESH,
                  diffuse=diffuse, f_const=f_const, w_diel=w_diel, ior=ior, w_metal=w_metal,
                  f0_metal=f0_metal, spec_albedo=spec_albedo, diffuse_on=diffuse_on,
                  spec_on=spec_on, p_diffuse=p_diffuse, p_spec=p_spec)


def _lobes_compiled(p: SurfaceParams, n: np.ndarray, wo: np.ndarray) -> _Lobes:
    """_lobes by brdf_compiled.lobes_kernel, for (P, 1) views."""
    P = n.shape[0]

    def per_point(x, dtype, width=None):      # contiguous, writable: one kernel signature
        shape = (P, 1) if width is None else (P, 1, width)
        return np.require(np.broadcast_to(x, shape).reshape(
            (P,) if width is None else (P, width)), dtype, ("C", "W"))
    scalars = {k: np.empty(P, bool if k in _LOBE_FLAGS else np.float64) for k in _LOBE_SCALARS}
    colors = {k: np.empty((P, 3)) for k in _LOBE_COLORS if k != "unbent"}
    spec_albedo = np.empty((P, 3))
    t_ior, t_schlick = albedo_tables()
    brdf_compiled.lobes_kernel(
        per_point(p.kind, np.int64), per_point(p.base_color, np.float64, 3),
        per_point(p.roughness, np.float64), per_point(p.metallic, np.float64),
        per_point(p.ior, np.float64), per_point(n, np.float64, 3), per_point(wo, np.float64, 3),
        t_ior, t_schlick, DIFFUSE, GLOSSY, PRINCIPLED, WEIGHT_CUTOFF, ROUGHNESS_SQ_THRESH,
        *scalars.values(), *colors.values(), spec_albedo)
    lo = _Lobes(**{k: x[:, None] for k, x in (scalars | colors).items()},
                spec_albedo=spec_albedo[:, None])
    lo._flat = (P, (*(scalars[k] for k in _LOBE_SCALARS),
                    *(colors["n"] if k == "unbent" else colors[k] for k in _LOBE_COLORS), False))
    return lo


def _eval_pdf(lo: _Lobes, l: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Non-delta f*cos and mixture pdf for unit light directions l."""
    cos_l = dot(lo.n, l)
    light_up = cos_l > 0.0
    lambert = np.where(light_up & lo.diffuse_on, cos_l * _INV_PI, 0.0)
    shadowing = 1.0 if lo.unbent is None else bump_shadowing(lo.unbent, lo.n, l, True)
    value = lo.diffuse * (lambert * shadowing)[..., None]
    pdf = lo.p_diffuse * lambert

    spec_ok = lo.spec_on & ~lo.singular & light_up
    if not np.any(spec_ok):
        return value, pdf
    h = safe_normalize(lo.v + l)
    cos_v = np.maximum(lo.cos_v, _COS_FLOOR)
    d = ggx_d(lo.alpha2, dot(lo.n, h))
    lam_v = ggx_lambda(lo.alpha2, cos_v)
    lam_l = ggx_lambda(lo.alpha2, cos_l)
    common = np.where(spec_ok, d / (4.0 * cos_v), 0.0)
    lit = common if lo.unbent is None else common * bump_shadowing(lo.unbent, lo.n, l, False)
    value = value + lo.fresnel(dot(lo.v, h)) * (lit / (1.0 + lam_v + lam_l))[..., None]
    pdf = pdf + lo.p_spec * common / (1.0 + lam_v)
    return value, pdf


def _clean(x: np.ndarray) -> np.ndarray:
    return np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)


# --- public API ----------------------------------------------------------------------

def bsdf_eval(p: SurfaceParams, n, wo, wi) -> np.ndarray:
    """f(wo, wi) * max(n.wi, 0) of the non-delta lobes, (..., 3)."""
    return eval_pdf_prepared(prepare(p, n, wo), wi)[0]


def bsdf_pdf(p: SurfaceParams, n, wo, wi) -> np.ndarray:
    """Solid-angle density of bsdf_sample's non-delta part, lobe selection included."""
    return eval_pdf_prepared(prepare(p, n, wo), wi)[1]


def bsdf_eval_pdf(p: SurfaceParams, n, wo, wi) -> tuple[np.ndarray, np.ndarray]:
    """bsdf_eval and bsdf_pdf in one pass (they share all the work)."""
    return eval_pdf_prepared(prepare(p, n, wo), wi)


def prepare(p: SurfaceParams, n, wo, unbent=None) -> _Lobes:
    """The per-view part of every BSDF query (lobe weights, Fresnel mode, albedo tables),
    computed once per shading point and reused for all of its directions. `unbent`: the
    smooth normals a normal map bent n from (None: not bent)."""
    with np.errstate(all="ignore"):
        lo = _lobes(p, n, wo)
    if unbent is not None:
        lo.unbent = safe_normalize(unbent)
        lo._flat = None             # the kernels' copy must hold the smooth normals too
    return lo


def bump_shadowing(smooth: np.ndarray, bent: np.ndarray, l: np.ndarray,
                   diffuse: bool) -> np.ndarray:
    """Cycles' bump_shadowing_term for a normal bent from the smooth one: no light from
    the far side of the smooth surface, and for diffuse lobes a GGX shadowing of the
    bend (Conty Estevez et al., "A Microfacet-Based Shadowing Function to Solve the Bump
    Terminator Problem")."""
    cos_si, cos_sn, cos_ni = dot(smooth, l), dot(smooth, bent), dot(bent, l)
    through = cos_si * cos_sn * cos_ni < 0.0
    if not diffuse:
        return np.where(through, 0.0, 1.0)
    cos_i, cos_d = np.abs(cos_si), np.abs(cos_sn)
    with np.errstate(all="ignore"):
        tan2_d = np.maximum(1.0 / (cos_d * cos_d) - 1.0, 0.0)
        alpha2 = np.clip(0.125 * tan2_d, 0.0, 1.0)
        tan2_i = np.maximum(1.0 / (cos_i * cos_i) - 1.0, 0.0)
        g = 2.0 / (1.0 + np.sqrt(1.0 + alpha2 * tan2_i))
    g = np.where((cos_d >= 1.0) | (cos_i >= 1.0), 1.0, np.where(cos_i < 1e-6, 0.0, g))
    return np.where(through, 0.0, g)



def eval_pdf_prepared(lo: _Lobes, wi) -> tuple[np.ndarray, np.ndarray]:
    """bsdf_eval and bsdf_pdf for a prepared view."""
    compiled = _eval_pdf_compiled(lo, wi)
    if compiled is not None:
        return compiled
    with np.errstate(all="ignore"):
        value, pdf = _eval_pdf(lo, safe_normalize(wi, fallback=(0.0, 0.0, 0.0)))
    return _clean(value), _clean(pdf)


# --- the same evaluation as one compiled loop (core/jit.py) -------------------------

_LOBE_SCALARS = ("cos_v", "alpha2", "singular", "w_diel", "ior", "w_metal", "diffuse_on",
                 "spec_on", "p_diffuse", "p_spec")
_LOBE_COLORS = ("n", "v", "diffuse", "f_const", "f0_metal", "unbent")
_LOBE_FLAGS = ("singular", "diffuse_on", "spec_on")     # bool arrays (one kernel signature)


def _flat_lobes(lo: _Lobes, points: int):
    """The lobes of (points, 1) views as contiguous (points,) and (points, 3) arrays in
    brdf_compiled's order, made once per _Lobes; None when they are not shaped so."""
    flat = getattr(lo, "_flat", None)
    if flat is not None and flat[0] == points:
        return flat[1]
    try:
        # contiguous and writable, as _lobes_compiled's own (numba compiles read-only
        # arrays, such as broadcast views, as a signature of their own)
        scalars = [np.require(np.broadcast_to(getattr(lo, k), (points, 1)).reshape(points),
                              bool if k in _LOBE_FLAGS else np.float64, ("C", "W"))
                   for k in _LOBE_SCALARS]
        colors = [np.require(np.broadcast_to(
            lo.n if k == "unbent" and lo.unbent is None else getattr(lo, k), (points, 1, 3))
            .reshape(points, 3), np.float64, ("C", "W")) for k in _LOBE_COLORS]
    except ValueError:          # not broadcastable to one view per point
        return None
    arrays = (*scalars, *colors, lo.unbent is not None)
    lo._flat = (points, arrays)
    return arrays


def _eval_pdf_compiled(lo: _Lobes, wi):
    """eval_pdf_prepared compiled, for directions (P, K, 3) of (P, 1) views;
    None where it does not apply (no numba, other shapes)."""
    if not jit.enabled or np.ndim(wi) != 3:
        return None
    wi = np.ascontiguousarray(wi, np.float64)
    lobes = _flat_lobes(lo, wi.shape[0])
    if lobes is None:
        return None
    value = np.empty(wi.shape)
    pdf = np.empty(wi.shape[:2])
    brdf_compiled.eval_pdf_kernel(*lobes, wi, value, pdf)
    return value, pdf


def bsdf_sample(p: SurfaceParams, n, wo, u) -> BsdfSample:
    """One-sample mixture: u[..., 0] picks the lobe, u[..., 1:3] the direction."""
    return sample_prepared(prepare(p, n, wo), u)


def sample_prepared(lo: _Lobes, u) -> BsdfSample:
    """bsdf_sample for a prepared view."""
    if jit.enabled and np.ndim(u) == 3:
        u = np.ascontiguousarray(u, np.float64)
        lobes = _flat_lobes(lo, u.shape[0])
        if lobes is not None:
            shape = u.shape[:2]
            s = BsdfSample(wi=np.empty(shape + (3,)), weight=np.empty(shape + (3,)),
                           pdf=np.empty(shape), delta=np.empty(shape, bool),
                           valid=np.empty(shape, bool))
            brdf_compiled.sample_kernel(*lobes, u, s.wi, s.weight, s.pdf, s.delta, s.valid)
            return s
    with np.errstate(all="ignore"):
        u = np.asarray(u, np.float64)
        u0, u1, u2 = u[..., 0], u[..., 1], u[..., 2]
        shape = np.broadcast_shapes(lo.p_diffuse.shape, u0.shape)
        pick_diffuse = u0 < lo.p_diffuse
        pick_delta = ~pick_diffuse & lo.singular & lo.spec_on

        t, b = frame_from_normal(lo.n)
        # whole-batch skips: a batch of metals picks no diffuse direction, a batch of
        # Lambert surfaces no GGX one
        any_diffuse = bool(pick_diffuse.any())
        any_spec = not (any_diffuse and pick_diffuse.all())
        if any_diffuse:     # cosine-weighted hemisphere about n
            r = np.sqrt(u1)
            phi = 2.0 * np.pi * u2
            l_diffuse = to_world(_vec3(r * np.cos(phi), r * np.sin(phi),
                                       np.sqrt(np.maximum(1.0 - u1, 0.0))), t, b, lo.n)
        if any_spec:        # GGX: reflect the view about a visible normal; singular lobes about n
            alpha = np.sqrt(lo.alpha2)
            h_local = sample_ggx_vndf(to_local(lo.v, t, b, lo.n), alpha, u1, u2)
            h = np.where(lo.singular[..., None], lo.n, to_world(h_local, t, b, lo.n))
            l_spec = reflect(lo.v, h)
        if any_diffuse and any_spec:
            l = np.where(pick_diffuse[..., None], l_diffuse, l_spec)
        else:
            l = l_diffuse if any_diffuse else l_spec
        l = safe_normalize(l)

        value, pdf = _eval_pdf(lo, l)
        cos_l = dot(lo.n, l)
        ok_smooth = ~pick_delta & (pdf > 0.0) & (cos_l > 0.0)
        w_smooth = value / np.where(ok_smooth, pdf, 1.0)[..., None]
        ok_delta = pick_delta & (cos_l > 0.0) & (lo.p_spec > 0.0)
        w_delta = lo.fresnel(lo.cos_v) / np.where(ok_delta, lo.p_spec, 1.0)[..., None]
        weight = np.where(pick_delta[..., None], w_delta, w_smooth)
        valid = np.where(pick_delta, ok_delta, ok_smooth)
        valid = valid & np.isfinite(weight).all(axis=-1)
        weight = np.where(valid[..., None], weight, 0.0)
        pdf = np.where(valid & ~pick_delta, pdf, 0.0)
    return BsdfSample(wi=_full(l, shape + (3,)), weight=_full(_clean(weight), shape + (3,)),
                      pdf=_full(_clean(pdf), shape), delta=_full(pick_delta & valid, shape),
                      valid=_full(valid, shape))


def _full(x: np.ndarray, shape: tuple) -> np.ndarray:
    """x at the full broadcast shape, as a writable array (callers may update in place)."""
    return x if x.shape == shape else np.broadcast_to(x, shape).copy()


def has_delta_lobe(p: SurfaceParams) -> np.ndarray:
    """(...,) bool: points whose GGX lobe is a mirror (view independent)."""
    return p.is_delta


def delta_lobe(p: SurfaceParams, n, wo) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mirror lobe for exact evaluation: (wi, throughput, mask), shapes (..., 3),
    (..., 3), (...,). throughput = F(cos_v) with the closure weights (Glossy colour;
    Principled (1 - metallic) F_dielectric + metallic Schlick), not divided by any
    selection probability; 0 where mask is False (no mirror lobe, or view below n)."""
    with np.errstate(all="ignore"):
        lo = _lobes(p, n, wo)
        wi = safe_normalize(reflect(lo.v, lo.n))
        mask = lo.singular & lo.spec_on & (dot(lo.n, wi) > 0.0)
        throughput = np.where(mask[..., None], _clean(lo.fresnel(lo.cos_v)), 0.0)
    shape = mask.shape
    return _full(wi, shape + (3,)), _full(throughput, shape + (3,)), mask


def lobe_albedo(p: SurfaceParams, n, wo) -> tuple[np.ndarray, np.ndarray]:
    """Cycles-style albedo estimates (diffuse, GGX), each (..., 3), as used for lobe choice."""
    return lobe_colors_prepared(prepare(p, n, wo))


def albedo_prepared(lo: _Lobes) -> np.ndarray:
    """albedo() for a prepared view."""
    return _clean(lo.diffuse) + _clean(lo.spec_albedo)


def diffuse_value_prepared(lo: _Lobes, wi) -> np.ndarray:
    """The Lambert lobe's part of eval_pdf_prepared's f*cos (..., 3) (the Diffuse passes;
    the rest of it is the GGX lobe's)."""
    with np.errstate(all="ignore"):
        l = safe_normalize(wi, fallback=(0.0, 0.0, 0.0))
        cos_l = dot(lo.n, l)
        lambert = np.where((cos_l > 0.0) & lo.diffuse_on, cos_l * _INV_PI, 0.0)
        shadowing = 1.0 if lo.unbent is None else bump_shadowing(lo.unbent, lo.n, l, True)
        return _clean(lo.diffuse * (lambert * shadowing)[..., None])


def lobe_colors_prepared(lo: _Lobes) -> tuple[np.ndarray, np.ndarray]:
    """(diffuse, glossy) albedo estimates of a prepared view, Cycles' DiffCol and
    GlossCol (its closure_albedo of the diffuse and of the glossy closures)."""
    return _clean(lo.diffuse), _clean(lo.spec_albedo)


def albedo(p: SurfaceParams, n, wo) -> np.ndarray:
    """Directional albedo estimate (Denoising Albedo pass), as Cycles' bsdf_albedo sum."""
    return albedo_prepared(prepare(p, n, wo))


def lobe_probabilities(p: SurfaceParams, n, wo) -> tuple[np.ndarray, np.ndarray]:
    """Selection probabilities (diffuse, GGX) that bsdf_sample uses for this view."""
    with np.errstate(all="ignore"):
        lo = _lobes(p, n, wo)
    return lo.p_diffuse, lo.p_spec
