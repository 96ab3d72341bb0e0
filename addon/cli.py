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
import time
import warnings

# Before NumPy loads: one OpenBLAS thread. The render runs a thread per core of its own;
# each BLAS call of the export and the precompute (mesh transforms, the tessellation's
# sums, the irradiance table) woke OpenBLAS's threads, which then spun beside the
# render's for a while (metal_sun.blend, 640x480: 0.9 s more system time per process).
# A value the user set is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from ..core import __version__  # noqa: E402 -- after the environment above
from ..core.settings import SETTINGS, RenderSettings  # noqa: E402


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got {text!r}")
    if w < 1 or h < 1 or w > 65536 or h > 65536:
        raise argparse.ArgumentTypeError(f"resolution {text!r} out of range")
    return w, h


def _option_help(s) -> str:
    """A setting's --help text: its tooltip, range and default."""
    parts = [s.tooltip.rstrip(".")]
    if s.range_text() and s.kind in ("int", "float"):
        parts.append(f"range {s.range_text()}{(' ' + s.unit) if s.unit else ''}")
    parts.append(f"default: the .blend's, else {s.default_text()}")
    return "; ".join(parts).replace("%", "%%")


def add_setting_options(parser: argparse.ArgumentParser) -> None:
    """One option per setting that declares a CLI flag (core/settings.py). None stands
    for "not given": the .blend's value is kept. Values are checked by validate()."""
    types = {"int": int, "float": float, "path": str}
    for s in SETTINGS:
        if not s.cli:
            continue
        for flag in (s.cli, *s.old_options):
            old = flag != s.cli
            # an option's old name still works, unlisted, and says what it is called now
            kw = dict(dest=(f"_old_{s.name}_{flag}" if old else s.name), default=None,
                      help=argparse.SUPPRESS if old else _option_help(s))
            if s.kind == "bool":
                parser.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
            elif s.kind == "enum":
                parser.add_argument(flag, choices=s.values, **kw)
            else:
                metavar = {"path": "DIR"}.get(s.kind, s.unit.upper() or "N")
                parser.add_argument(flag, type=types[s.kind], metavar=metavar, **kw)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tessera", description=(
        "Tessera: direct lighting from the World HDRI, by product importance sampling."),
        epilog="Every setting defaults to what the .blend's Tessera render settings say; "
        "an option given here overrides it.")
    p.add_argument("--version", action="version",
                   version=f"tessera {__version__} (Python {sys.version.split()[0]})")
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("compile-kernels", help="compile and cache the shading kernels now",
                   description="Compile Tessera's shading kernels (numba) and cache them on "
                   "disk, as the first render otherwise has a background process do while "
                   "it shades with NumPy. For a render farm's machines, once after installing.")
    r = sub.add_parser("render", help="render a .blend file to an image",
                       description="Render the active scene of a .blend. OUT.exr is linear "
                       "float RGBA; OUT.png is 8-bit through the scene's colour management "
                       "(view transform, look, exposure, gamma).")
    r.add_argument("blend", help="the .blend file")
    r.add_argument("-o", "--output",
                   help="OUT.exr (linear) or OUT.png (through the scene's colour management); "
                   "'//' is the .blend's folder, '#' the frame number (#### pads to 4 digits). "
                   "Default: the scene's Output path and file format, as blender -b writes")
    f = r.add_argument_group("frames (as blender -b)")
    f.add_argument("-f", "--frame", type=int, help="render this frame (default: the current one)")
    f.add_argument("-a", "--animation", action="store_true",
                   help="render the scene's frame range (or -s to -e)")
    f.add_argument("-s", "--frame-start", type=int, metavar="N", help="first frame of -a")
    f.add_argument("-e", "--frame-end", type=int, metavar="N", help="last frame of -a")
    f.add_argument("-j", "--frame-jump", type=int, metavar="N", help="frame step of -a")
    add_setting_options(r)
    g = r.add_mutually_exclusive_group()
    g.add_argument("--resolution", type=_resolution, metavar="WxH",
                   help="override the scene's resolution (at 100%%)")
    g.add_argument("--percentage", type=int, metavar="P", help="resolution percentage")
    r.add_argument("--stats-json", metavar="PATH", help="write render statistics as JSON")
    r.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    return p


def settings_from_args(args, base: RenderSettings | None = None) -> RenderSettings:
    """`base` (the .blend's settings; the defaults without one) with the options given."""
    base = base if base is not None else RenderSettings()
    changes = {}
    for s in SETTINGS:
        for flag in s.old_options:
            value = getattr(args, f"_old_{s.name}_{flag}", None)
            if value is not None:
                warnings.warn(f"{flag} is now {s.cli}")
                changes[s.name] = value
        value = getattr(args, s.name, None) if s.cli else None
        if value is not None:
            changes[s.name] = value
        if s.kind == "path" and changes.get(s.name) == "":
            changes[s.name] = None       # empty, as in Blender: the default folder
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
    from ..core import heap, jit
    from . import export, pipeline, properties
    if not os.path.isfile(args.blend):
        raise SceneError(f"{args.blend!r} does not exist")
    if args.output is not None and os.path.splitext(args.output)[1].lower() not in (".exr", ".png"):
        raise SceneError(f"output {args.output!r}: use a .exr or .png file name")
    overrides = {}
    if args.resolution:
        overrides.update(resolution_x=args.resolution[0], resolution_y=args.resolution[1],
                         resolution_percentage=100)
    if args.percentage is not None:
        if not 1 <= args.percentage <= 1000:
            raise SceneError("percentage must be between 1 and 1000")
        overrides["resolution_percentage"] = args.percentage
    from ..core.image_io import check_writable
    from ..core.precompute_cache import PrecomputeCache
    from .output import frame_path, write_frame, writes_passes
    t = time.perf_counter()
    blend_scene = export.open_file(args.blend)
    frames = _frames(args, blend_scene)
    several = len(frames) > 1
    # a '#' in a path names the frame rendered, the current one too
    named = [blend_scene.frame_current if f is None else f for f in frames]
    scene_format = args.output is None      # the scene's Output path and file format
    outputs = [blend_scene.render.frame_path(frame=f) if scene_format
               else frame_path(args.output, f, args.blend, several) for f in named]
    stats = [frame_path(args.stats_json, f, args.blend, several) if args.stats_json else None
             for f in named]
    for path in outputs:        # found now, not after a long render
        check_writable(path)
    for path in filter(None, stats):
        check_writable(path, "stats")
    settings = settings_from_args(args, properties.blend_render_settings(blend_scene))
    import bpy
    from .passes import render_passes
    # the view layer's passes, written beside Combined into an EXR (multilayer, as Blender)
    asked = (render_passes(bpy.context.view_layer)
             if writes_passes(outputs[0], blend_scene, scene_format) else [])
    for frame, output, stats_path in zip(frames, outputs, stats):
        if frame is not None:
            blend_scene.frame_set(frame)
            t = time.perf_counter()
        disk = PrecomputeCache.for_settings(settings)   # the bake's and the plan's
        scene = export.export_open_file(disk)
        export_seconds = time.perf_counter() - t
        bar = _Progress(not args.quiet, settings.samples or None)   # None: open-ended
        try:
            result = pipeline.render_scene(scene, settings, camera_overrides=overrides, disk=disk,
                                           export_seconds=export_seconds, progress=bar,
                                           passes=asked)
        finally:
            bar.close()
        write_frame(output, result, blend_scene, bpy.context.view_layer.name, scene_format)
        jit.after_render()
        if stats_path:
            data = result.stats.to_json()
            data["frame"] = blend_scene.frame_current
            with open(stats_path, "w") as fh:
                json.dump(data, fh, indent=2)
        if not args.quiet:
            for line in result.stats.build.lines():
                print(f"  {line}", file=sys.stderr)
            print(f"{output}: {result.stats.summary()}", file=sys.stderr)
        if several:     # the next frame starts from what this one freed
            scene = result = None
            heap.release_freed_memory()
    return 0


def _frames(args, blend_scene) -> list:
    """The frames to render: [None] for the current one (as the file was saved)."""
    from ..core.scene import SceneError
    if args.animation:
        start = blend_scene.frame_start if args.frame_start is None else args.frame_start
        end = blend_scene.frame_end if args.frame_end is None else args.frame_end
        step = blend_scene.frame_step if args.frame_jump is None else args.frame_jump
        if step < 1:
            raise SceneError(f"frame step {step}: must be at least 1")
        if end < start:
            raise SceneError(f"frame range {start}..{end} is empty")
        if args.frame is not None:
            raise SceneError("-f and -a are exclusive: one frame, or the range")
        return list(range(start, end + 1, step))
    if any(x is not None for x in (args.frame_start, args.frame_end, args.frame_jump)):
        raise SceneError("-s, -e and -j set the range of -a: add -a")
    return [None] if args.frame is None else [args.frame]


def compile_kernels() -> int:
    from ..core import jit, jit_warmup
    if jit.UNAVAILABLE:
        print(f"tessera: error: the compiled kernels cannot be used ({jit.UNAVAILABLE})",
              file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    marker = jit_warmup.compile_all()
    print(f"tessera: shading kernels compiled and cached in {time.perf_counter() - t0:.1f} s "
          f"({os.path.dirname(marker)})")
    return 0


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from ..core.scene import SceneError
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = lambda msg, *a, **k: print(f"tessera: warning: {msg}", file=sys.stderr)
            if args.command == "compile-kernels":
                return compile_kernels()
            return run_render(args)
    except (SceneError, ValueError, OSError) as e:
        print(f"tessera: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("tessera: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
