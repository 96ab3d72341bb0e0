"""The window manager's progress indicator (the cursor's counter), where there is one."""
from __future__ import annotations


class Progress:
    """Context manager; call it with a fraction in [0, 1]. A no-op without a window
    manager (background mode) or when Blender refuses."""

    def __init__(self, window_manager):
        self._wm = window_manager if hasattr(window_manager, "progress_begin") else None

    def __enter__(self) -> "Progress":
        if self._wm is not None:
            try:
                self._wm.progress_begin(0.0, 1.0)
            except (RuntimeError, AttributeError):
                self._wm = None
        return self

    def __call__(self, fraction: float, *_info) -> None:
        # the render's progress callback also passes an info dict: ignored here
        if self._wm is not None:
            self._wm.progress_update(min(1.0, max(0.0, float(fraction))))

    def __exit__(self, *exc) -> bool:
        if self._wm is not None:
            self._wm.progress_end()
        return False
