"""What a render reports: its samples, time per stage, rays, noise estimate and build log.

One object read by the render engine, the command line and the operators; `to_json()`
is what --stats-json writes.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

from . import __version__
from .build_log import BuildLog


@dataclasses.dataclass
class RenderStats:
    strategy: str
    resolution: tuple[int, int]          # (width, height)
    samples_per_pixel: dict              # {"min", "max", "mean"} over the rendered window
    passes: int
    stopped_early: bool                  # by the caller (Esc)
    time_limit_reached: bool
    time: dict                           # seconds per build stage, "render", "export"
    rays: dict                           # {"camera_rays", "shadow_rays", "total"}
    samples_per_second: float
    rays_per_second: float
    est_relmse: float
    mean_luminance: float
    light_samples: int
    build: BuildLog
    precompute: dict
    warnings: list
    settings: dict
    # {"threshold", "min_samples", "converged": share of the window's pixels that
    # stopped before the sample count, "ended_converged": every pixel had, so the render
    # ended before its count or time limit}; None when adaptive sampling is off
    adaptive: Optional[dict] = None
    # {"pixels": share of the window's pixels whose Lambert points took the irradiance
    # control variate at the end}; None when it is off (core/integrator.py)
    irradiance_control: Optional[dict] = None
    # {technique: directions it drew per camera sample} (light_samples each unless the
    # pilot split them, core/strategy_choice.py)
    directions: Optional[dict] = None

    @property
    def built(self) -> list[str]:
        return self.build.built

    @property
    def skipped(self) -> list[str]:
        return self.build.skipped

    def ending(self) -> str:
        """'' for a render that reached its samples, else why it ended sooner."""
        return (" (stopped)" if self.stopped_early
                else " (time limit)" if self.time_limit_reached
                else " (every pixel converged)" if (self.adaptive or {}).get("ended_converged")
                else "")

    def spp_text(self) -> str:
        spp = self.samples_per_pixel
        return f"{spp['min']}" if spp["min"] == spp["max"] else f"{spp['min']}-{spp['max']}"

    def summary(self) -> str:
        """One line for a person: size, samples, strategy, time, noise."""
        w, h = self.resolution
        return (f"{w}x{h}, {self.spp_text()} spp, strategy {self.strategy}{self.ending()}, "
                f"render {self.time['render']:.2f} s, est. relMSE {self.est_relmse:.3e}")

    def to_json(self) -> dict:
        out = {"version": __version__}
        out.update({f.name: getattr(self, f.name) for f in dataclasses.fields(self)})
        out["resolution"] = list(self.resolution)
        out["build"] = self.build.to_json()
        out["built"], out["skipped"] = self.built, self.skipped
        return out
