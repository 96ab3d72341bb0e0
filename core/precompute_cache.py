"""On-disk cache for precomputed data (tessellations, convolution maps).

One entry is one ``.npz`` file of plain arrays, named ``<kind>-<key[:32]>.npz`` and keyed
by a sha256 content hash (`content_key`) of everything that determines it plus
`FORMAT_VERSION`. Files are written to a temporary name in the cache directory and moved
into place with `os.replace`, so a reader sees either the old entry or the new one, never
half a file. Nothing is pickled: arrays are saved as .npy members and loaded with
``allow_pickle=False``. The full key, the kind, the format version and a checksum of the
arrays are stored inside the file and checked on load, so a stale entry, a
32-hex-digit prefix collision or an entry changed after it was written is rebuilt, as is
any file that fails to load (with a warning); the callers' parsers then check the
contents themselves. A cache that cannot be
written to warns once and carries on without storing.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import pathlib
import re
import struct
import tempfile
import threading
import time
import warnings
from typing import Any, Callable, Optional, Union

import numpy as np

from .environment import Environment
from .scene import World

FORMAT_VERSION = 2      # 2: entries carry a checksum of their arrays

# Members every entry carries besides the caller's arrays; callers may not use these names.
_VERSION_MEMBER = "__tessera_format__"
_KEY_MEMBER = "__tessera_key__"
_KIND_MEMBER = "__tessera_kind__"
_CHECKSUM_MEMBER = "__tessera_checksum__"
_RESERVED = (_VERSION_MEMBER, _KEY_MEMBER, _KIND_MEMBER, _CHECKSUM_MEMBER)

_ENTRY_NAME = re.compile(r"^[a-z0-9_]+-[0-9a-f]{32}\.npz$")
_TEMP_NAME = re.compile(r"^\.[a-z0-9_]+-[0-9a-f]{32}\..*\.tmp$")
_KEY_FORMAT = re.compile(r"^[0-9a-f]{32,}$")
# A temp file this old belongs to a writer that died, not to one still writing.
_ORPHAN_TEMP_SECONDS = 3600.0


class PrecomputeCacheWarning(RuntimeWarning):
    """The cache could not be used as asked (bad entry, unwritable directory)."""


# the folder an embedding application names (Blender: the extension's user folder,
# set at registration); None outside one
_APPLICATION_DIR: Optional[pathlib.Path] = None
DEFAULT_LIMIT_BYTES = 2 << 30       # 2 GiB


def set_application_cache_dir(path) -> None:
    """Make `path` the default folder (None: back to the user cache folder)."""
    global _APPLICATION_DIR
    _APPLICATION_DIR = None if path is None else pathlib.Path(path)


def default_cache_dir() -> pathlib.Path:
    """$TESSERA_CACHE_DIR, else the application's folder (inside Blender: the extension's
    user folder), else $XDG_CACHE_HOME/tessera, else ~/.cache/tessera."""
    own = os.environ.get("TESSERA_CACHE_DIR")
    if own:
        return pathlib.Path(own).expanduser()
    if _APPLICATION_DIR is not None:
        return _APPLICATION_DIR
    xdg = os.environ.get("XDG_CACHE_HOME")
    # the XDG spec says a relative value is invalid and must be ignored
    if xdg and os.path.isabs(xdg):
        return pathlib.Path(xdg) / "tessera"
    return pathlib.Path.home() / ".cache" / "tessera"


# -- content hashing --------------------------------------------------------------------
def _hash_bytes(h, tag: bytes, payload: bytes) -> None:
    # tag + length prefix make the encoding unambiguous (no two values share a stream)
    h.update(tag)
    h.update(struct.pack("<Q", len(payload)))
    h.update(payload)


def _hash_array(h, a: np.ndarray, where: str) -> None:
    if a.dtype.hasobject:
        raise TypeError(f"{where}: object arrays cannot be hashed")
    # little-endian so the key does not depend on how the array happens to be stored
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    a = np.ascontiguousarray(a)
    _hash_bytes(h, b"A", repr(np.lib.format.dtype_to_descr(a.dtype)).encode())
    _hash_bytes(h, b"s", struct.pack(f"<{a.ndim}q", *a.shape))
    h.update(b"d")
    h.update(struct.pack("<Q", a.nbytes))
    if a.nbytes:
        h.update(a.reshape(-1).view(np.uint8))


def _hash_value(h, value, where: str) -> None:
    if isinstance(value, np.generic) and (
            isinstance(value, (np.bool_, np.integer))
            or (isinstance(value, np.floating) and value.itemsize <= 8)):
        value = value.item()         # exact: numpy scalars hash as the Python number they hold
    if value is None:
        _hash_bytes(h, b"N", b"")
    elif isinstance(value, bool):
        _hash_bytes(h, b"B", b"\x01" if value else b"\x00")
    elif isinstance(value, int):
        _hash_bytes(h, b"I", str(value).encode())
    elif isinstance(value, float):
        _hash_bytes(h, b"F", struct.pack("<d", value))       # exact bits, no rounding
    elif isinstance(value, str):
        _hash_bytes(h, b"S", value.encode("utf-8"))
    elif isinstance(value, (bytes, bytearray, memoryview)):
        _hash_bytes(h, b"Y", bytes(value))
    elif isinstance(value, (np.ndarray, np.generic)):
        _hash_array(h, np.asarray(value), where)
    elif isinstance(value, (tuple, list)):
        # tuples and lists hash alike, so settings read back from JSON give the same key
        _hash_bytes(h, b"Q", struct.pack("<Q", len(value)))
        for i, item in enumerate(value):
            _hash_value(h, item, f"{where}[{i}]")
    else:
        raise TypeError(f"{where}: cannot hash a {type(value).__name__} "
                        "(use arrays, bytes, str, int, float, bool, None or tuples of them)")


def content_key(kind: str, **parts) -> str:
    """sha256 hex digest of FORMAT_VERSION, `kind` and `parts` (taken in name order).

    A part may be an ndarray (dtype, shape and bytes hashed), bytes, str, int, float
    (exact bits), bool, None, or a tuple/list of those, nested. Tuples and lists hash
    alike; a real numpy scalar hashes as the Python int/float/bool it holds."""
    if not isinstance(kind, str):
        raise TypeError(f"kind must be a str, got {type(kind).__name__}")
    h = hashlib.sha256()
    _hash_bytes(h, b"tessera-precompute", struct.pack("<q", FORMAT_VERSION))
    _hash_bytes(h, b"K", kind.encode("utf-8"))
    for name in sorted(parts):
        _hash_bytes(h, b"P", name.encode("utf-8"))
        _hash_value(h, parts[name], name)
    return h.hexdigest()


def environment_fingerprint(environment) -> str:
    """Content hash of what determines an environment's radiance: image pixels (or None),
    colour, strength, and the Mapping node's rotation, scale and location.

    Accepts a core.environment.Environment, or a World (wrapped in one first, so both give
    the same fingerprint)."""
    if isinstance(environment, World):
        environment = Environment(environment)
    return content_key(
        "environment",
        image=environment.pixels_digest,
        color=np.asarray(environment.color, np.float64).reshape(-1),
        strength=float(environment.strength),
        rotation=np.asarray(environment.rotation, np.float64).reshape(3, 3),
        scale=np.asarray(environment.scale, np.float64).reshape(3),
        location=np.asarray(environment.location, np.float64).reshape(3),
    )


def camera_key(camera) -> list:
    """What of a core.scene.Camera determines its rays: every field but the far clip (rays
    are not cut there), with the resolution as the pixel size actually rendered."""
    skip = {"clip_end", "resolution_x", "resolution_y", "resolution_percentage"}
    fields = [[f.name, getattr(camera, f.name)] for f in dataclasses.fields(camera)
              if f.name not in skip]
    return fields + [["width", camera.width], ["height", camera.height]]


# -- the cache --------------------------------------------------------------------------
def _sanitize_kind(kind: str) -> str:
    name = re.sub(r"[^a-z0-9_]", "_", str(kind).lower())
    return name or "entry"


def _checksum(arrays: dict) -> str:
    """Digest of the caller's arrays as written (names, dtypes, shapes, bytes): an entry
    whose members were changed after writing, in any way, no longer matches it."""
    h = hashlib.blake2b(digest_size=16)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}\0{a.dtype.str}\0{a.shape}\0".encode())
        h.update(a.view(np.uint8).reshape(-1) if a.size else b"")
    return h.hexdigest()


def _write_npz(file, payload: dict) -> None:
    """Write the entry's arrays (a seam so tests can make a write fail half way)."""
    np.savez(file, **payload)


class _BadEntry(Exception):
    """An entry file that exists but cannot be used; the message says why."""


def _as_npz(loaded):
    if not isinstance(loaded, np.lib.npyio.NpzFile):
        raise _BadEntry("not an .npz archive")
    return loaded


class PrecomputeCache:
    """Arrays cached on disk under content keys; see the module docstring.

    `stats` holds "calls": one record per get_or_build call, {"kind", "key", "hit",
    "seconds" (wall time of the call: load on a hit, build + store on a miss), "bytes"
    (file size read or written, 0 when nothing touched the disk), "rebuilt" (why an
    existing entry was thrown away, else None)}, and running totals "hits", "misses",
    "seconds"."""

    def __init__(self, directory: Union[pathlib.Path, str, None] = None,
                 enabled: bool = True, limit_bytes: Optional[int] = DEFAULT_LIMIT_BYTES):
        self.directory = (pathlib.Path(directory) if directory is not None
                          else default_cache_dir())
        self.enabled = bool(enabled)
        # the folder's entries are kept under this many bytes, least recently used
        # evicted first (None: no bound)
        self.limit_bytes = limit_bytes
        self.stats: dict = {"calls": [], "hits": 0, "misses": 0, "seconds": 0.0}
        self._lock = threading.Lock()
        self._writable = True          # cleared (one warning) when the directory refuses writes
        self._warned_write = False

    @classmethod
    def for_settings(cls, settings) -> "PrecomputeCache":
        """The cache a render's settings (core/settings.py) ask for: their folder (None:
        the default), on or off, and their size cap in GiB (0: none)."""
        limit = settings.precompute_cache_limit
        return cls(settings.precompute_cache_dir or None,      # "": the default, as in Blender
                   enabled=settings.use_precompute_cache,
                   limit_bytes=int(limit * (1 << 30)) if limit > 0 else None)

    def path_for(self, kind: str, key: str) -> pathlib.Path:
        """File of the entry (kind, key)."""
        if not isinstance(key, str) or not _KEY_FORMAT.match(key):
            raise ValueError(f"cache key must be at least 32 lowercase hex digits, got {key!r}")
        return self.directory / f"{_sanitize_kind(kind)}-{key[:32]}.npz"

    # -- reading ---------------------------------------------------------------------
    def load(self, kind: str, key: str) -> Optional[dict[str, np.ndarray]]:
        """The entry's arrays, fully in memory, or None when absent, disabled or unusable
        (an unusable file is reported with a warning and deleted)."""
        arrays, _, _ = self._load(kind, key)
        return arrays

    def _load(self, kind: str, key: str):
        """(arrays or None, reason a bad entry was discarded or None, file size)."""
        if not self.enabled:
            return None, None, 0
        path = self.path_for(kind, key)
        try:
            before = os.stat(path)
        except OSError:
            return None, None, 0        # a plain miss (or unreadable dir: nothing to reuse)
        try:
            arrays = self._read(path, kind, key)
        except Exception as exc:        # any failure means rebuild, never a failed render
            reason = str(exc) if isinstance(exc, _BadEntry) else f"{type(exc).__name__}: {exc}"
            warnings.warn(f"Tessera precompute cache: discarding {path} ({reason}); "
                          "rebuilding it", PrecomputeCacheWarning, stacklevel=3)
            self._discard(path, before)
            return None, reason, 0
        try:
            os.utime(path)              # recently used: the last to be evicted
        except OSError:
            pass
        return arrays, None, before.st_size

    @staticmethod
    def _read(path: pathlib.Path, kind: str, key: str) -> dict[str, np.ndarray]:
        # our own handle, so it is closed even when np.load fails on a broken archive
        with open(path, "rb") as file, _as_npz(np.load(file, allow_pickle=False)) as npz:
            names = set(npz.files)
            missing = [m for m in _RESERVED if m not in names]
            if missing:
                raise _BadEntry(f"missing member {missing[0]!r}")
            version = npz[_VERSION_MEMBER]
            if version.shape != () or version.dtype.kind not in "iu" \
                    or int(version) != FORMAT_VERSION:
                raise _BadEntry(f"stale: format version {version.tolist()!r}, "
                                f"expected {FORMAT_VERSION}")
            stored_key = npz[_KEY_MEMBER]
            if stored_key.shape != () or str(stored_key) != key:
                raise _BadEntry("stored key does not match (stale entry or prefix collision)")
            stored_kind = npz[_KIND_MEMBER]
            if stored_kind.shape != () or str(stored_kind) != kind:
                raise _BadEntry(f"stored kind {str(stored_kind)!r} is not {kind!r}")
            # reading each member here (not lazily) checks its CRC and detaches it from the file
            arrays = {name: npz[name] for name in npz.files if name not in _RESERVED}
            stored_sum = npz[_CHECKSUM_MEMBER]
        for name, value in arrays.items():
            if not isinstance(value, np.ndarray):      # NpzFile hands non-.npy members as bytes
                raise _BadEntry(f"member {name!r} is not an array")
        if stored_sum.shape != () or str(stored_sum) != _checksum(arrays):
            raise _BadEntry("its arrays do not match the checksum written with them")
        return arrays

    @staticmethod
    def _discard(path: pathlib.Path, seen: os.stat_result) -> None:
        try:
            now = os.stat(path)
            # another process may have replaced the bad file with a good one meanwhile
            if (now.st_ino, now.st_size, now.st_mtime_ns) == \
                    (seen.st_ino, seen.st_size, seen.st_mtime_ns):
                os.remove(path)
        except OSError:
            pass

    # -- writing ---------------------------------------------------------------------
    def store(self, kind: str, key: str, arrays: dict[str, np.ndarray]) -> None:
        """Write the entry atomically. Never raises for disk trouble (warns instead);
        raises TypeError/ValueError for arrays that cannot be stored without pickle."""
        self._store(kind, key, arrays)

    def _store(self, kind: str, key: str, arrays: dict) -> int:
        """Bytes written (0 when nothing was written)."""
        path = self.path_for(kind, key)
        payload = self._payload(kind, key, arrays)
        if not self.enabled or not self._writable:
            return 0
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            # unique per process and thread, in the same directory so os.replace is a rename
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp",
                                       dir=self.directory)
        except OSError as exc:
            self._writable = False
            self._warn_write(f"cannot write to {self.directory} ({exc}); "
                             "continuing without caching")
            return 0
        moved = False
        try:
            with os.fdopen(fd, "wb") as file:
                _write_npz(file, payload)
            size = os.path.getsize(tmp)
            os.replace(tmp, path)
            moved = True
            self._evict(keep=path)
            return size
        except OSError as exc:          # disk full, a reader holding the file on Windows...
            self._warn_write(f"could not write {path} ({exc}); continuing without it")
            return 0
        finally:
            if not moved:               # also on non-OSError failures: leave no temp file
                try:
                    os.remove(tmp)
                except OSError:
                    pass

    def _evict(self, keep: pathlib.Path) -> None:
        """Delete the least recently used entries (by modification time: a hit touches
        its file) until the folder is within limit_bytes; never `keep`."""
        if self.limit_bytes is None:
            return
        entries = []
        for path in self.directory.glob("*.npz"):
            try:
                st = path.stat()
            except OSError:
                continue            # another process removed it
            entries.append((st.st_mtime_ns, st.st_size, path))
        total = sum(size for _, size, _ in entries)
        for _, size, path in sorted(entries):
            if total <= self.limit_bytes:
                break
            if path == keep:
                continue
            try:
                path.unlink()
                total -= size
            except OSError:
                pass

    @staticmethod
    def _payload(kind: str, key: str, arrays) -> dict:
        if not isinstance(arrays, dict):
            raise TypeError(f"cache entries are dicts of arrays, got {type(arrays).__name__}")
        payload = {}
        for name, value in arrays.items():
            if not isinstance(name, str) or not name or name in _RESERVED:
                raise ValueError(f"array name {name!r} cannot be stored")
            a = np.asarray(value)
            if a.dtype.hasobject:
                raise TypeError(f"array {name!r} has object dtype; it would need pickle")
            payload[name] = a
        payload[_CHECKSUM_MEMBER] = np.array(_checksum(payload))
        payload[_VERSION_MEMBER] = np.array(FORMAT_VERSION, np.int64)
        payload[_KEY_MEMBER] = np.array(key)
        payload[_KIND_MEMBER] = np.array(kind)
        return payload

    def _warn_write(self, message: str) -> None:
        # once per cache: a render makes one (core/plan.py, shared with the World's bake)
        with self._lock:
            if self._warned_write:
                return
            self._warned_write = True
        warnings.warn(f"Tessera precompute cache: {message}", PrecomputeCacheWarning,
                      stacklevel=4)

    # -- both ------------------------------------------------------------------------
    @property
    def calls(self) -> list[dict]:
        """One record per get_or_build call, oldest first (see the class docstring)."""
        return self.stats["calls"]

    def get_or_build(self, kind: str, key: str, build: Callable[[], dict[str, np.ndarray]],
                     parse: Callable[[dict[str, np.ndarray]], Any] = dict) -> Any:
        """parse(arrays) of the cached entry, or of build()'s arrays stored for next time.

        The one place that rebuilds: an entry that fails to load, or that `parse` refuses
        (ValueError, KeyError, TypeError: readable, but not what this version expects),
        is rebuilt and replaced, with one warning. Recorded in `stats`."""
        start = time.perf_counter()
        arrays, reason, nbytes = self._load(kind, key)
        value = None
        if arrays is not None:
            try:
                value = parse(arrays)
            except (ValueError, KeyError, TypeError) as exc:
                reason = f"unusable: {exc}"
                warnings.warn(f"Tessera precompute cache: {kind} entry {key[:12]} unusable "
                              f"({exc}); rebuilding it", PrecomputeCacheWarning, stacklevel=2)
                arrays = None
        hit = arrays is not None
        if not hit:
            built = build()
            # validate even when not caching, so a bad builder fails the same way everywhere
            self._payload(kind, key, built)
            arrays = {name: np.asarray(value) for name, value in built.items()}
            nbytes = self._store(kind, key, arrays)
            # parsed as stored: a later read gives the same value
            value = parse(arrays)
        seconds = time.perf_counter() - start
        record = {"kind": kind, "key": key, "hit": hit, "seconds": seconds,
                  "bytes": int(nbytes), "rebuilt": reason}
        with self._lock:
            self.stats["calls"].append(record)
            self.stats["hits" if hit else "misses"] += 1
            self.stats["seconds"] += seconds
        return value

    def clear(self) -> int:
        """Delete this cache's entries (and temp files left by writers that died); other
        files in the directory are left alone. Returns how many files were removed."""
        if not self.enabled:
            return 0
        try:
            names = os.listdir(self.directory)
        except OSError:
            return 0
        removed = 0
        now = time.time()
        for name in names:
            path = self.directory / name
            try:
                if _ENTRY_NAME.match(name):
                    if not path.is_file():
                        continue
                elif _TEMP_NAME.match(name):
                    # a recent temp file may belong to a store still in progress
                    if now - path.stat().st_mtime < _ORPHAN_TEMP_SECONDS:
                        continue
                else:
                    continue
                os.remove(path)
                removed += 1
            except OSError:
                pass
        return removed
