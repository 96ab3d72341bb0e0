"""core/brdf.py: sampling vs pdf (chi-square), normalisation, energy, Cycles checks, extremes."""
import math

import numpy as np
import pytest

from support.chi2 import ChiSquareTest, SphericalBins
from tessera.core import brdf, frames
from tessera.core.scene import DIFFUSE, GLOSSY, PRINCIPLED, Materials

N_UP = np.array([0.0, 0.0, 1.0])


def params(kind, color=(0.8, 0.8, 0.8), rough=0.5, metal=0.0, ior=1.5):
    return brdf.SurfaceParams(kind=np.array(kind), base_color=np.array(color, np.float64),
                              roughness=np.array(rough, np.float64),
                              metallic=np.array(metal, np.float64), ior=np.array(ior, np.float64))


def view(deg, phi_deg=0.0):
    t, f = math.radians(deg), math.radians(phi_deg)
    return np.array([math.sin(t) * math.cos(f), math.sin(t) * math.sin(f), math.cos(t)])


def mirror(v):
    return np.array([-v[0], -v[1], v[2]])


def sphere_integral(func, axis=(0, 0, 1), warp=None, n_theta=64, n_phi=64, sub=8):
    """Integral of func(dirs) over the sphere (midpoint rule, optionally warped about axis)."""
    bins = SphericalBins(axis, n_theta, n_phi, warp=warp, sub=sub)
    return float(bins.integrate(func).sum())


def chi2_bsdf(p, v, pdf_params=None, n=N_UP, **bins):
    """Chi-square test of bsdf_sample against bsdf_pdf (of pdf_params, if given) on
    SphericalBins(**bins)."""
    def sample(u):
        s = brdf.bsdf_sample(p, n, v, u)
        # delta picks are not part of the density: report them as rejected
        return np.where((s.valid & ~s.delta)[:, None], s.wi, 0.0)

    q = p if pdf_params is None else pdf_params
    return ChiSquareTest(SphericalBins(**bins), sample, lambda d: brdf.bsdf_pdf(q, n, v, d),
                         u_dim=3)


# --- frames --------------------------------------------------------------------------

def test_frame_from_normal_is_orthonormal_everywhere():
    rng = np.random.default_rng(0)
    n = frames.safe_normalize(rng.normal(size=(2000, 3)))
    n = np.concatenate([n, [[0, 0, 1.0], [0, 0, -1.0], [1.0, 0, -0.0], [1e-9, 0, -1.0],
                            [0, 1.0, 0.0], [1.0, 0, 0]]])
    t, b = frames.frame_from_normal(n)
    for a, c in ((t, b), (t, n), (b, n)):
        assert np.abs(frames.dot(a, c)).max() < 1e-12
    for a in (t, b):
        assert np.abs(frames.dot(a, a) - 1).max() < 1e-12
    assert np.abs(np.cross(t, b) - n).max() < 1e-12          # right-handed
    wo = frames.safe_normalize(rng.normal(size=n.shape))
    r = frames.reflect(wo, n)
    assert np.allclose(frames.dot(r, n), frames.dot(wo, n))
    assert np.allclose(r + wo, 2 * frames.dot(wo, n)[:, None] * n)


# --- chi-square: sampler against pdf ---------------------------------------------------

CHI2_CASES = [
    # id, params, view angle, extra chi2 options (axis None = mirror direction)
    ("lambert", params(DIFFUSE), 30, dict(axis=(0, 0, 1))),
    ("ggx0.05-normal", params(GLOSSY, rough=0.05), 0, dict(warp=0.05 ** 2, sub=16)),
    ("ggx0.05-85deg", params(GLOSSY, rough=0.05), 85, dict(warp=0.05 ** 2, sub=16)),
    ("ggx0.3-normal", params(GLOSSY, rough=0.3), 0, dict(warp=0.3 ** 2, sub=16)),
    ("ggx0.3-85deg", params(GLOSSY, rough=0.3), 85, dict(warp=0.3 ** 2, sub=16)),
    # broad lobes: bins about n, so the horizon lies on a bin boundary
    ("ggx1.0-normal", params(GLOSSY, rough=1.0), 0, dict(axis=(0, 0, 1))),
    ("ggx1.0-85deg", params(GLOSSY, rough=1.0), 85, dict(axis=(0, 0, 1))),
    ("principled-dielectric", params(PRINCIPLED, rough=0.3), 45, dict(warp=0.15, sub=16)),
    ("principled-metal", params(PRINCIPLED, (0.9, 0.5, 0.2), rough=0.3, metal=1.0), 45,
     dict(warp=0.15, sub=16)),
    ("principled-mixed", params(PRINCIPLED, (0.9, 0.5, 0.2), rough=0.2, metal=0.5), 70,
     dict(warp=0.1, sub=16)),
    ("principled-rough-grazing", params(PRINCIPLED, (0.2, 0.6, 0.3), rough=0.8, metal=0.3), 80,
     dict(axis=(0, 0, 1))),
]


@pytest.mark.parametrize("p,deg,kw", [c[1:] for c in CHI2_CASES], ids=[c[0] for c in CHI2_CASES])
def test_chi2_sample_matches_pdf(p, deg, kw, tmp_path):
    v = view(deg, 20.0)
    kw = dict(kw)
    kw.setdefault("axis", mirror(v))
    res = chi2_bsdf(p, v, **kw).check(0.01, out_dir=tmp_path)
    # the rejected share is what the pdf does not cover (reflections below the horizon)
    assert abs(res.pdf_integral + res.rejected_fraction - 1.0) < 5e-3, str(res)


def test_chi2_has_power_on_narrow_lobes():
    """A 4% roughness error must be caught: the warped bins resolve the lobe."""
    v = view(30)
    s_p, pdf_p = params(GLOSSY, rough=0.05), params(GLOSSY, rough=0.052)
    res = chi2_bsdf(s_p, v, pdf_p, axis=mirror(v), warp=0.05 ** 2, sub=16).run()
    assert res.p_value < 1e-6, str(res)


def test_chi2_principled_with_delta_lobe_counts_delta_as_rejected(tmp_path):
    """Roughness 0: the density covers only the diffuse share; the rest is the mirror."""
    p = params(PRINCIPLED, rough=0.0, metal=0.3, color=(0.5, 0.7, 0.2))
    v = view(50)
    res = chi2_bsdf(p, v, axis=(0, 0, 1)).check(0.01, out_dir=tmp_path)
    p_d, p_s = brdf.lobe_probabilities(p, N_UP, v)
    assert abs(res.pdf_integral - float(p_d)) < 2e-3
    assert abs(res.rejected_fraction - float(p_s)) < 5e-3


# --- pdf normalisation ---------------------------------------------------------------

def valid_fraction(p, v, n_samples=200_000, seed=5):
    s = brdf.bsdf_sample(p, N_UP, v, np.random.default_rng(seed).random((n_samples, 3)))
    return float((s.valid & ~s.delta).mean())


@pytest.mark.parametrize("deg", [0, 45, 80])
def test_lambert_pdf_integrates_to_one(deg):
    p, v = params(DIFFUSE), view(deg)
    assert abs(sphere_integral(lambda d: brdf.bsdf_pdf(p, N_UP, v, d)) - 1.0) < 1e-3


@pytest.mark.parametrize("p,deg,warp", [
    (params(GLOSSY, rough=0.1), 0, 0.01),
    (params(GLOSSY, rough=0.5), 30, 0.25),
    (params(GLOSSY, rough=1.0), 60, None),
    (params(PRINCIPLED, (0.3, 0.3, 0.8), rough=0.4, metal=0.2), 70, 0.16),
])
def test_pdf_integrates_to_share_of_directions_above_horizon(p, deg, warp):
    """Integral of pdf = 1 - (reflections lost below the horizon), measured by the sampler."""
    v = view(deg)
    axis = (0, 0, 1) if warp is None else mirror(v)
    integral = sphere_integral(lambda d: brdf.bsdf_pdf(p, N_UP, v, d), axis=axis, warp=warp,
                               sub=16)
    frac = valid_fraction(p, v)
    assert integral <= 1.0 + 1e-3
    assert abs(integral - frac) < 4 * math.sqrt(frac * (1 - frac) / 200_000) + 2e-3
    if deg == 0:
        assert integral > 0.999          # nothing is lost at normal incidence for a narrow lobe


def test_pdf_integrates_to_diffuse_share_when_lobe_is_delta():
    p, v = params(PRINCIPLED, rough=0.0), view(30)
    p_d, _ = brdf.lobe_probabilities(p, N_UP, v)
    assert 0.0 < p_d < 1.0
    assert abs(sphere_integral(lambda d: brdf.bsdf_pdf(p, N_UP, v, d)) - float(p_d)) < 1e-3


# --- sample weights ------------------------------------------------------------------

def random_batch(n, seed=0):
    rng = np.random.default_rng(seed)
    kind = rng.integers(0, 3, n)
    rough = rng.choice([0.0, 0.002, 0.02, 0.3, 0.7, 1.0], n)
    p = brdf.SurfaceParams(kind=kind, base_color=rng.random((n, 3)), roughness=rough,
                           metallic=rng.choice([0.0, 1.0, rng.random()], n),
                           ior=rng.uniform(1.0, 2.5, n))
    nrm = frames.safe_normalize(rng.normal(size=(n, 3)))
    wo = frames.safe_normalize(rng.normal(size=(n, 3)))
    wo = np.where(frames.dot(wo, nrm)[:, None] < 0, -wo, wo)
    return p, nrm, wo, rng.random((n, 3))


def test_sample_weight_is_eval_over_pdf_for_non_delta_samples():
    p, nrm, wo, u = random_batch(20_000)
    s = brdf.bsdf_sample(p, nrm, wo, u)
    smooth = s.valid & ~s.delta
    assert smooth.sum() > 10_000 and s.delta.sum() > 1000
    ev, pdf = brdf.bsdf_eval(p, nrm, wo, s.wi), brdf.bsdf_pdf(p, nrm, wo, s.wi)
    # pdf ~ 1e6 at roughness 0.02: re-normalising wi moves it by ~1e-8 relative
    assert np.allclose(s.pdf[smooth], pdf[smooth], rtol=1e-6)
    assert np.allclose(s.weight[smooth], ev[smooth] / pdf[smooth, None], rtol=1e-6)
    assert (s.pdf[s.delta] == 0).all()
    assert (s.weight[~s.valid] == 0).all()
    assert np.allclose(frames.dot(s.wi, s.wi), 1.0)
    eval_pdf = brdf.bsdf_eval_pdf(p, nrm, wo, s.wi)
    assert np.array_equal(eval_pdf[0], ev) and np.array_equal(eval_pdf[1], pdf)


def test_broadcasting_matches_pointwise_calls():
    mats = Materials.from_list([
        dict(kind=DIFFUSE, base_color=(0.8, 0.2, 0.1)),
        dict(kind=GLOSSY, base_color=(0.9, 0.9, 0.5), roughness=0.25),
        dict(kind=PRINCIPLED, base_color=(0.1, 0.4, 0.9), roughness=0.5, metallic=0.4, ior=1.45),
        dict(kind=GLOSSY, roughness=0.0)])
    ids = np.array([0, 1, 2, 3, 2])
    p = brdf.SurfaceParams.from_materials(mats, ids)
    assert p.base_color.shape == (5, 3) and p.roughness.shape == (5,)
    pe = p.expand()
    assert pe.base_color.shape == (5, 1, 3) and pe.kind.shape == (5, 1)
    rng = np.random.default_rng(2)
    nrm = frames.safe_normalize(rng.normal(size=(5, 3)) + [0, 0, 3])
    wo = frames.safe_normalize(nrm + 0.5 * rng.normal(size=(5, 3)))
    wi = frames.safe_normalize(rng.normal(size=(5, 7, 3)))
    u = rng.random((5, 7, 3))
    ev = brdf.bsdf_eval(pe, nrm[:, None], wo[:, None], wi)
    pdf = brdf.bsdf_pdf(pe, nrm[:, None], wo[:, None], wi)
    s = brdf.bsdf_sample(pe, nrm[:, None], wo[:, None], u)
    assert ev.shape == (5, 7, 3) and pdf.shape == (5, 7)
    assert s.wi.shape == (5, 7, 3) and s.weight.shape == (5, 7, 3) and s.valid.shape == (5, 7)
    assert brdf.albedo(p, nrm, wo).shape == (5, 3)
    for i in range(5):
        pi = brdf.SurfaceParams(mats.kind[ids[i]], mats.base_color[ids[i]], mats.roughness[ids[i]],
                                mats.metallic[ids[i]], mats.ior[ids[i]])
        assert np.allclose(brdf.bsdf_eval(pi, nrm[i], wo[i], wi[i]), ev[i])
        assert np.allclose(brdf.bsdf_sample(pi, nrm[i], wo[i], u[i]).weight, s.weight[i])


# --- energy --------------------------------------------------------------------------

@pytest.mark.parametrize("deg", [0, 50, 85])
def test_white_furnace_lambert(deg):
    p, v = params(DIFFUSE, color=(1, 1, 1)), view(deg)
    e = sphere_integral(lambda d: brdf.bsdf_eval(p, N_UP, v, d)[..., 0])
    assert abs(e - 1.0) < 1e-3


# Single-scatter GGX albedo E(mu, roughness) from Cycles' own table ggx_E
# (intern/cycles/scene/shader.tables, made by app/cycles_precompute.cpp from
# bsdf_microfacet_ggx_sample): a separable G1*G1 or a wrong alpha mapping misses these.
CYCLES_GGX_E = [(1.0, 1.0, 0.306853), (1.0, 15 / 31, 0.926694), (7 / 31, 1.0, 0.618009),
                (7 / 31, 15 / 31, 0.847186), (1 / 31, 1.0, 0.888220)]


@pytest.mark.parametrize("mu,rough,expected", CYCLES_GGX_E)
def test_ggx_albedo_matches_cycles_table(mu, rough, expected):
    p = params(GLOSSY, color=(1, 1, 1), rough=rough)
    v = np.array([math.sqrt(1 - mu * mu), 0.0, mu])
    quad = sphere_integral(lambda d: brdf.bsdf_eval(p, N_UP, v, d)[..., 0], sub=16)
    s = brdf.bsdf_sample(p, N_UP, v, np.random.default_rng(1).random((200_000, 3)))
    mc = float(s.weight[:, 0].mean())
    assert abs(quad - expected) < 3e-3
    assert abs(mc - quad) < 3e-3           # sampler weights and eval agree on the integral


@pytest.mark.parametrize("deg", [0, 60, 85])
def test_ggx_white_furnace_bounded_and_dropping_with_roughness(deg):
    v = view(deg)
    energies = []
    for rough in (0.05, 0.3, 0.6, 1.0):
        p = params(GLOSSY, color=(1, 1, 1), rough=rough)
        warp = rough * rough if rough < 0.5 else None
        axis = mirror(v) if warp else (0, 0, 1)
        energies.append(sphere_integral(lambda d: brdf.bsdf_eval(p, N_UP, v, d)[..., 0],
                                        axis=axis, warp=warp, sub=16))
    assert all(e <= 1.0 + 1e-3 for e in energies), energies
    assert energies[0] > 0.99, energies                       # near-mirror keeps everything
    assert energies[-1] < 0.9, energies                       # single scattering loses energy
    if deg < 80:   # at grazing views E(roughness) is not monotonic (0.886 at 0.3, 0.896 at 0.4)
        assert all(a >= b - 1e-3 for a, b in zip(energies, energies[1:])), energies


@pytest.mark.parametrize("rough,deg", [(0.2, 20), (0.6, 70), (1.0, 85)])
def test_principled_white_conserves_energy(rough, deg):
    p, v = params(PRINCIPLED, color=(1, 1, 1), rough=rough), view(deg)
    d, s = brdf.lobe_albedo(p, N_UP, v)
    assert np.allclose(d + s, 1.0)              # layering: diffuse gets exactly 1 - E_spec
    e = sphere_integral(lambda x: brdf.bsdf_eval(p, N_UP, v, x)[..., 0], sub=16)
    assert 0.5 < e <= 1.0 + 1e-3


def test_reciprocity():
    rng = np.random.default_rng(4)
    a = frames.safe_normalize(rng.normal(size=(5000, 3)) * [1, 1, 0.3] + [0, 0, 0.8])
    b = frames.safe_normalize(rng.normal(size=(5000, 3)) * [1, 1, 0.3] + [0, 0, 0.8])
    ca, cb = a[:, 2], b[:, 2]
    up = (ca > 1e-3) & (cb > 1e-3)
    for p in (params(GLOSSY, (0.7, 0.8, 0.9), rough=0.4),
              params(PRINCIPLED, (0.9, 0.6, 0.3), rough=0.4, metal=1.0)):
        f_ab = brdf.bsdf_eval(p, N_UP, a, b) / cb[:, None]
        f_ba = brdf.bsdf_eval(p, N_UP, b, a) / ca[:, None]
        assert np.allclose(f_ab[up], f_ba[up], rtol=1e-9, atol=0)
        assert (f_ab[up] > 0).all()


# --- spot checks against Cycles' formulas --------------------------------------------

def test_ggx_value_by_hand():
    """Roughness 0.5: alpha = 0.25; view 30 deg, light 60 deg on the opposite side."""
    a2 = 0.25 ** 2
    tv, tl = math.radians(30), math.radians(60)
    v = np.array([math.sin(tv), 0, math.cos(tv)])
    l = np.array([-math.sin(tl), 0, math.cos(tl)])
    h = (v + l) / np.linalg.norm(v + l)
    c = h[2]
    d = a2 / (math.pi * ((a2 - 1) * c * c + 1) ** 2)
    lam = [0.5 * (-1 + math.sqrt(1 + a2 * math.tan(t) ** 2)) for t in (tv, tl)]
    g2 = 1 / (1 + lam[0] + lam[1])                   # height-correlated Smith
    color = np.array([0.2, 0.5, 1.0])
    expected = color * d * g2 / (4 * math.cos(tv))   # f * cos(light) = D G2 / (4 cos(view))
    p = params(GLOSSY, color, rough=0.5)
    assert np.allclose(brdf.bsdf_eval(p, N_UP, v, l), expected, rtol=1e-12)
    pdf = d / (4 * math.cos(tv)) / (1 + lam[0])      # VNDF: D G1(v) / (4 cos(view))
    assert math.isclose(float(brdf.bsdf_pdf(p, N_UP, v, l)), pdf, rel_tol=1e-12)
    # metallic Principled: Schlick (F82-tint at white tint) with f0 = base colour
    pm = params(PRINCIPLED, color, rough=0.5, metal=1.0)
    schlick = color + (1 - color) * (1 - float(v @ h)) ** 5
    assert np.allclose(brdf.bsdf_eval(pm, N_UP, v, l), schlick * d * g2 / (4 * math.cos(tv)))


def cycles_fresnel_dielectric_cos(c, eta):
    """Walter et al.'s form, as in Cycles' fresnel_dielectric_cos (different algebra)."""
    g = math.sqrt(eta * eta - 1 + c * c)
    a = (g - c) / (g + c)
    b = (c * (g + c) - 1) / (c * (g - c) + 1)
    return 0.5 * a * a * (1 + b * b)


@pytest.mark.parametrize("ior", [1.01, 1.33, 1.5, 2.4, 10.0])
def test_fresnel_dielectric(ior):
    cs = np.array([1.0, 0.9, 0.5, 0.2, 0.05])
    ref = [cycles_fresnel_dielectric_cos(c, ior) for c in cs]
    assert np.allclose(brdf.fresnel_dielectric(cs, ior), ref, rtol=1e-10)
    assert math.isclose(float(brdf.fresnel_dielectric(1.0, ior)), ((ior - 1) / (ior + 1)) ** 2)
    assert float(brdf.fresnel_dielectric(0.0, ior)) == pytest.approx(1.0)
    assert (brdf.fresnel_principled_dielectric(cs, ior) >= brdf.f0_from_ior(ior) - 1e-15).all()


def test_albedo_table_singular_column_is_exact_fresnel():
    """Roughness-0 column of the s table: mirror reflection, s = (F(mu) - F0) / (1 - F0)."""
    t_ior, _ = brdf.albedo_tables()
    grid = np.arange(16) / 15
    mu = np.clip(grid, 1e-4, 1.0)
    z = np.clip(grid, 1e-4, 0.99)
    ior = brdf.ior_from_f0(z ** 4).astype(np.float32).astype(np.float64)
    f0 = z ** 4
    exact = np.clip((brdf.fresnel_dielectric(mu[None, :], ior[:, None]) - f0[:, None])
                    / (1 - f0[:, None]), 0, 1)
    exact[0] = 0.0                                   # ior == 1 in float32: no reflection
    assert np.allclose(t_ior[:, :, 0], exact, atol=1e-6)


# A few cells of Cycles' table ggx_gen_schlick_ior_s, [z][mu][roughness] (shader.tables)
CYCLES_GEN_SCHLICK_IOR_S = [((3, 2, 5), 0.138766), ((6, 8, 10), 0.021907),
                            ((10, 0, 15), 0.044528), ((4, 4, 4), 0.106492)]


def test_albedo_table_matches_cycles_cells():
    t_ior, _ = brdf.albedo_tables()
    for idx, value in CYCLES_GEN_SCHLICK_IOR_S:
        assert abs(t_ior[idx] - value) < 5e-3, (idx, t_ior[idx], value)


def test_principled_smooth_dielectric_diffuse_weight():
    """Roughness 0: diffuse = base (1 - metallic)(1 - F(cos_v)), table read on a grid row."""
    mu = 12 / 15
    v = np.array([math.sqrt(1 - mu * mu), 0, mu])
    l = view(40, 180)
    base = np.array([0.6, 0.3, 0.9])
    for ior in (1.5, 2.0):
        p = params(PRINCIPLED, base, rough=0.0, metal=0.25, ior=ior)
        fr = cycles_fresnel_dielectric_cos(mu, ior)
        expected = base * 0.75 * (1 - fr) * l[2] / math.pi
        # ior off the table's z grid: linear interpolation in z costs a little accuracy
        assert np.allclose(brdf.bsdf_eval(p, N_UP, v, l), expected, rtol=3e-3)


# --- delta lobes ---------------------------------------------------------------------

def test_glossy_roughness_zero_is_a_mirror_with_weight_color():
    color = np.array([0.2, 0.5, 0.9])
    p, v = params(GLOSSY, color, rough=0.0), view(40, 70)
    s = brdf.bsdf_sample(p, N_UP, v, np.random.default_rng(0).random((1000, 3)))
    assert s.delta.all() and s.valid.all()
    assert np.allclose(s.weight, color) and (s.pdf == 0).all()
    assert np.allclose(s.wi, mirror(v))
    wi = frames.safe_normalize(np.random.default_rng(1).normal(size=(100, 3)))
    assert (brdf.bsdf_eval(p, N_UP, v, wi) == 0).all()
    assert (brdf.bsdf_pdf(p, N_UP, v, wi) == 0).all()
    assert bool(p.is_delta)


def test_singular_threshold_matches_cycles():
    # alpha_x * alpha_y = roughness^4 <= 2e-10  <=>  roughness <= 0.0037606
    assert bool(params(GLOSSY, rough=0.00376).is_delta)
    assert not bool(params(GLOSSY, rough=0.00377).is_delta)
    assert not bool(params(DIFFUSE, rough=0.0).is_delta)
    v = view(30)
    s = brdf.bsdf_sample(params(GLOSSY, rough=0.00377), N_UP, v,
                         np.random.default_rng(0).random((1000, 3)))
    assert not s.delta.any() and s.valid.all() and np.isfinite(s.weight).all()
    # a very narrow (but heavy-tailed) lobe around the mirror direction
    assert np.median(np.linalg.norm(s.wi - mirror(v), axis=-1)) < 1e-4


def test_principled_delta_weights():
    v = view(55)
    cos_v = v[2]
    u = np.random.default_rng(3).random((4000, 3))
    # dielectric: delta throughput is the exact Fresnel at the view angle
    p = params(PRINCIPLED, (0.5, 0.5, 0.5), rough=0.0, ior=1.5)
    s = brdf.bsdf_sample(p, N_UP, v, u)
    _, p_s = brdf.lobe_probabilities(p, N_UP, v)
    assert 0 < s.delta.mean() < 1
    assert abs(s.delta.mean() - float(p_s)) < 0.03
    assert np.allclose(s.weight[s.delta] * float(p_s), cycles_fresnel_dielectric_cos(cos_v, 1.5))
    assert np.allclose(s.wi[s.delta], mirror(v))
    # metal: Schlick with the base colour, all samples delta
    c = np.array([0.9, 0.6, 0.2])
    s = brdf.bsdf_sample(params(PRINCIPLED, c, rough=0.0, metal=1.0), N_UP, v, u)
    assert s.delta.all()
    assert np.allclose(s.weight, c + (1 - c) * (1 - cos_v) ** 5)


def test_delta_lobe_for_exact_evaluation():
    """delta_lobe gives the mirror's full throughput: E[sample weight over delta picks]."""
    mats = Materials.from_list([
        dict(kind=GLOSSY, base_color=(0.2, 0.5, 0.9), roughness=0.0),
        dict(kind=PRINCIPLED, base_color=(0.9, 0.6, 0.2), roughness=0.002, metallic=0.4),
        dict(kind=GLOSSY, roughness=0.3), dict(kind=DIFFUSE, roughness=0.0)])
    table = brdf.SurfaceParams.from_materials(mats, np.arange(4))
    assert list(brdf.has_delta_lobe(table)) == [True, True, False, False]
    p = table.take(np.array([0, 1, 2, 3, 1])).expand()
    assert p.kind.shape == (5, 1) and p.take(slice(1, 3)).base_color.shape == (2, 1, 3)
    nrm = np.broadcast_to(N_UP, (5, 1, 3))
    wo = np.array([view(30), view(60), view(30), view(30), view(-100)])[:, None]
    wi, thr, mask = brdf.delta_lobe(p, nrm, wo)
    assert wi.shape == (5, 1, 3) and thr.shape == (5, 1, 3) and mask.shape == (5, 1)
    assert list(mask[:, 0]) == [True, True, False, False, False]   # last: view below n
    assert np.allclose(wi[0, 0], mirror(view(30))) and np.allclose(thr[0, 0], [0.2, 0.5, 0.9])
    assert (thr[~mask] == 0).all()
    s = brdf.bsdf_sample(p, nrm, wo, np.random.default_rng(0).random((5, 20_000, 3)))
    delta_mean = np.where(s.delta[..., None], s.weight, 0).mean(axis=1)
    assert np.allclose(delta_mean[:4], thr[:4, 0], atol=0.02)


# --- albedo --------------------------------------------------------------------------

def test_albedo_estimates():
    v = view(35)
    c = np.array([0.3, 0.6, 0.9])
    assert np.allclose(brdf.albedo(params(DIFFUSE, c), N_UP, v), c)
    assert np.allclose(brdf.albedo(params(GLOSSY, c, rough=0.3), N_UP, v), c)
    d, s = brdf.lobe_albedo(params(PRINCIPLED, c, rough=0.3, metal=1.0), N_UP, v)
    assert np.allclose(d, 0) and (s >= c - 1e-9).all() and (s <= 1).all()
    d, s = brdf.lobe_albedo(params(PRINCIPLED, c, rough=0.3, ior=1.0), N_UP, v)
    assert np.allclose(s, 0) and np.allclose(d, c)      # ior 1: no specular layer


# --- extremes ------------------------------------------------------------------------

def all_finite(*arrays):
    return all(np.isfinite(np.asarray(a, np.float64)).all() for a in arrays)


@pytest.mark.parametrize("rough", [0.0, 0.003, 0.0038, 0.05, 1.0])
@pytest.mark.parametrize("kind", [DIFFUSE, GLOSSY, PRINCIPLED])
def test_grazing_and_backfacing_views_are_finite(rough, kind):
    p = params(kind, (1, 1, 1), rough=rough, metal=0.5)
    u = np.random.default_rng(0).random((2000, 3))
    for cos_v in (1.0, 1e-3, 1e-9, 0.0, -1e-9, -0.3):
        v = np.array([math.sqrt(max(0.0, 1 - cos_v ** 2)), 0.0, cos_v])
        s = brdf.bsdf_sample(p, N_UP, v, u)
        ev, pdf = brdf.bsdf_eval(p, N_UP, v, s.wi), brdf.bsdf_pdf(p, N_UP, v, s.wi)
        assert all_finite(s.wi, s.weight, s.pdf, ev, pdf, brdf.albedo(p, N_UP, v))
        assert (s.weight >= 0).all() and (pdf >= 0).all()
        assert (s.weight[~s.valid] == 0).all()
        if kind == GLOSSY:
            assert s.weight.max() <= 1.0 + 1e-9        # white GGX: weight = G2 / G1 <= 1
        if cos_v <= 0 and kind == GLOSSY:
            assert not s.valid.any() and (ev == 0).all() and (pdf == 0).all()


def test_backfacing_view_lambert_follows_cycles():
    """Cycles' Lambert ignores the view side; microfacet lobes do not."""
    v, l = np.array([0.8, 0.0, -0.6]), view(30, 90)
    ev = brdf.bsdf_eval(params(DIFFUSE, (1, 1, 1)), N_UP, v, l)
    expected = l[2] / math.pi if brdf.DIFFUSE_ACCEPTS_BACKFACING_VIEW else 0.0
    assert np.allclose(ev, expected)
    assert (brdf.bsdf_eval(params(GLOSSY, rough=0.5), N_UP, v, l) == 0).all()


def test_degenerate_inputs_are_finite():
    p = params(PRINCIPLED, (1, 1, 1), rough=0.4, metal=0.5)
    rng = np.random.default_rng(0)
    u = rng.random((64, 3))
    u[0], u[1] = 0.0, np.nextafter(1.0, 0.0)
    bad = [np.zeros(3), np.array([1e-300, 0, 0]), np.array([np.nan, 0, 1]),
           np.array([np.inf, 0, 0]), np.array([0, 0, 1.0])]
    for n in bad:
        for v in bad:
            s = brdf.bsdf_sample(p, n, v, u)
            for wi in bad + [s.wi]:
                assert all_finite(s.wi, s.weight, s.pdf, brdf.bsdf_eval(p, n, v, wi),
                                  brdf.bsdf_pdf(p, n, v, wi), brdf.albedo(p, n, v))
    # float32 inputs, unnormalised vectors and out-of-range parameters
    q = brdf.SurfaceParams(np.array([0, 1, 2]), np.array([[2, -1, 0.5]] * 3, np.float32),
                           np.array([-0.5, 1.5, np.nan], np.float32),
                           np.array([2, -1, 0.5], np.float32), np.array([0.5, 1, 1e6], np.float32))
    n3 = np.array([[0, 0, 3]] * 3, np.float32)
    v3 = np.array([[1, 0, 1]] * 3, np.float32)
    s = brdf.bsdf_sample(q, n3, v3, rng.random((3, 3)))
    assert all_finite(s.weight, brdf.bsdf_eval(q, n3, v3, s.wi), brdf.albedo(q, n3, v3))
