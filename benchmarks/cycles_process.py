"""One Cycles render as a whole process, for benchmarks/equal_time.py to time from outside.

    .venv/bin/python benchmarks/cycles_process.py SCENE.blend OUT.exr --samples N
        [--seed K] [--resolution WxH] [--threads T] [--reference] [--adaptive]

Imports bpy, opens the .blend, configures Cycles as the tests' harness does
(tests/support/cycles_reference.py: direct light only, box filter 1, no denoising, no
adaptive sampling, no clamping, CPU, the given seed), renders N samples per pixel to a
32-bit EXR and exits. It prints one JSON line of its own clocks (seconds since it
started): bpy imported, file opened, render call start and end. `--reference` renders
through the harness's render_cycles instead (for the cached high-sample reference).
`--adaptive` turns Cycles' adaptive sampling back on at its defaults (noise threshold
0.01, automatic min samples: 64 at that threshold), as an artist's render has it.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

T0 = time.perf_counter()
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests"))   # the harness, imported as the tests do


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("blend")
    p.add_argument("output")
    p.add_argument("--samples", type=int, required=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--resolution", default="")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--reference", action="store_true")
    p.add_argument("--adaptive", action="store_true")
    a = p.parse_args()
    clocks = {}
    import bpy
    from support.cycles_reference import configure_cycles, configure_exr_output, render_cycles
    clocks["bpy_imported"] = time.perf_counter() - T0
    bpy.ops.wm.open_mainfile(filepath=os.path.abspath(a.blend))
    clocks["opened"] = time.perf_counter() - T0
    scene = bpy.context.scene
    res = tuple(int(x) for x in a.resolution.lower().split("x")) if a.resolution else None
    if a.reference:
        from tessera.core.image_io import write_image
        clocks["render_start"] = time.perf_counter() - T0
        rgba, _ = render_cycles(scene, samples=a.samples, seed=a.seed, threads=a.threads,
                                resolution=res)
        clocks["render_end"] = time.perf_counter() - T0
        write_image(a.output, rgba)
    else:
        configure_cycles(scene, a.samples, seed=a.seed, threads=a.threads)
        if a.adaptive:
            c = scene.cycles
            c.use_adaptive_sampling, c.adaptive_threshold, c.adaptive_min_samples = True, 0.01, 0
        configure_exr_output(scene, os.path.abspath(a.output), res)
        scene.render.use_file_extension = False
        clocks["render_start"] = time.perf_counter() - T0
        bpy.ops.render.render(write_still=True, scene=scene.name)
        clocks["render_end"] = time.perf_counter() - T0
    print(json.dumps(clocks), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
