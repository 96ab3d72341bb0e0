"""From a Blender scene to a Tessera result: the one code path the render engine, the
operators and the `tessera` command line share."""
from __future__ import annotations

import dataclasses
import threading
import time

from ..core.cancel import check as check_cancel
from ..core.integrator import Renderer, RenderResult
from ..core.plan import plan_render
from ..core.precompute_cache import PrecomputeCache
from ..core.scheduler import POLL_SECONDS
from ..core.settings import RenderSettings


def prepare(scene, settings: RenderSettings, camera_overrides: dict | None = None,
            should_stop=None, disk=None) -> Renderer:
    """The Renderer of a core.Scene's plan (core/plan.py); camera_overrides replace Camera
    fields (resolution etc.).

    `disk`: the render's precompute cache (core/precompute_cache.py), if the export made
    it already; else the plan makes the settings' one.

    With `should_stop`, the build (seconds, the first time a world is seen) runs in a
    thread while this one asks should_stop every POLL_SECONDS, and a yes raises
    RenderCancelled at once; the build then ends at its next map chunk or stage (what it
    finished is in the precompute cache for the next render)."""
    if camera_overrides:
        scene.camera = dataclasses.replace(scene.camera, **camera_overrides)
        scene.validate()
    if should_stop is None:
        return Renderer(plan_render(scene, settings, disk=disk))
    stopped = threading.Event()
    outcome: dict = {}

    def build():
        try:
            outcome["renderer"] = Renderer(plan_render(scene, settings, stopped.is_set, disk))
        except BaseException as e:      # handed to the caller's thread
            outcome["error"] = e
    worker = threading.Thread(target=build, name="tessera-prepare", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(POLL_SECONDS)
            if worker.is_alive():
                check_cancel(should_stop)
    finally:
        if worker.is_alive():       # cancelled, or should_stop / the wait itself failed
            stopped.set()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["renderer"]


def render_scene(scene, settings: RenderSettings, camera_overrides: dict | None = None,
                 export_seconds: float = 0.0, disk=None, **callbacks) -> RenderResult:
    renderer = prepare(scene, settings, camera_overrides, callbacks.get("should_stop"), disk)
    result = renderer.render(**callbacks)
    result.stats.time["export"] = export_seconds
    return result


def render_depsgraph(depsgraph, settings: RenderSettings, **kwargs) -> RenderResult:
    from .export import export_scene
    t = time.perf_counter()
    disk = PrecomputeCache.for_settings(settings)     # one per render: the bake's and the plan's
    scene = export_scene(depsgraph, disk)
    return render_scene(scene, settings, export_seconds=time.perf_counter() - t, disk=disk,
                        **kwargs)

