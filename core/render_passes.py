"""The render passes beyond Combined that a compositor reads, named, laid out and
accumulated as Cycles writes them (Blender 5's pass names).

Tessera renders direct light only, so a pixel's Combined is, with an opaque film,

    Diffuse Direct x Diffuse Color + Glossy Direct x Glossy Color + Emission + Environment

(the composite Blender's compositor rebuilds). As in Cycles:
- the colour passes are the closures' albedo estimates at the camera ray's hit, averaged
  over the pixel's samples: Diffuse Color the diffuse weight (below a Principled
  specular layer, its layering included), Glossy Color the specular lobe's
  Fresnel-weighted albedo;
- the direct passes are the light that each lobe reflects (every light sample's
  contribution split in proportion to the lobes' values at its direction; a mirror's
  reflection is glossy), averaged, then divided by their colour pass where it is not 0;
- Emission is what emits toward the camera, Environment the world the camera sees;
- UV is the render UV map at the hit (U, V) and A the share of the pixel's samples that
  hit a surface, averaged;
- Depth (distance along the camera's view axis), Position and the Object and Material
  Index come from each pixel's first sample, not averaged (a depth averaged over an
  edge is a depth of nothing); where that sample sees the world, Depth is 1e10 and the
  others 0;
- Debug Sample Count is the pixel's camera samples over the render's sample count;
- Shadow Catcher is, per channel, the light the shadow catchers receive over the light
  they would receive without the other objects (1 where there is none): a sample on a
  catcher adds its light with and without them, a sample of the world its radiance to
  both, a sample on another object nothing (Cycles' ratio of passes).
A holdout sample writes 0 to every colour pass.
"""
from __future__ import annotations

import dataclasses

import numpy as np

BACKGROUND_DEPTH = 1e10          # Cycles' Depth where a pixel's first sample misses


@dataclasses.dataclass(frozen=True)
class PassSpec:
    name: str                    # Blender's pass name
    channels: str                # Blender's channel ids
    kind: str                    # Blender's pass type: COLOR, VECTOR, VALUE
    first_sample: bool = False   # the pixel's first sample, not the mean of all
    divided_by: str = ""         # shown divided by this pass (where it is not 0)
    ratio_of: tuple = ()         # shown as the ratio of these two (1 where the second is 0)
    internal: bool = False       # accumulated for another pass, never shown

    @property
    def width(self) -> int:
        return len(self.channels)


PASSES = {p.name: p for p in (
    PassSpec("Depth", "Z", "VALUE", first_sample=True),
    PassSpec("Position", "XYZ", "VECTOR", first_sample=True),
    PassSpec("UV", "UVA", "VECTOR"),
    PassSpec("Object Index", "X", "VALUE", first_sample=True),
    PassSpec("Material Index", "X", "VALUE", first_sample=True),
    PassSpec("Diffuse Direct", "RGB", "COLOR", divided_by="Diffuse Color"),
    PassSpec("Diffuse Color", "RGB", "COLOR"),
    PassSpec("Glossy Direct", "RGB", "COLOR", divided_by="Glossy Color"),
    PassSpec("Glossy Color", "RGB", "COLOR"),
    PassSpec("Emission", "RGB", "COLOR"),
    PassSpec("Environment", "RGB", "COLOR"),
    PassSpec("Debug Sample Count", "X", "VALUE"),
    PassSpec("Shadow Catcher", "RGB", "COLOR", ratio_of=("catcher light", "catcher free light")),
    PassSpec("catcher light", "RGB", "COLOR", internal=True),
    PassSpec("catcher free light", "RGB", "COLOR", internal=True),
    # on Lambert points, the luminance of the sky's unshadowed light and of the part the
    # light samples found blocked: where the irradiance control variate pays
    # (core/integrator.py)
    PassSpec("sky known", "X", "VALUE", internal=True),
    PassSpec("sky blocked", "X", "VALUE", internal=True),
)}
# what the camera samples compute (the sample count is the film's own, a ratio its parts')
SHADED = tuple(n for n, p in PASSES.items() if n != "Debug Sample Count" and not p.ratio_of)


def requested(names) -> tuple[str, ...]:
    """The passes asked for, in PASSES' order, with the colour pass a direct pass is
    divided by (accumulated even when not shown); unknown names raise ValueError."""
    names = set(names)
    unknown = names - set(PASSES)
    if unknown:
        raise ValueError(f"unknown render pass {sorted(unknown)[0]!r}; Tessera writes "
                         + ", ".join(PASSES))
    names |= {PASSES[n].divided_by for n in names if PASSES[n].divided_by}
    names |= {part for n in set(names) for part in PASSES[n].ratio_of}
    return tuple(n for n in PASSES if n in names)


class PassFilm:
    """Per-pixel accumulation of the requested passes beside core/film.py's Film."""

    def __init__(self, height: int, width: int, names):
        self.names = requested(names)
        self.values = {n: np.zeros((height, width, PASSES[n].width)) for n in self.names
                       if n in SHADED}
        if "Depth" in self.values:      # a pixel no sample reached sees the world
            self.values["Depth"][:] = BACKGROUND_DEPTH

    def add(self, rows, cols, samples: dict, count_before: np.ndarray, first: bool) -> None:
        """Pixels (rows, cols) take m samples: samples[name] (n, m, width) per pass.
        `count_before` (n, 1): their samples so far; `first`: this batch holds each pixel's
        sample 0 (its first column)."""
        at = (rows, cols)
        for name, acc in self.values.items():
            spec = PASSES[name]
            v = samples[name]
            if spec.first_sample:
                if first:
                    acc[at] = v[:, 0]
                continue
            m = v.shape[1]
            acc[at] += (v.sum(axis=1) - m * acc[at]) / (count_before + m)

    def images(self, count: np.ndarray, total_samples: int) -> dict:
        """{name: (H, W, width) float32} of the passes asked for, as shown."""
        out = {}
        for name in self.names:
            spec = PASSES[name]
            if spec.internal:
                continue
            if name == "Debug Sample Count":
                img = (count / max(1, total_samples))[..., None]
            elif spec.ratio_of:
                light, free = (self.values[n] for n in spec.ratio_of)
                img = np.divide(light, free, out=np.ones_like(free), where=free != 0)
            elif spec.divided_by:
                img = divide_even_color(self.values[name], self.values[spec.divided_by])
            else:
                img = self.values[name]
            if spec.kind == "COLOR":    # never below 0, as Film.rgba
                img = np.maximum(img, 0.0)
            out[name] = np.ascontiguousarray(img, np.float32)
        return out


def divide_even_color(light: np.ndarray, color: np.ndarray) -> np.ndarray:
    """light / color per channel, as Cycles divides its direct passes: a channel whose
    colour is 0 takes the mean of the others' quotients (grey rather than black), and a
    pixel with no colour at all gives 0."""
    nonzero = color != 0
    q = np.divide(light, color, out=np.zeros_like(light), where=nonzero)
    known = nonzero.sum(axis=-1, keepdims=True)
    fill = q.sum(axis=-1, keepdims=True) / np.maximum(known, 1)
    return np.where(nonzero, q, fill)
