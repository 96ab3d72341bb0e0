"""`tessera render SCENE.blend -o OUT.exr`: a headless render of a .blend.

User errors (a missing file, a scene that can't be rendered, bad options) end with a
one-line reason and exit status 2, never a traceback.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import warnings

from ..core.integrator import RenderSettings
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
        "Tessera: direct lighting from the World HDRI, by product importance sampling."))
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a .blend file to an image",
                       description="Render the active scene of a .blend. OUT.exr is linear "
                       "float RGBA; OUT.png is 8-bit sRGB (Blender's 'Standard' view "
                       "transform, values clipped to [0, 1]).")
    r.add_argument("blend", help="the .blend file")
    r.add_argument("-o", "--output", required=True, help="OUT.exr or OUT.png")
    r.add_argument("--samples", type=_non_negative_int, default=None,
                   help="samples per pixel (default 16; 0 = until --time-limit)")
    r.add_argument("--time-limit", type=float, default=0.0, metavar="S",
                   help="stop after S seconds of rendering")
    d = RenderSettings()
    r.add_argument("--strategy", choices=STRATEGIES, default=d.strategy,
                   help="direction sampling: regions (BRDF x environment product over "
                   "spherical triangles, the default), env, brdf, mis (env+brdf, "
                   "Cycles-like), pixel (per-pixel product, slow)")
    r.add_argument("--regions", type=int, default=d.regions, metavar="M",
                   help=f"spherical triangles of the regions strategy (1..{MAX_REGIONS}, "
                   f"default {d.regions})")
    r.add_argument("--map-res", type=int, default=d.map_res, metavar="R",
                   help=f"convolution map resolution, 2R x R texels (default {d.map_res})")
    r.add_argument("--light-samples", type=int, default=d.light_samples, metavar="K",
                   help="directions per camera sample (default 1)")
    r.add_argument("--no-horizon-split", action="store_true",
                   help="sample whole triangles cut by the horizon (for comparisons)")
    r.add_argument("--no-visibility-cache", action="store_true",
                   help="leave shadows out of the region weights (no visibility pre-pass)")
    r.add_argument("--cache-res", type=int, default=d.cache_res, metavar="R",
                   help=f"visibility images of R x R texels (1..{MAX_RES}, default {d.cache_res})")
    r.add_argument("--cache-rays", type=int, default=d.cache_rays, metavar="K",
                   help=f"rays per visibility cache point (default {d.cache_rays})")
    r.add_argument("--cache-spacing", type=int, default=d.cache_spacing, metavar="PX",
                   help="pixels between visibility cache points, halved where visibility "
                   f"changes (default {d.cache_spacing})")
    r.add_argument("--cache-dir", default=None, metavar="DIR",
                   help="precompute cache folder (default $TESSERA_CACHE_DIR or the user cache)")
    r.add_argument("--no-cache", action="store_true",
                   help="neither read nor write the precompute cache")
    r.add_argument("--seed", type=int, default=0)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--resolution", type=_resolution, metavar="WxH",
                   help="override the scene's resolution (at 100%%)")
    g.add_argument("--percentage", type=int, metavar="P", help="resolution percentage")
    r.add_argument("--threads", type=int, default=0, help="worker threads (0 = one per core)")
    r.add_argument("--tile-size", type=int, default=64)
    r.add_argument("--stats-json", metavar="PATH", help="write render statistics as JSON")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return p


def settings_from_args(args) -> RenderSettings:
    samples = args.samples
    if samples is None:
        samples = 0 if args.time_limit > 0 else 16
    return RenderSettings(samples=samples, time_limit=args.time_limit, strategy=args.strategy,
                          seed=args.seed, tile_size=args.tile_size, threads=args.threads,
                          regions=args.regions, map_res=args.map_res,
                          light_samples=args.light_samples,
                          horizon_split=not args.no_horizon_split,
                          precompute_cache=not args.no_cache,
                          cache_dir=args.cache_dir,
                          visibility_cache=not args.no_visibility_cache,
                          cache_res=args.cache_res, cache_rays=args.cache_rays,
                          cache_spacing=args.cache_spacing).validate()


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
    from ..core.image_io import write_image
    from ..core.scene import SceneError
    from . import pipeline
    settings = settings_from_args(args)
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
    bar = _Progress(not args.quiet, settings.samples or None)   # None: open-ended (time limit)
    try:
        result = pipeline.render_file(args.blend, settings, camera_overrides=overrides, progress=bar)
    finally:
        bar.close()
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
