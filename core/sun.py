"""Sun lamps: distant lights that are a cone of directions (or one direction), as Cycles
defines them.

A sun of strength S (W/m², the lamp's colour, temperature and exposure included) and
angle 2θ (Blender's Angle, the disk's angular diameter) has, with Cycles' normalisation
(the lamp's Normalize, on by default), the radiance S / (π sin²θ) inside the cone of
half-angle θ about the direction toward it: its irradiance at normal incidence is then
S, whatever the angle. At angle 0 it is a delta light: a point facing it
receives S · f(ω_sun) cos, which no direction sampler can hit; the shader adds that term
exactly with one shadow ray (`delta_suns`).

core/strategies.py's `SunTechnique` samples the cones uniformly, one more technique
beside the BSDF, environment and region samplers, combined with them by MIS; `Sky` is the
radiance all of them see: the World's plus the suns' cones.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .color import luminance
from .frames import dot3, safe_normalize


@dataclasses.dataclass
class Sun:
    """One sun lamp. `direction` points from the scene toward the sun (world space)."""
    direction: np.ndarray                  # (3,) unit
    strength: np.ndarray                   # (3,) W/m², colour times Strength
    angle: float = 0.0                     # Blender's Angle: the disk's diameter, radians
    visible_to_camera: bool = False        # Cycles' ray visibility, camera (off by default)
    normalized: bool = True                # Blender's Normalize: irradiance S at any angle
    name: str = "Sun"

    @property
    def half_angle(self) -> float:
        return 0.5 * float(self.angle)

    @property
    def is_delta(self) -> bool:
        return self.half_angle <= 0.0

    @property
    def one_minus_cos(self) -> float:
        """1 - cos(half angle), without cancellation at the sun's 0.26°."""
        return 2.0 * np.sin(0.5 * self.half_angle) ** 2

    @property
    def radiance(self) -> np.ndarray:
        """(3,) radiance inside the cone: S / (π sin² θ) when normalised (Cycles divides
        by the disk's area), else S."""
        s = np.asarray(self.strength, np.float64)
        return s / (np.pi * np.sin(self.half_angle) ** 2) if self.normalized else s

    @property
    def power(self) -> float:
        """Luminance of the irradiance it gives a surface facing it (the cone's
        cosine-weighted solid angle is π sin² θ)."""
        return float(luminance(self.radiance)) * np.pi * np.sin(self.half_angle) ** 2


def clean_suns(suns: list, warn) -> list:
    """The suns a render can use: finite unit directions, finite non-negative strength,
    angles in [0, π]; a sun that cannot be repaired is dropped with a warning."""
    out = []
    for sun in suns:
        d = np.asarray(sun.direction, np.float64)
        s = np.asarray(sun.strength, np.float64)
        length = float(np.linalg.norm(d)) if np.isfinite(d).all() else 0.0
        if length < 1e-12:
            warn(f"sun {sun.name!r} has no direction: skipped")
            continue
        if not np.isfinite(s).all() or (s < 0).any():
            warn(f"sun {sun.name!r}: strength {tuple(s)} is not finite and non-negative: skipped")
            continue
        angle = float(sun.angle)
        if not np.isfinite(angle):
            warn(f"sun {sun.name!r}: angle {angle} is not finite: skipped")
            continue
        if not s.any():
            continue            # black: Cycles drops it too
        out.append(dataclasses.replace(sun, direction=d / length, strength=s,
                                       angle=float(np.clip(angle, 0.0, np.pi))))
    return out


class Sky:
    """What a direction sees far away: the World (an Environment) plus the suns' cones.

    `radiance` is what shading sees; `camera_radiance` what camera rays that miss every
    surface see (the World as the camera sees it, and only the suns visible to the
    camera)."""

    def __init__(self, environment, suns: list, camera_environment=None):
        self.environment = environment
        # what camera rays see, where it differs from what lights the scene
        self.camera_environment = camera_environment or environment
        self.suns = [s for s in suns if not s.is_delta]
        self.delta_suns = [s for s in suns if s.is_delta]
        self._seen = [s for s in self.suns if s.visible_to_camera]

    def radiance(self, dirs) -> np.ndarray:
        out = self.environment.radiance(dirs)
        return _add_cones(out, dirs, self.suns)

    def sample_and_radiance(self, sampler, u):
        """(wi, pdf, radiance) of the World's sampler's draws (core/environment.py)."""
        wi, pdf, out = self.environment.sample_and_radiance(sampler, u)
        return wi, pdf, _add_cones(out, wi, self.suns)

    def radiance_and_pdf(self, dirs, sampler) -> tuple[np.ndarray, np.ndarray]:
        """(radiance(dirs), sampler.pdf(dirs)), sampler being the World's
        (core/environment.py)."""
        out, pdf = self.environment.radiance_and_pdf(dirs, sampler)
        return _add_cones(out, dirs, self.suns), pdf

    def camera_radiance(self, dirs) -> np.ndarray:
        out = self.camera_environment.radiance(dirs)
        return _add_cones(out, dirs, self._seen)


def in_cone(dirs: np.ndarray, sun: Sun) -> np.ndarray:
    """(...,) directions within the sun's half angle (Cycles: vector_angle <= angle)."""
    d = safe_normalize(np.asarray(dirs, np.float64), fallback=(0.0, 0.0, 0.0))
    # 1 - cos of the angle to the axis, as |d - a|^2 / 2: no cancellation near the axis
    diff = d - sun.direction
    return 0.5 * dot3(diff, diff) <= sun.one_minus_cos


def _add_cones(radiance: np.ndarray, dirs, suns: list) -> np.ndarray:
    if not suns:
        return radiance
    out = radiance.astype(np.float64)
    for sun in suns:
        inside = in_cone(dirs, sun)
        out = out + np.where(inside[..., None], sun.radiance, 0.0)
    return out.astype(np.float32)
