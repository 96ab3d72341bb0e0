"""Sampling strategies: how a shading point picks the directions it sends shadow rays along.

A *technique* draws directions with a known density (`sample`, `pdf`). A *strategy* is
a list of techniques, each drawing n_i directions per camera sample (the light samples,
or a share of them), combined with multiple importance sampling (claim 15's estimator
with MIS weights):

    contribution_i = f(wi) * L(wi) * w_i(wi) / p_i(wi),   w_i = heuristic over all n_j p_j

A `Mixture` of techniques is itself a technique (one-sample MIS with the balance
heuristic: the pdf is the weighted sum), which is how a defensive share of BSDF sampling
keeps a product sampler unbiased where its approximation is zero.

Delta (mirror) lobes are excluded here: no technique can sample them with a density, so
the integrator evaluates them exactly with their single reflection ray.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from . import brdf, jit, light_samples_compiled
from .pixel_sampler import PixelTechnique
from .region_sampler import RegionTechnique
from .frames import frame_from_normal, safe_normalize, to_world
from .shading import DirectionSamples, ShadingPoints
from .sun import in_cone

STRATEGIES = ("regions", "env", "brdf", "mis", "pixel")
# the sample dimensions each technique owns; it draws only the first `dims` of them
DIMS_PER_TECHNIQUE = 4
# light samples per technique per camera sample when neither the settings nor a pilot
# (core/strategy_choice.py) give a count
DEFAULT_LIGHT_SAMPLES = 2


def technique_dims(technique) -> int:
    """How many of its DIMS_PER_TECHNIQUE dimensions a technique's sample() reads."""
    return getattr(technique, "dims", DIMS_PER_TECHNIQUE)


class EnvironmentTechnique:
    """Environment importance sampling: independent of the shading point."""
    name = "env"
    dims = 2

    def __init__(self, sampler):
        self.sampler = sampler

    def prepare(self, points: ShadingPoints) -> None:
        pass

    def sample(self, points: ShadingPoints, u: np.ndarray) -> DirectionSamples:
        wi, pdf = self.sampler.sample(u[..., :2])
        return DirectionSamples(wi, pdf)

    def pdf(self, points: ShadingPoints, wi: np.ndarray) -> np.ndarray:
        return self.sampler.pdf(wi)


class BsdfTechnique:
    """BSDF importance sampling. Delta picks carry no density and are dropped (pdf 0):
    the integrator adds delta lobes exactly."""
    name = "brdf"
    dims = 3
    # its directions are Cycles' next path segment, not a light's shadow ray: objects
    # that cast no shadow still stop them (core/cutouts.py)
    continues_path = True

    def prepare(self, points: ShadingPoints) -> None:
        pass

    def sample(self, points: ShadingPoints, u: np.ndarray) -> DirectionSamples:
        # the direction from this technique's first two numbers, the lobe choice from the
        # third: the first pair is the best stratified one of core/sobol.py's sets
        s = brdf.sample_prepared(points.bsdf, u[..., (2, 0, 1)])
        keep = s.valid & ~s.delta & (s.pdf > 0)
        pdf = np.where(keep, s.pdf, 0.0)
        value = s.weight * pdf[..., None]
        return DirectionSamples(s.wi, pdf, value)

    def pdf(self, points: ShadingPoints, wi: np.ndarray) -> np.ndarray:
        return points.eval_pdf(wi)[1]


class SunTechnique:
    """Uniform sampling of the suns' cones (core/sun.py), each sun picked with probability
    proportional to its power."""
    name = "sun"
    dims = 3

    def __init__(self, suns: list):
        if not suns or any(s.is_delta for s in suns):
            raise ValueError("SunTechnique needs suns of non-zero angle")
        self.suns = suns
        power = np.array([max(s.power, 0.0) for s in suns])
        if not power.sum() > 0:
            power = np.ones(len(suns))
        self.choice = power / power.sum()
        self._cdf = np.cumsum(self.choice)
        self._cdf[-1] = 1.0
        self._axes = np.array([s.direction for s in suns])                     # (m, 3)
        self._one_minus_cos = np.array([s.one_minus_cos for s in suns])        # (m,)
        self._density = 1.0 / (2.0 * np.pi * self._one_minus_cos)             # cone pdf

    def prepare(self, points: ShadingPoints) -> None:
        pass

    def sample(self, points: ShadingPoints, u: np.ndarray) -> DirectionSamples:
        u = np.asarray(u, np.float64)
        k = np.minimum(np.searchsorted(self._cdf, u[..., 2], side="right"), len(self.suns) - 1)
        omc = self._one_minus_cos[k]
        # uniform in the cone: 1 - cos t uniform in [0, 1 - cos θ]
        one_minus_z = u[..., 0] * omc
        z = 1.0 - one_minus_z
        r = np.sqrt(np.maximum(one_minus_z * (2.0 - one_minus_z), 0.0))
        phi = 2.0 * np.pi * u[..., 1]
        axis = self._axes[k]
        t, b = frame_from_normal(axis)
        local = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
        wi = safe_normalize(to_world(local, t, b, axis))
        return DirectionSamples(wi, self.pdf(points, wi))

    def pdf(self, points: ShadingPoints, wi: np.ndarray) -> np.ndarray:
        out = np.zeros(np.shape(wi)[:-1])
        for sun, p, density in zip(self.suns, self.choice, self._density):
            out = out + np.where(in_cone(wi, sun), p * density, 0.0)
        return out


class Mixture:
    """Pick one of several techniques with fixed probabilities; pdf is the mixture's."""

    def __init__(self, parts: list, weights: list[float]):
        w = np.asarray(weights, np.float64)
        self.parts, self.weights = parts, w / w.sum()
        self.cdf = np.cumsum(self.weights)
        self.name = "+".join(f"{p.name}:{wt:.2f}" for p, wt in zip(parts, self.weights))

    def prepare(self, points: ShadingPoints) -> None:
        for p in self.parts:
            p.prepare(points)

    def sample(self, points: ShadingPoints, u: np.ndarray) -> DirectionSamples:
        choice = np.minimum(np.searchsorted(self.cdf, u[..., 0], side="right"), len(self.parts) - 1)
        lo = np.concatenate([[0.0], self.cdf])[choice]
        # reuse the choosing number, renormalised inside its interval (claim 8's trick)
        u_re = u.copy()
        u_re[..., 0] = np.clip((u[..., 0] - lo) / self.weights[choice], 0.0, np.nextafter(1.0, 0))
        u_re = np.concatenate([u_re[..., 1:], u_re[..., :1]], axis=-1)
        wi = np.zeros(u.shape[:-1] + (3,))
        valid = np.zeros(u.shape[:-1], bool)
        for i, part in enumerate(self.parts):
            # every part samples the whole batch: cheaper in NumPy than gathering subsets
            # for the few techniques a mixture holds
            s = part.sample(points, u_re)
            mine = choice == i
            wi = np.where(mine[..., None], s.wi, wi)
            valid |= mine & (s.pdf > 0)
        # a part's failed sample (e.g. a reflection below the horizon) stays a failure:
        # it must not borrow the other parts' density at wherever it points
        wi = np.where(valid[..., None], wi, 0.0)
        return DirectionSamples(wi, np.where(valid, self.pdf(points, wi), 0.0))

    def pdf(self, points: ShadingPoints, wi: np.ndarray) -> np.ndarray:
        total = np.zeros(wi.shape[:-1])
        for part, w in zip(self.parts, self.weights):
            total = total + w * part.pdf(points, wi)
        return total


@dataclasses.dataclass
class Strategy:
    name: str
    techniques: list
    heuristic: str = "balance"   # or "power"
    # directions each technique draws per camera sample (they share the point's setup)
    light_samples: int = DEFAULT_LIGHT_SAMPLES
    # per technique, the share of light_samples it draws (None: every one draws them all);
    # the MIS weights count each technique's samples (Veach's n_i p_i)
    shares: Optional[tuple] = None

    def counts(self) -> list[int]:
        """The directions each technique draws per camera sample."""
        return split_counts(self.light_samples, self.shares, len(self.techniques))

    def technique_names(self) -> list[str]:
        return [getattr(t, "name", type(t).__name__) for t in self.techniques]

    def mis_weight(self, own: np.ndarray, all_pdfs: list[np.ndarray]) -> np.ndarray:
        if len(all_pdfs) == 1:
            return (own > 0).astype(np.float64)
        if self.heuristic == "balance":
            den = sum(all_pdfs)
            return np.where(den > 0, own / np.where(den > 0, den, 1.0), 0.0)
        den = sum(p * p for p in all_pdfs)
        return np.where(den > 0, own * own / np.where(den > 0, den, 1.0), 0.0)


def split_counts(light_samples: int, shares, techniques: int) -> list[int]:
    """Directions per technique of `techniques` when each draws its share of
    `light_samples` (shares None: all of them; a missing share is 1), at least one."""
    k = int(light_samples)
    shares = list(shares or ()) + [1.0] * (techniques - len(shares or ()))
    return [max(1, int(round(k * s))) for s in shares[:techniques]]


def make_strategy(name: str, environment, settings, region_plan=None,
                  visibility=None, suns=()) -> Strategy:
    """Build the named strategy for a scene's Environment. `settings` (core.settings'
    RenderSettings) supplies the heuristic and the samplers' sizes; `regions` needs the
    scene's RegionPlan (core.region_plan) and takes an optional TriangleVisibility
    (core.visibility_cache) for its weights. Suns of non-zero angle (core.sun) add a
    technique sampling their cones to any strategy."""
    strategy = _strategy_named(name, environment, settings, region_plan, visibility)
    # 0 (automatic) is decided by the plan (core/strategy_choice.py)
    strategy.light_samples = int(settings.light_samples) or DEFAULT_LIGHT_SAMPLES
    cones = [s for s in suns if not s.is_delta]
    if cones:
        strategy.techniques.append(SunTechnique(cones))
    return strategy


def _strategy_named(name: str, environment, settings, region_plan, visibility) -> Strategy:
    heuristic = settings.mis_heuristic
    if name == "regions":
        if region_plan is None:
            raise ValueError("the regions strategy needs a region plan")
        # the product sampler, with BSDF sampling (lobes sharper than its triangles or
        # maps) and environment sampling (bright details smaller than its triangles),
        # combined by the settings' MIS heuristic (balance by default)
        regions = RegionTechnique(region_plan, bool(settings.use_horizon_split),
                                  visibility=visibility)
        return Strategy("regions", [regions, BsdfTechnique(),
                                    EnvironmentTechnique(environment.sampler)], heuristic)
    if name == "env":
        return Strategy("env", [EnvironmentTechnique(environment.sampler)], heuristic)
    if name == "brdf":
        return Strategy("brdf", [BsdfTechnique()], heuristic)
    if name == "mis":
        return Strategy("mis", [EnvironmentTechnique(environment.sampler), BsdfTechnique()],
                        heuristic)
    if name == "pixel":
        share = float(settings.defensive_share)
        pixel = PixelTechnique(environment, int(settings.pixel_map_width))
        return Strategy("pixel", [Mixture([pixel, BsdfTechnique()], [1 - share, share])],
                        heuristic)
    raise ValueError(f"unknown strategy {name!r}; choose one of {', '.join(STRATEGIES)}")


def estimate(strategy: Strategy, points: ShadingPoints, environment, u):
    """Per technique: directions (n, k, 3) and unoccluded contributions (n, k, 3).

    u: (n, k, DIMS_PER_TECHNIQUE * len(techniques)) uniforms, or one (n, k_i, dims) array
    per technique (its technique_dims() dimensions and strategy.counts() directions, as
    camera_samples draws them).
    """
    out = []
    techs = strategy.techniques
    counts = strategy.counts()
    for t in techs:
        t.prepare(points)
    for i, t in enumerate(techs):
        ui = u[i] if isinstance(u, (list, tuple)) else \
            u[:, :counts[i], i * DIMS_PER_TECHNIQUE:i * DIMS_PER_TECHNIQUE + technique_dims(t)]
        # environment sampling's draws, and its density at other techniques' draws, come
        # with the radiance along them from one pass over the map
        world = next((j for j, other in enumerate(techs)
                      if j != i and isinstance(other, EnvironmentTechnique)), None)
        if isinstance(t, EnvironmentTechnique):
            wi, pdf, radiance = environment.sample_and_radiance(t.sampler, ui[..., :2])
            s, world = DirectionSamples(wi, pdf), None
        else:
            s = t.sample(points, ui)
            if world is None:
                radiance = environment.radiance(s.wi)
            else:
                radiance, world_pdf = environment.radiance_and_pdf(s.wi, techs[world].sampler)
        f = s.value if s.value is not None else points.eval_pdf(s.wi)[0]
        # a BSDF technique's pdf here reuses the evaluation just made (ShadingPoints keeps it)
        pdfs = [s.pdf if j == i else world_pdf if j == world else techs[j].pdf(points, s.wi)
                for j in range(len(techs))]
        if len(set(counts)) > 1:
            # the others' densities as many times over as they draw against this one: the
            # weights are over n_j p_j and the mean over this technique's n_i
            pdfs = [p if j == i else p * (counts[j] / counts[i]) for j, p in enumerate(pdfs)]
        if jit.enabled and s.wi.ndim == 3:
            out.append((s.wi, _contribution_compiled(strategy, f, radiance, pdfs, i)))
            continue
        w = strategy.mis_weight(s.pdf, pdfs)
        scale = np.where(s.pdf > 0, w / np.where(s.pdf > 0, s.pdf, 1.0), 0.0)
        # a zero weight must not meet an overflowing radiance (0 * inf = NaN)
        with np.errstate(invalid="ignore", over="ignore"):
            c = np.where((scale > 0)[..., None], f * radiance * scale[..., None], 0.0)
        out.append((s.wi, np.where(np.isfinite(c), c, 0.0)))
    return out


def _contribution_compiled(strategy: Strategy, f, radiance, pdfs: list, own: int) -> np.ndarray:
    """estimate()'s f * L * w / p by light_samples_compiled.contribution_kernel."""
    shape = radiance.shape
    out = np.empty(shape)
    light_samples_compiled.contribution_kernel(
        np.require(np.broadcast_to(f, shape), np.float64, ("C", "W")).reshape(-1, 3),
        np.require(radiance, np.float32, ("C", "W")).reshape(-1, 3),
        np.stack([np.broadcast_to(p, shape[:-1]) for p in pdfs]).reshape(len(pdfs), -1)
        .astype(np.float64, copy=False), own, strategy.heuristic == "power", out.reshape(-1, 3))
    return out
