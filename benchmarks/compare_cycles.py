"""Speed and accuracy against Cycles on the sample scenes; prints a table.

    .venv/bin/python benchmarks/compare_cycles.py [--samples 16] [--resolution 160x120]
        [--reference-samples 4096] [--scenes diffuse glossy ...] [--strategies regions mis ...]

For every sample scene: a high-sample Cycles render is the reference (cached under
benchmarks/out/); then Cycles and each Tessera strategy render at equal samples, and each
Tessera strategy again with Cycles' wall time as its time limit (equal time). relMSE is
mean((x - ref)^2 / (ref^2 + 0.01)). Times are wall-clock of the render call, Tessera's
excluding scene export and including its per-render setup (BVH, tables).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT = os.path.join(HERE, "out")
# the Cycles harness is the tests' (tests/support/cycles_reference.py), kept out of the
# extension: one copy, imported here as the tests import it
sys.path.insert(0, os.path.join(ROOT, "tests"))


def _resolution(text: str) -> tuple[int, int]:
    w, h = (int(x) for x in text.lower().split("x"))
    return w, h


def benchmark_parser(doc: str, samples: int = 16, reference_samples: int = 2048):
    """The options every benchmark here shares (`--resolution WxH` parses to (w, h))."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=samples)
    p.add_argument("--resolution", type=_resolution, default=(160, 120), metavar="WxH")
    p.add_argument("--reference-samples", type=int, default=reference_samples)
    p.add_argument("--scenes", nargs="+", default=["diffuse", "glossy", "occlusion", "principled"])
    return p


def markdown_table(header: list, rows: list) -> str:
    """A markdown table (what benchmarks/README.md collects), without a final newline."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def print_table(header: list, rows: list) -> None:
    """markdown_table on stdout."""
    print(markdown_table(header, rows))


def parse_args():
    p = benchmark_parser(__doc__, reference_samples=4096)
    p.add_argument("--strategies", nargs="+", default=["regions", "env", "brdf", "mis", "pixel"])
    p.add_argument("--no-equal-time", action="store_true")
    return p.parse_args()


def cycles_render(blend: str, samples: int, resolution, seed: int = 0):
    import bpy
    from support.cycles_reference import render_cycles
    bpy.ops.wm.open_mainfile(filepath=blend)
    return render_cycles(samples=samples, resolution=resolution, seed=seed)


def cycles_reference(name: str, blend: str, samples: int, resolution):
    from tessera.core.image_io import read_image, write_image
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, f"ref_{name}_{resolution[0]}x{resolution[1]}_{samples}.exr")
    if not os.path.exists(path):
        print(f"  rendering the Cycles reference for {name} ({samples} spp)...", file=sys.stderr)
        rgba, _ = cycles_render(blend, samples, resolution, seed=12345)
        write_image(path, rgba)
    return read_image(path)


def exported_at(blend: str, resolution):
    """The .blend's scene (core.scene.Scene), its camera at `resolution` (W, H) in full."""
    from tessera.addon import export
    scene = export.export_file(blend)
    scene.camera = dataclasses.replace(scene.camera, resolution_x=resolution[0],
                                       resolution_y=resolution[1], resolution_percentage=100)
    return scene


def sample_scene(name: str, resolution, reference_samples: int):
    """A sample scene exported at `resolution`, and its cached Cycles reference."""
    blend = os.path.join(ROOT, "sample_blends", name + ".blend")
    ref = cycles_reference(name, blend, reference_samples, resolution)
    return exported_at(blend, resolution), ref


@dataclasses.dataclass
class Measured:
    relmse: float
    seconds: float          # the render call only
    build_seconds: float    # the Renderer's construction: BVH, tables, plan, pre-pass
    result: object          # core.integrator.RenderResult
    renderer: object


def measured_render(scene, ref, seed: int, **settings) -> Measured:
    """One Tessera render of `scene` with these RenderSettings (the on-disk precompute
    cache off unless given), timed and scored against `ref`."""
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from tessera.core.metrics import relmse
    settings.setdefault("use_precompute_cache", False)
    t = time.perf_counter()
    renderer = Renderer(plan_render(scene, RenderSettings(seed=seed, **settings)))
    build = time.perf_counter() - t
    t = time.perf_counter()
    result = renderer.render()
    return Measured(relmse(result.rgba, ref), time.perf_counter() - t, build, result, renderer)


def median_over_seeds(scene, ref, seeds: int, **settings):
    """(median relMSE, median render seconds, the Measured renders) over seeds 1..seeds."""
    runs = [measured_render(scene, ref, seed + 1, **settings) for seed in range(seeds)]
    return (statistics.median(m.relmse for m in runs),
            statistics.median(m.seconds for m in runs), runs)


def tessera_render(scene, strategy: str, samples: int, time_limit: float = 0.0):
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    settings = RenderSettings(samples=samples, time_limit=time_limit, strategy=strategy, seed=1)
    t = time.perf_counter()
    result = Renderer(plan_render(scene, settings)).render()   # a Renderer never modifies its scene
    return result, time.perf_counter() - t


def main() -> int:
    args = parse_args()
    from tessera.core.metrics import relmse
    w, h = res = args.resolution
    rows = []
    for name in args.scenes:
        blend = os.path.join(ROOT, "sample_blends", name + ".blend")
        ref = cycles_reference(name, blend, args.reference_samples, res)
        cycles_render(blend, 1, res)   # warm-up: the first Cycles render in a process pays set-up
        cyc, t_cyc = cycles_render(blend, args.samples, res)
        base = relmse(cyc, ref)
        rows.append((name, "cycles", args.samples, t_cyc, base, 1.0, ""))
        scene = exported_at(blend, (w, h))
        for strategy in args.strategies:
            r, t = tessera_render(scene, strategy, args.samples)
            e = relmse(r.rgba, ref)
            rows.append((name, strategy, args.samples, t, e, e / base, "equal spp"))
            if not args.no_equal_time:
                r, t = tessera_render(scene, strategy, 0, time_limit=t_cyc)
                e = relmse(r.rgba, ref)
                rows.append((name, strategy, round(r.stats.samples_per_pixel["mean"], 1), t, e,
                             e / base, "equal time"))
    print(f"\nresolution {w}x{h}, reference Cycles {args.reference_samples} spp, "
          f"{os.cpu_count()} cores\n")
    print_table(["scene", "renderer", "spp", "time s", "relMSE", "relMSE / Cycles", ""],
                [(name, who, spp, f"{t:.2f}", f"{e:.3e}", f"{ratio:.2f}", note)
                 for name, who, spp, t, e, ratio, note in rows])
    return 0


if __name__ == "__main__":
    sys.exit(main())
