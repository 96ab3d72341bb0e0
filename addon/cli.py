"""`tessera render SCENE.blend -o OUT.exr`: a headless render of a .blend.

User errors (a missing file, a scene that can't be rendered, bad options) end with a
one-line reason and exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import warnings

from ..core.integrator import SAMPLE_PATTERNS, RenderSettings
from ..core.strategies import STRATEGIES
from ..core.tessellation import MAX_REGIONS
from ..core.visibility_cache import MAX_RES


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}")
    if w < 1 or h < 1 or w > 65536 or h > 65536:
        raise argparse.ArgumentTypeError(f"resolution {text!r} out of range")
    return w, h


def _non_negative_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError("must not be negative")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tessera", description=(
        "Tessera: direct lighting from the World HDRI, by product importance sampling."),
        epilog="Every setting defaults to what the .blend's Tessera render settings say; "
        "an option given here overrides it.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a .blend file to an image",
                       description="Render the active scene of a .blend. OUT.exr is linear "
                       "float RGBA; OUT.png is 8-bit sRGB (Blender's 'Standard' view "
                       "transform, values clipped to [0, 1]).")
    r.add_argument("blend", help="the .blend file")
    r.add_argument("-o", "--output", required=True, help="OUT.exr or OUT.png")
    r.add_argument("--samples", type=_non_negative_int, default=None,
                   help="samples per pixel (0 = until the time limit)")
    r.add_argument("--time-limit", type=float, default=None, metavar="S",
                   help="stop after S seconds of rendering, or at the sample count if that "
                   "comes first (0 = no limit)")
    r.add_argument("--strategy", choices=STRATEGIES, default=None,
                   help="direction sampling: regions (BRDF x environment product over "
                   "spherical triangles), env, brdf, mis (env+brdf, Cycles-like), "
                   "pixel (per-pixel product, slow)")
    r.add_argument("--regions", type=int, default=None, metavar="M",
                   help=f"spherical triangles of the regions strategy (1..{MAX_REGIONS})")
    r.add_argument("--map-res", type=int, default=None, metavar="R",
                   help="convolution map resolution, 2R x R texels")
    r.add_argument("--light-samples", type=int, default=None, metavar="K",
                   help="directions per technique per camera sample")
    r.add_argument("--horizon-split", action=argparse.BooleanOptionalAction, default=None,
                   help="sample only the visible part of triangles cut by the horizon "
                   "(--no-horizon-split: whole triangles, for comparisons)")
    r.add_argument("--visibility-cache", action=argparse.BooleanOptionalAction, default=None,
                   help="shadows in the region weights, from a visibility pre-pass")
    r.add_argument("--cache-res", type=int, default=None, metavar="R",
                   help=f"visibility images of R x R texels (1..{MAX_RES})")
    r.add_argument("--cache-rays", type=int, default=None, metavar="K",
                   help="rays per visibility cache point")
    r.add_argument("--cache-spacing", type=int, default=None, metavar="PX",
                   help="pixels between visibility cache points, halved where visibility "
                   "changes")
    r.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="precompute cache folder (default: the .blend's setting, else "
                   "$TESSERA_CACHE_DIR or the user cache)")
    r.add_argument("--cache", action=argparse.BooleanOptionalAction, default=None,
                   help="read and write the precompute cache (--no-cache: neither)")
    r.add_argument("--seed", type=int, default=None)
    r.add_argument("--pattern", choices=SAMPLE_PATTERNS, default=None,
                   help="camera sample pattern: sobol (Owen-scrambled, stratified; the "
                   "default) or random (independent numbers, for comparisons)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--resolution", type=_resolution, metavar="WxH",
                   help="override the scene's resolution (at 100%%)")
    g.add_argument("--percentage", type=int, metavar="P", help="resolution percentage")
    r.add_argument("--threads", type=int, default=None, help="worker threads (0 = one per core)")
    r.add_argument("--tile-size", type=int, default=None)
    r.add_argument("--stats-json", metavar="PATH", help="write render statistics as JSON")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return p


# option -> RenderSettings field (None: not given, the .blend's setting stands)
_VALUE_OPTIONS = {"samples": "samples", "time_limit": "time_limit", "strategy": "strategy",
                  "seed": "seed", "pattern": "sample_pattern",
                  "tile_size": "tile_size", "threads": "threads",
                  "regions": "regions", "map_res": "map_res", "light_samples": "light_samples",
                  "cache_dir": "cache_dir", "cache_res": "cache_res",
                  "cache_rays": "cache_rays", "cache_spacing": "cache_spacing",
                  "horizon_split": "horizon_split", "visibility_cache": "visibility_cache",
                  "cache": "precompute_cache"}


def settings_from_args(args, base: RenderSettings | None = None) -> RenderSettings:
    """`base` (the .blend's settings; the defaults without one) with the options given."""
    base = base if base is not None else RenderSettings()
    changes = {field: getattr(args, opt) for opt, field in _VALUE_OPTIONS.items()
               if getattr(args, opt) is not None}
    return dataclasses.replace(base, **changes).validate()


class _Progress:
    """A tqdm bar on a terminal, nothing otherwise."""

    def __init__(self, enabled: bool, total: int | None):
        self.bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm
            self.bar = tqdm(total=total, unit="spp", file=sys.stderr, leave=False)
        self.last = 0

    def __call__(self, fraction: float, info: dict) -> None:
        if self.bar is None:
            return
        self.bar.update(info["samples"] - self.last)
        self.last = info["samples"]
        self.bar.set_postfix(relmse=f"{info['est_relmse']:.2e}")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run_render(args) -> int:
    import time
    from ..core.scene import SceneError
    from . import export, pipeline, properties
    if not os.path.isfile(args.blend):
        raise SceneError(f"{args.blend!r} does not exist")
    if os.path.splitext(args.output)[1].lower() not in (".exr", ".png"):
        raise SceneError(f"output {args.output!r}: use a .exr or .png file name")
    overrides = {}
    if args.resolution:
        overrides.update(resolution_x=args.resolution[0], resolution_y=args.resolution[1],
                         resolution_percentage=100)
    if args.percentage is not None:
        if not 1 <= args.percentage <= 1000:
            raise SceneError("percentage must be between 1 and 1000")
        overrides["resolution_percentage"] = args.percentage
    t = time.perf_counter()
    blend_scene = export.open_file(args.blend)
    settings = settings_from_args(args, properties.blend_render_settings(blend_scene))
    scene = export.export_open_file()
    export_seconds = time.perf_counter() - t
    bar = _Progress(not args.quiet, settings.samples or None)   # None: open-ended (time limit)
    try:
        result = pipeline.render_scene(scene, settings, camera_overrides=overrides,
                                       export_seconds=export_seconds, progress=bar)
    finally:
        bar.close()
    from ..core.image_io import write_image
    out_dir = os.path.dirname(os.path.abspath(args.output))
    os.makedirs(out_dir, exist_ok=True)
    write_image(args.output, result.rgba)
    if args.stats_json:
        with open(args.stats_json, "w") as f:
            json.dump(result.stats, f, indent=2)
    if not args.quiet:
        s = result.stats
        print(f"{args.output}: {s['resolution'][0]}x{s['resolution'][1]}, "
              f"{s['samples_per_pixel']['mean']:.1f} spp, strategy {s['strategy']}, "
              f"render {s['time']['render']:.2f} s, est. relMSE {s['est_relmse']:.3e}",
              file=sys.stderr)
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ..core.scene import SceneError
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = lambda msg, *a, **k: print(f"tessera: warning: {msg}", file=sys.stderr)
            return run_render(args)
    except (SceneError, ValueError, OSError) as e:
        print(f"tessera: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tessera: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
