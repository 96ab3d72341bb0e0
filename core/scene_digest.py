"""One content hash of everything a Scene holds, for cache entries that depend on all
of it (the pilot's measurements, core/plan.py).

The scene is walked as data: dataclasses by their fields (class name included), dicts by
sorted key, lists, arrays (dtype, shape and bytes, each array hashed once however often it
is shared, as one image is by the textures that read it), numbers, strings. Anything else
(an object the walk does not know) makes the digest None: the caller then does not cache,
rather than keying on a partial description.
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Optional

import numpy as np

from .precompute_cache import content_key


class _Opaque(TypeError):
    """The scene holds a value the walk cannot describe."""


def scene_digest(scene, known: Optional[dict] = None) -> Optional[str]:
    """sha256 hex digest of `scene` (a core.scene.Scene), or None (see the module).
    `known`: {id(array): a content digest of it} already computed (the World's pixels,
    which the other cache keys hash too), not hashed again."""
    try:
        return content_key("scene", scene=_describe(scene, dict(known or {}), "scene"))
    except _Opaque:
        return None


def _describe(value, arrays: dict, where: str):
    """`value` as nested lists of str, int, float, bool and None."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, np.generic):
        return _describe(value.item(), arrays, where) if value.dtype.kind in "biuf" else \
            _describe(np.asarray(value), arrays, where)
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise _Opaque(where)
        digest = arrays.get(id(value))
        if digest is None:
            data = np.ascontiguousarray(value)
            digest = hashlib.sha256(data.reshape(-1).view(np.uint8)).hexdigest()
            arrays[id(value)] = digest
        return ["array", value.dtype.str, list(value.shape), digest]
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return [type(value).__qualname__] + [
            [f.name, _describe(getattr(value, f.name), arrays, f"{where}.{f.name}")]
            for f in dataclasses.fields(value)]
    if isinstance(value, dict):
        items = sorted(value.items(), key=lambda kv: str(kv[0]))
        return ["dict"] + [[str(k), _describe(v, arrays, f"{where}[{k!r}]")] for k, v in items]
    if isinstance(value, (list, tuple)):
        return ["list"] + [_describe(v, arrays, f"{where}[{i}]") for i, v in enumerate(value)]
    raise _Opaque(f"{where}: {type(value).__name__}")
