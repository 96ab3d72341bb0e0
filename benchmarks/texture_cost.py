"""What image textures cost: the lookup per shading point, and a textured render against
the same scene with its textures taken off (constant colours), side by side in one run.

    .venv/bin/python benchmarks/texture_cost.py [--blend sample_blends/textured.blend]
        [--resolution 640x480] [--samples 8] [--repeats 3] [--strategy mis] [--plot out.png]

The render rows time `Renderer.render()` only (the plan is built once per variant, the
variants taking turns); issue 14 asks for a textured render within 1.3x the untextured one.
The lookup rows time `ImageTexture.lookup` on 1 M random UVs of a 1024 x 1024 texture,
and the Noise Texture's outputs on 256 K random points.
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def parse_args():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--blend", default=os.path.join(os.path.dirname(HERE), "sample_blends",
                                                   "textured.blend"))
    p.add_argument("--resolution", default="640x480", metavar="WxH")
    p.add_argument("--samples", type=int, default=8)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--strategy", default="mis")
    p.add_argument("--threads", type=int, default=0, help="render threads (0: one per core)")
    p.add_argument("--plot", default=None, help="write a bar chart of the render times here")
    return p.parse_args()


def untextured(scene):
    """The same scene with every material's textures replaced by its constant values."""
    mats = dataclasses.replace(scene.materials, graphs=[{} for _ in scene.materials.graphs])
    return dataclasses.replace(scene, materials=mats, textures=[], uvs=None)


def lookup_rows(repeats: int) -> list:
    import numpy as np
    from tessera.core.texture import ImageTexture
    rng = np.random.default_rng(0)
    px = rng.random((1024, 1024, 3)).astype(np.float32)
    uv = rng.random((1 << 20, 2)) * 3 - 1
    rows = []
    for interpolation in ("Closest", "Linear"):
        for srgb in (False, True):
            tex = ImageTexture(px, interpolation=interpolation, srgb_encoded=srgb)
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                tex.lookup(uv)
                times.append(time.perf_counter() - t0)
            rows.append([f"lookup {interpolation}{' sRGB' if srgb else ''}",
                         f"{statistics.median(times) / uv.shape[0] * 1e9:.0f} ns / point"])
    from tessera.core import jit
    from tessera.core.procedural import NoiseTexture
    jit.prepare_render()
    vectors = rng.random((1 << 18, 3)) * 4 - 2
    for label, texture in (("3D, detail 2", NoiseTexture()),
                           ("3D, detail 5, distortion", NoiseTexture(detail=5, distortion=0.4)),
                           ("2D, detail 2", NoiseTexture(dimensions=2)),
                           ("4D, detail 2", NoiseTexture(dimensions=4))):
        for output, lookup in (("Fac", texture.lookup_value), ("Color", texture.lookup)):
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                lookup(vectors)
                times.append(time.perf_counter() - t0)
            rows.append([f"noise {label}, {output}"
                         + ("" if jit.enabled else " (NumPy: kernels not compiled)"),
                         f"{statistics.median(times) / vectors.shape[0] * 1e9:.0f} ns / point"])
    from tessera.core.procedural import VoronoiTexture
    for label, texture in (("3D F1", VoronoiTexture()), ("2D F1", VoronoiTexture(dimensions=2)),
                           ("3D Smooth F1", VoronoiTexture(feature="SMOOTH_F1")),
                           ("3D Distance to Edge", VoronoiTexture(feature="DISTANCE_TO_EDGE")),
                           ("3D F1, detail 2", VoronoiTexture(detail=2.0))):
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            texture.lookup_outputs(vectors)
            times.append(time.perf_counter() - t0)
        rows.append([f"voronoi {label}, Distance and Color"
                     + ("" if jit.enabled else " (NumPy: kernels not compiled)"),
                     f"{statistics.median(times) / vectors.shape[0] * 1e9:.0f} ns / point"])
    return rows


def main() -> int:
    args = parse_args()
    from tessera.core.integrator import Renderer
    from tessera.core.plan import plan_render
    from tessera.core.settings import RenderSettings
    from compare_cycles import _resolution, exported_at, print_table

    W, H = _resolution(args.resolution)
    print(f"# texture_cost.py {time.strftime('%Y-%m-%d %H:%M')}, {os.path.basename(args.blend)}, "
          f"{W}x{H}, {args.samples} spp, {args.strategy}, median of {args.repeats}, "
          f"load average {os.getloadavg()[0]:.1f}", flush=True)
    scene = exported_at(args.blend, (W, H))
    settings = RenderSettings(samples=args.samples, strategy=args.strategy, threads=args.threads)
    variants = {"textured": scene, "untextured": untextured(scene)}
    renderers = {k: Renderer(plan_render(s, settings)) for k, s in variants.items()}
    times = {k: [] for k in variants}
    for _ in range(args.repeats):
        for k, r in renderers.items():
            t0 = time.perf_counter()
            r.render()
            times[k].append(time.perf_counter() - t0)
    med = {k: statistics.median(v) for k, v in times.items()}
    rows = [[k, f"{med[k]:.2f} s", f"{W * H * args.samples / med[k] / 1e6:.3f} M samples/s"]
            for k in variants]
    rows.append(["textured / untextured", f"{med['textured'] / med['untextured']:.3f}x", ""])
    print_table(["render", "time", "camera samples/s"], rows)
    print()
    print_table(["texture lookup (images: 1 M UVs, 1024x1024)", "cost"], lookup_rows(args.repeats))
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(4, 3))
        ax.bar(list(med), list(med.values()), color=["tab:orange", "tab:blue"])
        ax.set_ylabel("render() seconds")
        ax.set_title(f"{os.path.basename(args.blend)}, {W}x{H}, {args.samples} spp")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"# plot: {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
