"""Every render setting, declared once.

A `Setting` carries what all its uses need: name, type, default, range, unit, label,
tooltip, command-line flag and where Blender keeps it. From `SETTINGS` come:

- `RenderSettings`, the core's settings object, with `validate()` from the ranges;
- the Blender PropertyGroup (addon/properties.py) and the reading of a scene's values;
- the `tessera render` options (addon/cli.py), defaults shown in --help;
- the settings table of the README (`markdown_table`; a test keeps the README current).

Adding a setting is one declaration here plus the code that uses it.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import os
from typing import Any, Optional

from .convolution_maps import MAX_MAP_RES, MIN_MAP_RES
from .tessellation import MAX_REGIONS
from .visibility_cache import MAX_RES as MAX_VISIBILITY_RES, MIN_RES as MIN_VISIBILITY_RES
from .visibility_prepass import MAX_RAYS, MAX_SPACING, MIN_RAYS, MIN_SPACING, CacheSettings

GROUPS = ("Sampling", "Regions", "Visibility Cache", "Precompute Cache", "Film", "Performance",
          "Passes", "Internal")
_INT32_MAX = 2 ** 31 - 1


@dataclasses.dataclass(frozen=True)
class Setting:
    name: str                        # the RenderSettings field
    kind: str                        # "int", "float", "bool", "enum" or "path"
    default: Any
    group: str
    label: str
    tooltip: str
    min: Optional[float] = None      # inclusive, unless min_exclusive
    max: Optional[float] = None
    soft_max: Optional[float] = None  # the UI slider's end; `max` is the hard limit
    min_exclusive: bool = False
    unit: str = ""                   # shown in the README and --help ("px", "s", ...)
    # enum: (value, label, tooltip) each, or (value, label, tooltip, number): a .blend
    # stores an enum by its number (by default its position), so an item added later
    # takes a new number and older files keep their choice
    items: tuple = ()
    cli: Optional[str] = None        # the option, e.g. "--samples"; None: not on the CLI
    # where Blender keeps it, relative to the Scene: "tessera.<name>" for Tessera's own
    # properties, "render.<name>" for Blender's; None: not in Blender
    blender: Optional[str] = None
    subtype: str = "NONE"            # Blender property subtype (PIXEL, TIME_ABSOLUTE, ...)
    zero_means: str = ""             # what a 0 stands for, if it is special
    # names it had before (Blender property names, CLI options): a .blend saved with an
    # old name still gives its value, an old option still works (with a warning)
    old_properties: tuple = ()
    old_options: tuple = ()

    @property
    def values(self) -> tuple:
        return tuple(item[0] for item in self.items)

    @property
    def tessera_property(self) -> Optional[str]:
        """Its name in Tessera's PropertyGroup (scene.tessera), or None."""
        if self.blender and self.blender.startswith("tessera."):
            return self.blender.split(".", 1)[1]
        return None

    def check(self, value) -> None:
        """Raise ValueError naming the setting if `value` is not allowed."""
        label = f"{self.label} ({self.name})"
        if self.kind == "bool":
            if not isinstance(value, (bool, int)) or value not in (0, 1):
                raise ValueError(f"{label} must be on or off, got {value!r}")
            return
        if self.kind == "enum":
            if value not in self.values:
                raise ValueError(f"unknown {self.label.lower()} {value!r}; choose one of "
                                 f"{', '.join(self.values)}")
            return
        if self.kind == "path":
            if value is not None and not isinstance(value, str):
                raise ValueError(f"{label} must be a folder path, got {value!r}")
            return
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{label} must be a number, got {value!r}")
        if self.kind == "int" and not isinstance(value, numbers.Integral):
            raise ValueError(f"{label} must be a whole number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"{label} must be a finite number, got {value!r}")
        low = self.min is not None and (value <= self.min if self.min_exclusive
                                        else value < self.min)
        high = self.max is not None and value > self.max
        if low or high:
            raise ValueError(f"{label} must be in {self.range_text()}, got {value!r}")

    def range_text(self) -> str:
        if self.kind == "enum":
            return ", ".join(self.values)
        if self.kind in ("bool", "path"):
            return ""
        lo = "(" if self.min_exclusive else "["
        return f"{lo}{_number(self.min)}, {_number(self.max)}]"

    def default_text(self) -> str:
        if self.kind == "bool":
            return "on" if self.default else "off"
        if self.kind == "path":
            return "empty" if self.default is None else str(self.default)
        if self.kind == "enum":
            return self.default
        text = _number(self.default) + (f" {self.unit}" if self.unit else "")
        return f"{text} ({self.zero_means})" if self.default == 0 and self.zero_means else text


def _number(x) -> str:
    return "∞" if x is None else (str(int(x)) if float(x).is_integer() else f"{x:g}")


SETTINGS: tuple[Setting, ...] = (
    # -- sampling --------------------------------------------------------------------
    Setting("samples", "int", 16, "Sampling", "Samples",
            "Camera samples per pixel (the most a pixel takes, with adaptive sampling); "
            "0 renders until the time limit",
            min=0, max=1 << 24, soft_max=4096, cli="--samples", blender="tessera.samples",
            zero_means="until the time limit"),
    Setting("time_limit", "float", 0.0, "Sampling", "Time Limit",
            "Stop rendering after this long (the scene's precomputation not counted); "
            "0 means no limit. With a sample count too, whichever comes first",
            min=0.0, max=1e7, soft_max=3600.0, unit="s", cli="--time-limit",
            blender="tessera.time_limit", subtype="TIME_ABSOLUTE", zero_means="none"),
    Setting("seed", "int", 0, "Sampling", "Seed",
            "Seed of the sample pattern: the same seed gives the same image",
            min=0, max=_INT32_MAX, cli="--seed", blender="tessera.seed"),
    Setting("sample_pattern", "enum", "sobol", "Sampling", "Pattern",
            "How a pixel's samples are spread over their random dimensions",
            items=(("sobol", "Sobol", "Owen-scrambled Sobol' points: a pixel's samples are "
                    "stratified, so noise falls faster with samples"),
                   ("random", "Random", "Independent random numbers (for comparisons)")),
            cli="--pattern", blender="tessera.sample_pattern"),
    Setting("strategy", "enum", "auto", "Sampling", "Strategy",
            "How each shading point chooses its light directions",
            items=(("auto", "Auto",
                    "Regions or MIS, whichever a short pilot of both expects to give the "
                    "cleaner image in the same time (the stats say which); MIS without a "
                    "pilot where the visibility cache is dropped or off", 5),
                   ("regions", "Regions",
                    "Product of BRDF and environment over spherical triangles adapted to "
                    "the HDRI, with shadows from the visibility cache (the method)", 0),
                   ("mis", "MIS", "Environment and BSDF sampling combined, as Cycles does", 1),
                   ("env", "Environment", "Environment importance sampling only", 2),
                   ("brdf", "BSDF", "BSDF importance sampling only", 3),
                   ("pixel", "Pixel Product",
                    "Per-point product on a coarse grid: slow, a correctness baseline", 4)),
            cli="--strategy", blender="tessera.strategy"),
    Setting("light_samples", "int", 0, "Sampling", "Light Samples",
            "Light directions per technique per camera sample; they share the point's "
            "setup. 0: automatic, 1 to 16 as a short pilot expects the cleanest image in "
            "the same time (the stats say which); a camera sample then costs more and is "
            "cleaner, so fewer samples are needed. Split Light Samples may give some "
            "techniques fewer",
            min=0, max=256, soft_max=16, cli="--light-samples", blender="tessera.light_samples"),
    Setting("use_light_sample_split", "bool", False, "Sampling", "Split Light Samples",
            "Let the pilot give the techniques unequal shares of the light samples (one "
            "keeps them all, the others half to an eighth of them) where it expects a "
            "cleaner image in the same time; the stats say which. Experimental: its "
            "pilot's few samples favour splits that lose in longer renders. Off: every "
            "technique draws them all",
            cli="--light-sample-split", blender="tessera.use_light_sample_split"),
    Setting("use_adaptive_sampling", "bool", True, "Sampling", "Adaptive Sampling",
            "Stop sampling the pixels whose noise is below the threshold, so that the time "
            "goes where the image is still noisy (as Cycles' Noise Threshold)",
            cli="--adaptive-sampling", blender="tessera.use_adaptive_sampling"),
    Setting("use_irradiance_control", "bool", True, "Sampling", "Known Sky Light",
            "On Lambert surfaces, start from the sky's irradiance (known from the World "
            "and the suns) and let the light samples find only what is blocked: no noise "
            "where nothing is in the way",
            cli="--irradiance-control", blender="tessera.use_irradiance_control"),
    Setting("adaptive_threshold", "float", 0.01, "Sampling", "Noise Threshold",
            "A pixel stops once its noise (standard error over the square root of its "
            "value, summed over RGB, as Cycles measures it) and its neighbours' is below "
            "this; lower is cleaner and slower",
            min=1e-4, max=1.0, cli="--adaptive-threshold",
            blender="tessera.adaptive_threshold"),
    Setting("adaptive_min_samples", "int", 0, "Sampling", "Min Samples",
            "Camera samples every pixel takes before its noise is judged; 0: automatic "
            "(Cycles' minimum in light directions, at least 8 camera samples)",
            min=0, max=1 << 24, soft_max=4096, cli="--adaptive-min-samples",
            blender="tessera.adaptive_min_samples", zero_means="automatic"),
    # -- regions ---------------------------------------------------------------------
    Setting("regions", "int", 256, "Regions", "Regions",
            "Spherical triangles the sphere of directions is cut into, finer where the "
            "HDRI is bright. More follow sharp lights and glossy lobes better, at more "
            "cost per sample",
            min=1, max=MAX_REGIONS, soft_max=4096, cli="--regions", blender="tessera.regions"),
    Setting("map_res", "int", 64, "Regions", "Map Resolution",
            "Rows of each BRDF convolution map (columns are twice as many): how finely the "
            "region weights follow the surface direction",
            min=MIN_MAP_RES, max=MAX_MAP_RES, cli="--map-res", blender="tessera.map_res"),
    Setting("use_horizon_split", "bool", True, "Regions", "Split at Horizon",
            "Sample only the part of a triangle above the surface (off: whole triangles, "
            "for comparisons)", cli="--horizon-split", blender="tessera.use_horizon_split",
            old_properties=("horizon_split",)),
    # -- visibility cache ------------------------------------------------------------
    Setting("use_visibility_cache", "bool", True, "Visibility Cache", "Visibility Cache",
            "Bring shadows into the region weights with a visibility pre-pass. Dropped by "
            "itself when the scene has almost no occlusion",
            cli="--visibility-cache", blender="tessera.use_visibility_cache"),
    Setting("visibility_resolution", "int", CacheSettings.resolution, "Visibility Cache",
            "Resolution", "Texels per side of each cache point's visibility image",
            min=MIN_VISIBILITY_RES, max=MAX_VISIBILITY_RES, cli="--visibility-res",
            blender="tessera.visibility_resolution", old_properties=("cache_res",),
            old_options=("--cache-res",)),
    Setting("visibility_rays", "int", CacheSettings.rays, "Visibility Cache", "Rays per Point",
            "Shadow rays cast from each visibility cache point",
            min=MIN_RAYS, max=MAX_RAYS, soft_max=4096, cli="--visibility-rays",
            blender="tessera.visibility_rays", old_properties=("cache_rays",),
            old_options=("--cache-rays",)),
    Setting("visibility_spacing", "int", CacheSettings.spacing, "Visibility Cache",
            "Point Spacing",
            "Pixels between visibility cache points; halved where visibility changes quickly",
            min=MIN_SPACING, max=MAX_SPACING, unit="px", cli="--visibility-spacing",
            blender="tessera.visibility_spacing", subtype="PIXEL",
            old_properties=("cache_spacing",), old_options=("--cache-spacing",)),
    # -- precompute cache ------------------------------------------------------------
    Setting("use_precompute_cache", "bool", True, "Precompute Cache", "Precompute Cache",
            "Keep tessellations, convolution maps and visibility caches on disk and reuse "
            "them in later renders", cli="--precompute-cache",
            blender="tessera.use_precompute_cache", old_options=("--cache",)),
    Setting("precompute_cache_dir", "path", None, "Precompute Cache", "Cache Folder",
            "Where the precompute cache lives; empty uses $TESSERA_CACHE_DIR or the user "
            "cache folder. A shared folder serves a whole render farm",
            cli="--precompute-cache-dir", blender="tessera.precompute_cache_dir",
            subtype="DIR_PATH", old_properties=("cache_directory",),
            old_options=("--cache-dir",)),
    Setting("precompute_cache_limit", "float", 2.0, "Precompute Cache", "Cache Limit",
            "Largest size of the cache folder; the least recently used entries go first. "
            "0 means no limit", min=0.0, max=1e6, soft_max=64.0, unit="GiB",
            cli="--precompute-cache-limit", blender="tessera.precompute_cache_limit",
            zero_means="no limit"),
    # -- film ------------------------------------------------------------------------
    # camera rays that see the world give alpha 0 and no colour (premultiplied, as
    # Cycles), so the frame composites over a background
    Setting("transparent_background", "bool", False, "Film", "Transparent",
            "World pixels get alpha 0 (Blender's Film > Transparent)",
            cli="--transparent", blender="render.film_transparent"),
    # -- performance -----------------------------------------------------------------
    Setting("threads", "int", 0, "Performance", "Threads",
            "Worker threads (Blender's Auto-detect or Fixed, as for Cycles)",
            min=0, max=1024, cli="--threads", blender="render.threads",
            zero_means="one per core"),
    # 128: a tile's 16 k camera samples per call amortise NumPy's per-call cost, which
    # holds Python's lock, so that 2 threads render 1.8x one (64: 1.3x); see
    # benchmarks/README.md, "Cost per camera sample"
    Setting("tile_size", "int", 128, "Performance", "Tile Size",
            "Pixels per side of the squares rendered in parallel (smaller tiles render "
            "slower: each one pays a fixed cost)",
            min=1, max=4096, unit="px", cli="--tile-size", blender="tessera.tile_size",
            subtype="PIXEL"),
    # -- passes (Blender only: the command line writes the Combined image) ----------
    Setting("use_denoising_passes", "bool", True, "Passes", "Denoising Data",
            "Also write the Denoising Normal and Denoising Albedo passes, for the "
            "compositor's Denoise node", blender="tessera.use_denoising_passes"),
    # -- internal: for tests and benchmarks, in neither the UI nor the CLI ------------
    Setting("mis_heuristic", "enum", "balance", "Internal", "MIS Heuristic",
            "How techniques' densities are combined (benchmarks/light_samples.py measures both)",
            items=(("balance", "Balance", ""), ("power", "Power", ""))),
    Setting("defensive_share", "float", 0.1, "Internal", "Defensive Share",
            "BSDF share in the pixel product sampler", min=0.0, max=1.0, min_exclusive=True),
    Setting("pixel_map_width", "int", 32, "Internal", "Pixel Map Width",
            "Cells across the pixel strategy's grid", min=2, max=1024),
    Setting("use_pixel_region_tables", "bool", True, "Internal", "Pixel Region Tables",
            "The regions' per-point weights built once per pixel and pass, from its first "
            "sample, and shared by its other samples (benchmarks/regions.py measures both)"),
    Setting("max_pass_samples", "int", 8, "Internal", "Samples per Pass",
            "Samples per pixel one pass adds at most", min=1, max=1024),
)
BY_NAME = {s.name: s for s in SETTINGS}


class _RenderSettingsMethods:
    def validate(self):
        """Check every value against its declaration; returns self."""
        for s in SETTINGS:
            s.check(getattr(self, s.name))
        if self.samples == 0 and self.time_limit <= 0:
            raise ValueError("give a sample count, a time limit, or both")
        return self

    def worker_threads(self) -> int:
        return self.threads or os.cpu_count() or 1

    def visibility_settings(self) -> CacheSettings:
        return CacheSettings(int(self.visibility_resolution), int(self.visibility_rays),
                             int(self.visibility_spacing))

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


_PYTHON_TYPES = {"int": int, "float": float, "bool": bool, "enum": str, "path": Optional[str]}
RenderSettings = dataclasses.make_dataclass(
    "RenderSettings",
    [(s.name, _PYTHON_TYPES[s.kind], dataclasses.field(default=s.default)) for s in SETTINGS],
    bases=(_RenderSettingsMethods,))
RenderSettings.__module__ = __name__
RenderSettings.__doc__ = "The settings of one render; fields and ranges from SETTINGS."


def markdown_table() -> str:
    """The README's settings table: every setting an artist or the CLI can set."""
    rows = ["| group | setting | option | default | range | what it does |",
            "|---|---|---|---|---|---|"]
    for s in SETTINGS:
        if s.group == "Internal":
            continue
        option = s.cli or ""
        if s.kind == "bool" and s.cli:
            option = f"{s.cli}, --no-{s.cli[2:]}"
        where = s.label + ("" if s.tessera_property or not s.blender
                           else f" (Blender's `{s.blender.split('.', 1)[1]}`)")
        rows.append(f"| {s.group} | {where} | {f'`{option}`' if option else '–'} | "
                    f"{s.default_text()} | {s.range_text() or '–'} | {s.tooltip} |")
    return "\n".join(rows)
