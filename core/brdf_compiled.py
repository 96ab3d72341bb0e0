"""core/brdf.py's evaluation and sampling as compiled loops (core/jit.py), one shading
point and direction at a time, for (P, 1) views and (P, K) directions.

The lobes come flattened (brdf._flat_lobes) in this order: cos_v, alpha2, singular,
w_diel, ior, w_metal, diffuse_on, spec_on, p_diffuse, p_spec (P,), then n, v, diffuse,
f_const, f0_metal, unbent (P, 3), then whether unbent is a real normal map's smooth
normal. Every formula is brdf.py's NumPy one (its docstring gives Cycles' sources);
tests/test_compiled.py holds the two to 1e-9.
"""
from __future__ import annotations

import numpy as np

from . import jit
from .frames_compiled import unit

INV_PI = 1.0 / np.pi
COS_FLOOR = 1e-12           # keeps 1/cos finite; directions this grazing carry ~nothing


@jit.kernel
def _k_fresnel_dielectric(cos_i, ior):
    c = min(max(abs(cos_i), 0.0), 1.0)
    eta = max(ior, 1e-5)
    eta_cos_t2 = eta * eta - (1.0 - c * c)
    if eta_cos_t2 <= 0.0:
        return 1.0
    eta_cos_t = np.sqrt(eta_cos_t2)
    cos_t = eta_cos_t / eta
    ds = c + eta_cos_t
    dp = eta * c + cos_t
    rs = (c - eta_cos_t) / ds if ds > 0.0 else 1.0
    rp = (eta * c - cos_t) / dp if dp > 0.0 else 1.0
    return 0.5 * (rs * rs + rp * rp)


@jit.kernel
def _k_ggx_lambda(alpha2, cos_n):
    c2 = max(cos_n * cos_n, COS_FLOOR * COS_FLOOR)
    return 0.5 * (np.sqrt(1.0 + alpha2 * max(1.0 / c2 - 1.0, 0.0)) - 1.0)


@jit.kernel
def _k_bump_shadowing(cos_si, cos_sn, cos_ni, diffuse):
    if cos_si * cos_sn * cos_ni < 0.0:
        return 0.0
    if not diffuse:
        return 1.0
    cos_i, cos_d = abs(cos_si), abs(cos_sn)
    if cos_d >= 1.0 or cos_i >= 1.0:
        return 1.0
    if cos_i < 1e-6:
        return 0.0
    alpha2 = min(max(0.125 * max(1.0 / (cos_d * cos_d) - 1.0, 0.0), 0.0), 1.0)
    tan2_i = max(1.0 / (cos_i * cos_i) - 1.0, 0.0)
    return 2.0 / (1.0 + np.sqrt(1.0 + alpha2 * tan2_i))


@jit.kernel
def _k_finite_or_zero(x):
    return x if np.isfinite(x) else 0.0


@jit.kernel
def _k_fresnel(i, cos_vh, f_const, w_diel, ior, w_metal, f0_metal):
    """_Lobes.fresnel of point i."""
    fr, fg, fb = f_const[i, 0], f_const[i, 1], f_const[i, 2]
    if w_diel[i] > 0.0:
        f0_d = ((ior[i] - 1.0) / (ior[i] + 1.0)) ** 2
        s = 0.0
        if f0_d < 1.0:
            s = min(max((_k_fresnel_dielectric(cos_vh, ior[i]) - f0_d) / (1.0 - f0_d), 0.0), 1.0)
        fd = w_diel[i] * (f0_d + (1.0 - f0_d) * s)
        fr, fg, fb = fr + fd, fg + fd, fb + fd
    if w_metal[i] > 0.0:
        s = min(max(1.0 - cos_vh, 0.0), 1.0)
        s5 = (s * s) * (s * s) * s
        fr += w_metal[i] * min(max(f0_metal[i, 0] + (1.0 - f0_metal[i, 0]) * s5, 0.0), 1.0)
        fg += w_metal[i] * min(max(f0_metal[i, 1] + (1.0 - f0_metal[i, 1]) * s5, 0.0), 1.0)
        fb += w_metal[i] * min(max(f0_metal[i, 2] + (1.0 - f0_metal[i, 2]) * s5, 0.0), 1.0)
    return fr, fg, fb


@jit.kernel(inline=True)
def _k_unit(x, y, z):
    """safe_normalize with a zero fallback."""
    return unit(x, y, z, 0.0, 0.0, 0.0)


@jit.kernel(inline=True)
def _k_unit_up(x, y, z):
    """safe_normalize with its default fallback (+z)."""
    return unit(x, y, z, 0.0, 0.0, 1.0)


@jit.kernel
def _k_eval_one(i, lx, ly, lz, cos_v, alpha2, singular, w_diel, ior, w_metal, diffuse_on,
                spec_on, p_diffuse, p_spec, n, v, diffuse, f_const, f0_metal, unbent, bent):
    """_eval_pdf of point i for one unit direction l: (r, g, b, pdf), not yet cleaned."""
    cos_v_floor = max(cos_v[i], COS_FLOOR)
    cos_l = n[i, 0] * lx + n[i, 1] * ly + n[i, 2] * lz
    cos_si = cos_sn = cos_ni = 0.0
    if bent:
        cos_si = unbent[i, 0] * lx + unbent[i, 1] * ly + unbent[i, 2] * lz
        cos_sn = unbent[i, 0] * n[i, 0] + unbent[i, 1] * n[i, 1] + unbent[i, 2] * n[i, 2]
        cos_ni = cos_l
    lambert = cos_l * INV_PI if cos_l > 0.0 and diffuse_on[i] else 0.0
    shade = lambert * (_k_bump_shadowing(cos_si, cos_sn, cos_ni, True) if bent else 1.0)
    r, g, b = diffuse[i, 0] * shade, diffuse[i, 1] * shade, diffuse[i, 2] * shade
    p = p_diffuse[i] * lambert
    if spec_on[i] and not singular[i] and cos_l > 0.0:
        hx, hy, hz = _k_unit(v[i, 0] + lx, v[i, 1] + ly, v[i, 2] + lz)
        c2 = min((n[i, 0] * hx + n[i, 1] * hy + n[i, 2] * hz) ** 2, 1.0)
        den = 1.0 - c2 + alpha2[i] * c2
        d = alpha2[i] / (np.pi * max(den * den, 1e-300))
        common = d / (4.0 * cos_v_floor)
        lit = common
        if bent:
            lit = common * _k_bump_shadowing(cos_si, cos_sn, cos_ni, False)
        lam_v = _k_ggx_lambda(alpha2[i], cos_v_floor)
        lit = lit / (1.0 + lam_v + _k_ggx_lambda(alpha2[i], cos_l))
        fr, fg, fb = _k_fresnel(i, v[i, 0] * hx + v[i, 1] * hy + v[i, 2] * hz,
                                f_const, w_diel, ior, w_metal, f0_metal)
        r, g, b = r + fr * lit, g + fg * lit, b + fb * lit
        p = p + p_spec[i] * common / (1.0 + lam_v)
    return r, g, b, p


@jit.kernel
def eval_pdf_kernel(cos_v, alpha2, singular, w_diel, ior, w_metal, diffuse_on, spec_on,
                     p_diffuse, p_spec, n, v, diffuse, f_const, f0_metal, unbent, bent,
                     wi, value, pdf):
    """eval_pdf_prepared per point i and direction k, into value (P, K, 3), pdf (P, K)."""
    P, K = wi.shape[0], wi.shape[1]
    for i in range(P):
        for k in range(K):
            lx, ly, lz = _k_unit(wi[i, k, 0], wi[i, k, 1], wi[i, k, 2])
            r, g, b, p = _k_eval_one(i, lx, ly, lz, cos_v, alpha2, singular, w_diel, ior,
                                     w_metal, diffuse_on, spec_on, p_diffuse, p_spec, n, v,
                                     diffuse, f_const, f0_metal, unbent, bent)
            value[i, k, 0] = _k_finite_or_zero(r)
            value[i, k, 1] = _k_finite_or_zero(g)
            value[i, k, 2] = _k_finite_or_zero(b)
            pdf[i, k] = _k_finite_or_zero(p)


@jit.kernel
def sample_kernel(cos_v, alpha2, singular, w_diel, ior, w_metal, diffuse_on, spec_on,
                   p_diffuse, p_spec, n, v, diffuse, f_const, f0_metal, unbent, bent,
                   u, wi, weight, pdf, delta, valid):
    """sample_prepared per point i and sample k (u (P, K, 3))."""
    P, K = u.shape[0], u.shape[1]
    for i in range(P):
        nx, ny, nz = n[i, 0], n[i, 1], n[i, 2]
        # frame_from_normal (Duff et al. 2017)
        sg = 1.0 if nz > 0.0 or (nz == 0.0 and not np.signbit(nz)) else -1.0
        a = -1.0 / (sg + nz)
        c = nx * ny * a
        tx, ty, tz = 1.0 + sg * nx * nx * a, sg * c, -sg * nx
        bx, by, bz = c, sg + ny * ny * a, -ny
        alpha = np.sqrt(alpha2[i])
        for k in range(K):
            u0, u1, u2 = u[i, k, 0], u[i, k, 1], u[i, k, 2]
            pick_diffuse = u0 < p_diffuse[i]
            pick_delta = not pick_diffuse and singular[i] and spec_on[i]
            if pick_diffuse:        # cosine-weighted hemisphere about n
                r = np.sqrt(u1)
                phi = 2.0 * np.pi * u2
                x, y, z = r * np.cos(phi), r * np.sin(phi), np.sqrt(max(1.0 - u1, 0.0))
                lx, ly, lz = x * tx + y * bx + z * nx, x * ty + y * by + z * ny, x * tz + y * bz + z * nz
            else:                   # reflect the view about a GGX visible normal (or n)
                if singular[i]:
                    hx, hy, hz = nx, ny, nz
                else:
                    vx = v[i, 0] * tx + v[i, 1] * ty + v[i, 2] * tz
                    vy = v[i, 0] * bx + v[i, 1] * by + v[i, 2] * bz
                    vz = v[i, 0] * nx + v[i, 1] * ny + v[i, 2] * nz
                    sx, sy, sz = _k_unit_up(alpha * vx, alpha * vy, vz)
                    phi = 2.0 * np.pi * u1
                    z = (1.0 - u2) * (1.0 + sz) - sz
                    sin_t = np.sqrt(min(max(1.0 - z * z, 0.0), 1.0))
                    x, y = sin_t * np.cos(phi) + sx, sin_t * np.sin(phi) + sy
                    x, y, z = _k_unit_up(alpha * x, alpha * y, max(z + sz, 0.0))
                    hx, hy, hz = x * tx + y * bx + z * nx, x * ty + y * by + z * ny, x * tz + y * bz + z * nz
                vh = v[i, 0] * hx + v[i, 1] * hy + v[i, 2] * hz
                lx, ly, lz = 2.0 * vh * hx - v[i, 0], 2.0 * vh * hy - v[i, 1], 2.0 * vh * hz - v[i, 2]
            lx, ly, lz = _k_unit_up(lx, ly, lz)
            wi[i, k, 0], wi[i, k, 1], wi[i, k, 2] = lx, ly, lz
            r, g, b, p = _k_eval_one(i, lx, ly, lz, cos_v, alpha2, singular, w_diel, ior,
                                     w_metal, diffuse_on, spec_on, p_diffuse, p_spec, n, v,
                                     diffuse, f_const, f0_metal, unbent, bent)
            r, g, b, p = (_k_finite_or_zero(r), _k_finite_or_zero(g), _k_finite_or_zero(b),
                          _k_finite_or_zero(p))
            cos_l = nx * lx + ny * ly + nz * lz
            if pick_delta:
                ok = cos_l > 0.0 and p_spec[i] > 0.0
                fr, fg, fb = _k_fresnel(i, cos_v[i], f_const, w_diel, ior, w_metal, f0_metal)
                scale = 1.0 / (p_spec[i] if ok else 1.0)
                r, g, b = fr * scale, fg * scale, fb * scale
            else:
                ok = p > 0.0 and cos_l > 0.0
                scale = 1.0 / (p if ok else 1.0)
                r, g, b = r * scale, g * scale, b * scale
            ok = ok and np.isfinite(r) and np.isfinite(g) and np.isfinite(b)
            weight[i, k, 0] = r if ok else 0.0
            weight[i, k, 1] = g if ok else 0.0
            weight[i, k, 2] = b if ok else 0.0
            pdf[i, k] = p if ok and not pick_delta else 0.0
            delta[i, k] = pick_delta and ok
            valid[i, k] = ok


_BIG = 1.7976931348623157e308     # np.nan_to_num's stand-in for an infinity


@jit.kernel(inline=True)
def _finite(x, nan):
    """np.nan_to_num(x, nan=nan)."""
    if np.isnan(x):
        return nan
    if x == np.inf:
        return _BIG
    if x == -np.inf:
        return -_BIG
    return x


@jit.kernel(inline=True)
def _lut_axis(x, size):
    x = min(max(_finite(x, 0.0), 0.0), 1.0) * (size - 1)
    i0 = min(int(x), size - 1)
    return i0, min(i0 + 1, size - 1), x - i0


@jit.kernel(inline=True)
def _lut_read(table, x, y, z):
    """brdf.lut_read for one point."""
    nz, ny, nx = table.shape
    x0, x1, tx = _lut_axis(x, nx)
    y0, y1, ty = _lut_axis(y, ny)
    z0, z1, tz = _lut_axis(z, nz)
    lo = ((table[z0, y0, x0] * (1 - tx) + table[z0, y0, x1] * tx) * (1 - ty)
          + (table[z0, y1, x0] * (1 - tx) + table[z0, y1, x1] * tx) * ty)
    hi = ((table[z1, y0, x0] * (1 - tx) + table[z1, y0, x1] * tx) * (1 - ty)
          + (table[z1, y1, x0] * (1 - tx) + table[z1, y1, x1] * tx) * ty)
    return lo * (1 - tz) + hi * tz


@jit.kernel
def lobes_kernel(kind, base_color, roughness, metallic, ior_in, normal, view, t_ior,
                 t_schlick, diffuse_kind, glossy_kind, principled_kind, weight_cutoff,
                 singular_threshold, cos_v, alpha2, singular, w_diel, ior, w_metal, diffuse_on,
                 spec_on, p_diffuse, p_spec, n, v, diffuse, f_const, f0_metal, spec_albedo):
    """brdf._lobes for P views, into the flat lobe arrays (brdf._flat_lobes' order) and
    spec_albedo (P, 3)."""
    for i in range(kind.shape[0]):
        n[i, 0], n[i, 1], n[i, 2] = _k_unit_up(normal[i, 0], normal[i, 1], normal[i, 2])
        v[i, 0], v[i, 1], v[i, 2] = _k_unit(view[i, 0], view[i, 1], view[i, 2])
        cos_v[i] = n[i, 0] * v[i, 0] + n[i, 1] * v[i, 1] + n[i, 2] * v[i, 2]
        k = kind[i]
        rough = min(max(_finite(roughness[i], 0.0), 0.0), 1.0)
        metal = min(max(_finite(metallic[i], 0.0), 0.0), 1.0)
        eta = max(_finite(ior_in[i], 1.5), 1.0)
        ior[i] = eta
        a2 = (rough * rough) ** 2
        alpha2[i] = a2
        is_g, is_p = k == glossy_kind, k == principled_kind
        has_specular = is_g or (is_p and (metal > weight_cutoff or eta != 1.0))
        singular[i] = a2 <= singular_threshold
        metal_on = is_p and metal > weight_cutoff
        w_metal[i] = metal if metal_on else 0.0
        rest = 1.0 - metal if metal_on else 1.0
        w_diel[i] = rest if is_p and eta != 1.0 else 0.0
        mu = min(max(cos_v[i], 0.0), 1.0)
        f0_d = ((eta - 1.0) / (eta + 1.0)) ** 2
        e_diel = f0_d + (1.0 - f0_d) * _lut_read(t_ior, rough, mu, np.sqrt((eta - 1.0) / (eta + 1.0)))
        s_metal = _lut_read(t_schlick, rough, mu, 0.0)
        layer = 1.0 - e_diel if w_diel[i] > 0.0 else 1.0
        for c in range(3):
            base = max(_finite(base_color[i, c], 0.0), 0.0)
            f0_metal[i, c] = min(base, 1.0)
            f_const[i, c] = base if is_g else 0.0
            e_metal = f0_metal[i, c] + (1.0 - f0_metal[i, c]) * s_metal
            spec_albedo[i, c] = f_const[i, c] + w_diel[i] * e_diel + w_metal[i] * e_metal
            if k == diffuse_kind:
                diffuse[i, c] = base
            elif is_p:
                diffuse[i, c] = base * (rest * layer)
            else:
                diffuse[i, c] = 0.0
        # Cycles' Lambert accepts a view below n (brdf.DIFFUSE_ACCEPTS_BACKFACING_VIEW)
        diffuse_on[i] = k != glossy_kind and (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2) > 0.5
        spec_on[i] = cos_v[i] > 0.0 and has_specular
        a_d = (diffuse[i, 0] + diffuse[i, 1] + diffuse[i, 2]) / 3.0 if diffuse_on[i] else 0.0
        a_s = (spec_albedo[i, 0] + spec_albedo[i, 1] + spec_albedo[i, 2]) / 3.0 if spec_on[i] else 0.0
        total = a_d + a_s
        share = a_d / total if total > 0.0 else (0.0 if spec_on[i] else 1.0)
        p_diffuse[i] = share if diffuse_on[i] else 0.0
        p_spec[i] = 1.0 - p_diffuse[i] if spec_on[i] else 0.0
