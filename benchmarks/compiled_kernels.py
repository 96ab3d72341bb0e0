"""The compiled kernels (core/jit.py) against NumPy alone, the measurement that justifies
bundling numba:

1. the render stage: camera samples per second with the kernels and without
   (TESSERA_JIT=0), per scene, strategy and thread count, each configuration in its own
   process, the two taking turns (plan built once per process, one warm-up render, the
   best of `--repeats` renders timed);
2. the first render on a new machine, as a whole process (`tessera render`, start to
   image written): with an empty kernel cache (the kernels then compile in a background
   process while this render shades with NumPy), with NumPy only, and with the kernels
   cached; each cold precompute cache, the three taking turns.

    .venv/bin/python benchmarks/compiled_kernels.py [--scenes metal_sun window_room clutter]
        [--strategies mis regions] [--threads 1 2] [--samples 4] [--resolution 640x480]
        [--repeats 2] [--first-render-samples 16] [--rounds 2]

Machines are noisy: compare the ratios of one run.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
TESSERA = os.path.join(os.path.dirname(sys.executable), "tessera")

STAGE = r"""
import dataclasses, json, sys, time
from tessera.addon import export
from tessera.core import jit
from tessera.core.integrator import Renderer
from tessera.core.plan import plan_render
from tessera.core.settings import RenderSettings
blend, strategy, threads, samples, w, h, repeats = sys.argv[1:8]
scene = export.export_file(blend)
scene.camera = dataclasses.replace(scene.camera, resolution_x=int(w), resolution_y=int(h),
                                   resolution_percentage=100)
renderer = Renderer(plan_render(scene, RenderSettings(samples=int(samples), strategy=strategy,
                                                      threads=int(threads))))
renderer.render()
best = min((lambda t: (renderer.render(), time.perf_counter() - t)[1])(time.perf_counter())
           for _ in range(int(repeats)))
n = int(renderer.render().samples.sum())
print("RESULT " + json.dumps({"rate": n / best, "jit": jit.enabled}))
"""


def parse_args():
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenes", nargs="+", default=["metal_sun", "window_room", "clutter"])
    p.add_argument("--strategies", nargs="+", default=["mis", "regions"])
    p.add_argument("--threads", nargs="+", type=int, default=[1, 2])
    p.add_argument("--samples", type=int, default=4)
    p.add_argument("--resolution", default="640x480")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--first-render-samples", type=int, default=16)
    p.add_argument("--rounds", type=int, default=2, help="turns of the first-render trio")
    p.add_argument("--skip-stage", action="store_true")
    p.add_argument("--skip-first-render", action="store_true")
    return p.parse_args()


def stage_rate(blend, strategy, threads, samples, w, h, repeats, jit_on: bool) -> float:
    env = dict(os.environ, TESSERA_JIT="1" if jit_on else "0", OPENBLAS_NUM_THREADS="1")
    out = subprocess.run([sys.executable, "-c", STAGE, blend, strategy, str(threads),
                          str(samples), str(w), str(h), str(repeats)],
                         capture_output=True, text=True, env=env, check=True).stdout
    result = json.loads(out.split("RESULT ", 1)[1])
    if result["jit"] != jit_on:
        raise RuntimeError(f"the kernels were {'off' if jit_on else 'on'} where asked otherwise"
                           " (run `tessera compile-kernels` first)")
    return result["rate"]


def first_render(blend, samples, w, h, kind: str, work: str) -> float:
    """Whole-process seconds to the image written; kind: 'new machine', 'numpy', 'cached'."""
    env = dict(os.environ)
    if kind == "numpy":
        env["TESSERA_JIT"] = "0"
    elif kind == "new machine":
        env["NUMBA_CACHE_DIR"] = tempfile.mkdtemp(prefix="numba_", dir=work)
    out = os.path.join(work, f"{kind.replace(' ', '_')}.exr")
    cache = tempfile.mkdtemp(prefix="pc_", dir=work)
    start = time.time()
    subprocess.run([TESSERA, "render", blend, "-o", out, "--samples", str(samples),
                    "--resolution", f"{w}x{h}", "--precompute-cache-dir", cache],
                   check=True, capture_output=True, env=env)
    seconds = os.path.getmtime(out) - start
    if kind == "new machine":       # let its background compile finish before the next run
        marker_dir = env["NUMBA_CACHE_DIR"]
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not any(
                f.endswith(".ready") for f in os.listdir(marker_dir)):
            time.sleep(0.5)
    return seconds


def table(header, rows):
    print("| " + " | ".join(header) + " |")
    print("|" + "---|" * len(header))
    for r in rows:
        print("| " + " | ".join(str(x) for x in r) + " |")


def main() -> int:
    a = parse_args()
    w, h = (int(x) for x in a.resolution.split("x"))
    print(f"# compiled_kernels.py {time.strftime('%Y-%m-%d %H:%M')}, {a.resolution}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}", flush=True)
    blends = {s: os.path.join(ROOT, "sample_blends", s + ".blend") for s in a.scenes}
    if not a.skip_stage:
        rows = []
        for scene, blend in blends.items():
            for strategy in a.strategies:
                for threads in a.threads:
                    on, off = [], []
                    for _ in range(2):          # the two take turns
                        on.append(stage_rate(blend, strategy, threads, a.samples, w, h,
                                             a.repeats, True))
                        off.append(stage_rate(blend, strategy, threads, a.samples, w, h,
                                              a.repeats, False))
                    rows.append([scene, strategy, threads, f"{max(off) / 1e6:.3f}",
                                 f"{max(on) / 1e6:.3f}", f"{max(on) / max(off):.2f}"])
                    print("# " + " ".join(str(x) for x in rows[-1]), flush=True)
        print(f"\nRender stage, {a.samples} spp, best of {a.repeats} renders per process, best "
              "of 2 processes (M camera samples/s):\n")
        table(["scene", "strategy", "threads", "NumPy", "compiled", "compiled ÷ NumPy"], rows)
    if not a.skip_first_render:
        kinds = ["new machine", "numpy", "cached"]
        times = {(s, k): [] for s in blends for k in kinds}
        with tempfile.TemporaryDirectory() as work:
            for _ in range(a.rounds):
                for scene, blend in blends.items():
                    for kind in kinds:
                        times[scene, kind].append(first_render(blend, a.first_render_samples,
                                                               w, h, kind, work))
                        print(f"# {scene} {kind}: {times[scene, kind][-1]:.2f} s", flush=True)
        print(f"\nFirst render, whole process, `auto`, {a.first_render_samples} spp, cold "
              f"precompute cache, median of {a.rounds} (seconds):\n")
        rows = []
        for scene in blends:
            med = {k: statistics.median(times[scene, k]) for k in kinds}
            rows.append([scene, f"{med['numpy']:.1f}", f"{med['new machine']:.1f}",
                         f"{med['cached']:.1f}", f"{med['new machine'] / med['numpy']:.2f}",
                         f"{med['cached'] / med['numpy']:.2f}"])
        table(["scene", "NumPy only", "kernels not cached yet", "kernels cached",
               "not cached ÷ NumPy", "cached ÷ NumPy"], rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
