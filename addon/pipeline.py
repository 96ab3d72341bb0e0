"""From a Blender scene to a Tessera result: the one code path the render engine, the
operators and the `tessera` command line share."""
from __future__ import annotations

import dataclasses
import time

from ..core.integrator import Renderer, RenderResult, RenderSettings


def prepare(scene, settings: RenderSettings, camera_overrides: dict | None = None,
            should_stop=None) -> Renderer:
    """The Renderer of a core.Scene; camera_overrides replace Camera fields (resolution etc.).

    Raises core.integrator.RenderCancelled when `should_stop` says so during the build."""
    if camera_overrides:
        scene.camera = dataclasses.replace(scene.camera, **camera_overrides)
        scene.validate()
    return Renderer(scene, settings, should_stop)


def render_scene(scene, settings: RenderSettings, camera_overrides: dict | None = None,
                 export_seconds: float = 0.0, **callbacks) -> RenderResult:
    renderer = prepare(scene, settings, camera_overrides, callbacks.get("should_stop"))
    result = renderer.render(**callbacks)
    result.stats["time"]["export"] = export_seconds
    return result


def render_depsgraph(depsgraph, settings: RenderSettings, **kwargs) -> RenderResult:
    from .export import export_scene
    t = time.perf_counter()
    scene = export_scene(depsgraph)
    return render_scene(scene, settings, export_seconds=time.perf_counter() - t, **kwargs)


def render_file(path: str, settings: RenderSettings, **kwargs) -> RenderResult:
    from .export import export_file
    t = time.perf_counter()
    scene = export_file(path)
    return render_scene(scene, settings, export_seconds=time.perf_counter() - t, **kwargs)
