"""Python warnings raised during a render or an operator, handed to the user as reports.

Exporter and precompute-cache warnings are meant for the artist: they become WARNING
reports (the status bar and the Info editor), as do the notes a render lists in its
stats (Scene.validate's cleaning warns as a plain RuntimeWarning). Any other warning goes
back to Python's own machinery, as if it had not been caught.
"""
from __future__ import annotations

import contextlib
import traceback
import warnings

from ..core.scene import SceneError
from .export import ExportWarning
from ..core.precompute_cache import PrecomputeCacheWarning

USER_WARNINGS = (ExportWarning, PrecomputeCacheWarning)
# an Info log flooded by one bad scene helps nobody: the rest is counted
MAX_REPORTS = 12


@contextlib.contextmanager
def warnings_reported(operator):
    """Report the user-facing warnings raised inside the block (also when it raises)
    through operator.report (an Operator's or a RenderEngine's).

    Yields a list: messages the block appends (a scene's own notes) are reported too,
    each message once."""
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        # "always": a message seen in an earlier run must be reported again
        warnings.simplefilter("always")
        try:
            yield notes
        finally:
            pending = list(caught)
    report_warnings(operator, pending, notes)


def report_warnings(operator, caught, notes=()) -> None:
    messages = []
    for w in caught:
        if issubclass(w.category, USER_WARNINGS):
            messages.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno, source=w.source)
    messages = list(dict.fromkeys(messages + [str(m) for m in notes]))
    for text in messages[:MAX_REPORTS]:
        operator.report({'WARNING'}, f"Tessera: {text}")
    if len(messages) > MAX_REPORTS:
        operator.report({'WARNING'}, f"Tessera: {len(messages) - MAX_REPORTS} more warnings")


def failure_message(error: Exception, *expected: type) -> str:
    """What to tell the user of an exception: the message of a scene or settings problem
    (SceneError, ValueError, or the `expected` types); for anything else, a bug, an
    'internal error' line, with the traceback printed to the console."""
    if isinstance(error, (SceneError, ValueError, *expected)):
        return str(error)
    traceback.print_exception(error)
    return f"internal error ({type(error).__name__}: {error}); see the console"
