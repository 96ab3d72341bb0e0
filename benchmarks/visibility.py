"""The visibility cache against `regions` without it, at equal samples and equal time.

    .venv/bin/python benchmarks/visibility.py [--samples 16] [--resolution 160x120]
        [--configs 8x256 16x512 16x1024 32x2048] [--spacings 8] [--extra 16x512@4 ...]
        [--seeds 3] [--scenes ...]
        [--force]

For every sample scene and cache configuration (RxK: R x R texels per image, K rays per
cache point; and the grid spacing in pixels) the table gives the median relMSE over seeds
at equal samples and at equal time, each as a ratio to `regions` without the cache, with
the pre-pass's time, points, rays and memory (what queries hold) and the share of the
direct light it found blocked. Every cache render is timed right after a no-cache render
of the same seed (the "(off)" time), so the machine's drift cancels in the ratios. Equal time is given two ways: from the efficiencies (relMSE x seconds, pre-pass
included, which an unbiased estimator's relMSE ~ 1/time makes the equal-time ratio, free
of the pass granularity), and measured: the cache's render gets the no-cache render's time
minus its own pre-pass as its time limit. The reference is the
cached high-sample Cycles render of compare_cycles.py. Scenes whose pre-pass finds little
of the light blocked drop the cache (the row says so); --force keeps it anyway, to measure
what the drop rule saves.
"""
from __future__ import annotations

import os
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from compare_cycles import benchmark_parser, measured_render, print_table, sample_scene  # noqa: E402


def parse_args():
    p = benchmark_parser(__doc__)
    p.add_argument("--configs", nargs="+", default=["8x256", "16x512", "16x1024", "32x2048"])
    p.add_argument("--spacings", nargs="+", type=int, default=[8])
    p.add_argument("--extra", nargs="*", default=[], metavar="RxK@S",
                   help="more configurations with their own spacing, e.g. 16x512@4")
    p.add_argument("--regions", type=int, default=256)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--force", action="store_true", help="never drop the cache")
    return p.parse_args()


def render(scene, ref, seed: int, **settings):
    """(relMSE, render seconds, spp reached, renderer) of one render; the pre-pass and
    the other precomputation happen before the clock starts."""
    m = measured_render(scene, ref, seed, **settings)
    return m.relmse, m.seconds, m.result.stats.samples_per_pixel["mean"], m.renderer


def main() -> int:
    args = parse_args()
    if args.force:
        from tessera.core import visibility_prepass
        visibility_prepass.DROP_SHARE = 0.0
    w, h = args.resolution
    seeds = range(1, args.seeds + 1)
    rows = []
    for name in args.scenes:
        scene, ref = sample_scene(name, (w, h), args.reference_samples)
        common = dict(strategy="regions", regions=args.regions)

        def base(seed):
            return render(scene, ref, seed, samples=args.samples, use_visibility_cache=False, **common)
        first = [base(s) for s in seeds]
        base_err = statistics.median(b[0] for b in first)
        rows.append([name, "off", "", f"{base_err:.3e}", "1.00",
                     f"{statistics.median(b[1] for b in first):.2f}", "", "1.00",
                     f"{base_err:.3e}", "1.00", f"{args.samples}", "", "", "", "", ""])
        configs = [(spacing, cfg) for spacing in args.spacings for cfg in args.configs]
        configs += [(int(x.split("@")[1]), x.split("@")[0]) for x in args.extra]
        for spacing, cfg in configs:
            res, rays = (int(x) for x in cfg.split("x"))
            vis = dict(visibility_resolution=res, visibility_rays=rays, visibility_spacing=spacing, **common)
            # each cache render is timed right after a no-cache render of the same seed:
            # the machine's drift over a long run cancels in the ratios
            eq, et, base_times = [], [], []
            for s in seeds:
                base_times.append(base(s)[1])
                eq.append(render(scene, ref, s, samples=args.samples, **vis))
                prepass = eq[-1][3].plan.precompute.get("visibility", {}).get("seconds", 0.0)
                et.append(render(scene, ref, s, samples=0,
                                 time_limit=max(base_times[-1] - prepass, 0.05), **vis))
            report = eq[0][3].plan.precompute.get("visibility", {})
            prepass = report.get("seconds", 0.0)
            base_time = statistics.median(base_times)
            e_eq = statistics.median(x[0] for x in eq)
            t_eq = statistics.median(x[1] for x in eq)
            e_et = statistics.median(x[0] for x in et)
            efficiency = e_eq * (t_eq + prepass) / (base_err * base_time)
            rows.append([
                name, f"{res}x{rays}", str(spacing), f"{e_eq:.3e}", f"{e_eq / base_err:.2f}",
                f"{t_eq:.2f} ({base_time:.2f})", f"{prepass:.2f}", f"{efficiency:.2f}", f"{e_et:.3e}",
                f"{e_et / base_err:.2f}", f"{statistics.median(x[2] for x in et):.1f}",
                str(report.get("points", "")), str(report.get("rays", "")),
                f"{report.get('bytes', 0) / 2 ** 20:.2f}",
                f"{100 * report.get('occluded_share', 0.0):.0f} %",
                "dropped" if report.get("dropped") else ""])
            print(" | ".join(rows[-1]), file=sys.stderr, flush=True)
    from tessera.core.settings import RenderSettings
    defaults = RenderSettings()
    print(f"\n{w}x{h}, {args.samples} spp x {defaults.light_samples} light samples, "
          f"{defaults.mis_heuristic} heuristic, M = {args.regions}, median of {args.seeds} seeds, "
          f"{os.cpu_count()} cores\n")
    header = ["scene", "cache RxK", "spacing px", "relMSE eq. spp", "/ off", "render s (off)",
              "pre-pass s", "eq. time / off (efficiency)", "relMSE eq. time (measured)", "/ off",
              "spp in time", "points", "rays", "MiB", "light blocked", ""]
    print_table(header, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
