"""On-disk cache for precomputed data: keys, round trips, corruption, atomicity."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import warnings

import numpy as np
import pytest

from tessera.core import precompute_cache as pc
from tessera.core.environment import Environment
from tessera.core.precompute_cache import (PrecomputeCache, PrecomputeCacheWarning,
                                           content_key, default_cache_dir,
                                           environment_fingerprint)
from tessera.core.scene import World

from support.scenes import sun_sky_image

KIND = "convolution_maps"


def sample_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    return {
        "maps": rng.random((3, 4, 5), dtype=np.float32),
        "scalar": np.array(np.pi),                                  # 0-d float64
        "empty": np.zeros((0, 3), np.int64),
        "mask": rng.random(17) > 0.5,
        "bytes": rng.integers(0, 256, (2, 9), dtype=np.uint8),
        "cplx": (rng.random(4) + 1j * rng.random(4)).astype(np.complex128),
        "fortran": np.asfortranarray(rng.random((6, 7))),
        "strided": np.arange(40, dtype=np.int16)[::3],
        "half": rng.random((2, 2)).astype(np.float16),
        "names": np.array(["left", "right"]),
    }


def key_for(tag: str = "a") -> str:
    return content_key(KIND, tag=tag)


def files(directory) -> list[str]:
    return sorted(os.listdir(directory))


def assert_same(got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for name, a in want.items():
        b = got[name]
        assert type(b) is np.ndarray, name
        assert b.dtype == a.dtype and b.shape == a.shape, name
        assert np.array_equal(b, a), name


class Builder:
    """A build() that counts its calls."""

    def __init__(self, arrays=None):
        self.arrays = sample_arrays() if arrays is None else arrays
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return dict(self.arrays)


@pytest.fixture
def no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


# -- keys ---------------------------------------------------------------------------
BASE = dict(lobes=np.arange(12.0).reshape(4, 3) / 4, alpha=0.25, levels=5,
            name="ggx", flags=(True, None, [1, 2.5]), blob=b"\x00\x01")


def test_key_is_stable_and_order_independent():
    k = content_key(KIND, **BASE)
    assert len(k) == 64 and int(k, 16) >= 0
    assert content_key(KIND, **BASE) == k
    reordered = dict(reversed(list(BASE.items())))
    assert content_key(KIND, **reordered) == k
    # the same values laid out differently in memory give the same key
    same = dict(BASE, lobes=np.asfortranarray(BASE["lobes"]))
    assert content_key(KIND, **same) == k
    big_endian = dict(BASE, lobes=BASE["lobes"].astype(">f8"))
    assert content_key(KIND, **big_endian) == k


def test_key_is_stable_across_processes():
    """No dependence on id(), str hash randomisation or the process."""
    code = ("import numpy as np; from tessera.core.precompute_cache import content_key; "
            "print(content_key('k', a=np.arange(6.0).reshape(2, 3), s='x', f=0.1, t=(1, None)))")
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, check=True).stdout.strip()
    assert out == content_key("k", a=np.arange(6.0).reshape(2, 3), s="x", f=0.1, t=(1, None))


@pytest.mark.parametrize("change", [
    "array_value", "dtype", "dtype_same_bytes", "shape", "float_ulp", "str", "kind",
    "part_name", "int_vs_float", "none_vs_zero", "bool_vs_int", "nesting", "bytes_vs_str",
    "missing_part",
])
def test_key_changes_when_any_part_changes(change):
    parts, kind = dict(BASE), KIND
    if change == "array_value":
        lobes = BASE["lobes"].copy()
        lobes[2, 1] = np.nextafter(lobes[2, 1], 2.0)
        parts["lobes"] = lobes
    elif change == "dtype":
        parts["lobes"] = BASE["lobes"].astype(np.float32)       # same values, exactly
    elif change == "dtype_same_bytes":
        parts["lobes"] = BASE["lobes"].view(np.int64)
    elif change == "shape":
        parts["lobes"] = BASE["lobes"].reshape(3, 4)
    elif change == "float_ulp":
        parts["alpha"] = float(np.nextafter(0.25, 1.0))
    elif change == "str":
        parts["name"] = "ggy"
    elif change == "kind":
        kind = KIND + "_"
    elif change == "part_name":
        parts["alpha2"] = parts.pop("alpha")
    elif change == "int_vs_float":
        parts["levels"] = 5.0
    elif change == "none_vs_zero":
        parts["flags"] = (True, 0, [1, 2.5])
    elif change == "bool_vs_int":
        parts["flags"] = (1, None, [1, 2.5])
    elif change == "nesting":
        parts["flags"] = (True, [None, 1], 2.5)
    elif change == "bytes_vs_str":
        parts["blob"] = "\x00\x01"
    elif change == "missing_part":
        del parts["blob"]
    assert content_key(kind, **parts) != content_key(KIND, **BASE)


def test_numbers_hash_by_exact_value():
    assert content_key(KIND, x=0.0) != content_key(KIND, x=-0.0)
    assert content_key(KIND, x=np.float64(0.1)) == content_key(KIND, x=0.1)
    assert content_key(KIND, x=np.float32(0.1)) != content_key(KIND, x=0.1)
    assert content_key(KIND, x=np.float32(0.5)) == content_key(KIND, x=0.5)
    assert content_key(KIND, x=np.int32(5)) == content_key(KIND, x=5)
    assert content_key(KIND, x=2 ** 70) != content_key(KIND, x=2 ** 70 + 1)
    assert content_key(KIND, x=(1, 2)) == content_key(KIND, x=[1, 2])


def test_key_depends_on_format_version(monkeypatch):
    k = content_key(KIND, **BASE)
    monkeypatch.setattr(pc, "FORMAT_VERSION", pc.FORMAT_VERSION + 1)
    assert content_key(KIND, **BASE) != k


@pytest.mark.parametrize("bad", [{1, 2}, {"a": 1}, object(), (1, [2, {3}]),
                                 np.array([None, 1], dtype=object)])
def test_key_rejects_unhashable_parts(bad):
    with pytest.raises(TypeError, match="p"):
        content_key(KIND, p=bad)


# -- environment fingerprint ---------------------------------------------------------
def test_environment_fingerprint_tracks_radiance_inputs():
    img = sun_sky_image(width=32, height=16)
    base = World(image=img.copy(), strength=1.5)
    fp = environment_fingerprint(Environment(base))
    assert environment_fingerprint(Environment(World(image=img.copy(), strength=1.5))) == fp
    assert environment_fingerprint(base) == fp            # a World is accepted as well

    one_pixel = img.copy()
    one_pixel[9, 20, 1] = np.nextafter(one_pixel[9, 20, 1], np.float32(np.inf))
    rot = np.eye(3)
    rot[:2, :2] = [[np.cos(1e-6), -np.sin(1e-6)], [np.sin(1e-6), np.cos(1e-6)]]
    variants = {
        "pixel": World(image=one_pixel, strength=1.5),
        "rotation": World(image=img.copy(), strength=1.5, rotation=rot),
        "strength": World(image=img.copy(), strength=1.5000001),
        "scale": World(image=img.copy(), strength=1.5, mapping_scale=np.array([1, 1, 2.0])),
        "location": World(image=img.copy(), strength=1.5,
                          mapping_location=np.array([0, 0, 0.1])),
        "no_image": World(image=None, strength=1.5),
    }
    fps = {name: environment_fingerprint(Environment(w)) for name, w in variants.items()}
    for name, other in fps.items():
        assert other != fp, name
    assert len(set(fps.values())) == len(fps)

    grey = environment_fingerprint(Environment(World(color=np.array([0.5, 0.5, 0.5]))))
    blue = environment_fingerprint(Environment(World(color=np.array([0.5, 0.5, 0.6]))))
    assert grey != blue


# -- round trip and hits --------------------------------------------------------------
def test_round_trip_keeps_dtype_shape_and_values(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path)
    want = sample_arrays()
    key = key_for()
    cache.store(KIND, key, want)
    got = cache.load(KIND, key)
    # fully loaded: still usable after the file is gone
    os.remove(cache.path_for(KIND, key))
    assert_same(got, want)
    got["maps"][0, 0, 0] = 42.0                          # writable, owned memory


def test_second_call_is_a_hit(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path)
    build = Builder()
    key = key_for()
    first = cache.get_or_build(KIND, key, build)
    second = cache.get_or_build(KIND, key, build)
    assert build.calls == 1
    assert_same(second, build.arrays)
    assert_same(first, build.arrays)
    calls = cache.stats["calls"]
    assert [c["hit"] for c in calls] == [False, True]
    assert all(c["kind"] == KIND and c["key"] == key and c["rebuilt"] is None for c in calls)
    size = os.path.getsize(cache.path_for(KIND, key))
    assert calls[0]["bytes"] == calls[1]["bytes"] == size > 0
    assert all(c["seconds"] >= 0 for c in calls)
    assert cache.stats["hits"] == 1 and cache.stats["misses"] == 1

    # a fresh cache object (a new session) hits the same file
    again = PrecomputeCache(tmp_path)
    assert_same(again.get_or_build(KIND, key, build), build.arrays)
    assert build.calls == 1


def test_different_keys_and_kinds_do_not_share_entries(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path)
    a = cache.get_or_build(KIND, key_for("a"), Builder({"x": np.zeros(3)}))
    b = cache.get_or_build(KIND, key_for("b"), Builder({"x": np.ones(3)}))
    t = cache.get_or_build("Tess/ellation!", key_for("a"), Builder({"x": np.full(3, 2.0)}))
    assert (a["x"], b["x"], t["x"]) == (pytest.approx(0), pytest.approx(1), pytest.approx(2))
    assert len(files(tmp_path)) == 3
    assert all(pc._ENTRY_NAME.match(n) for n in files(tmp_path))
    assert cache.load(KIND, key_for("b"))["x"][0] == 1.0


def test_invalid_input_is_rejected(tmp_path):
    cache = PrecomputeCache(tmp_path)
    with pytest.raises(ValueError):
        cache.load(KIND, "../../etc/passwd" + "0" * 32)
    with pytest.raises(TypeError, match="object"):
        cache.store(KIND, key_for(), {"bad": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(ValueError):
        cache.store(KIND, key_for(), {pc._KEY_MEMBER: np.zeros(1)})
    with pytest.raises(TypeError):
        cache.get_or_build(KIND, key_for(), lambda: [np.zeros(2)])
    assert files(tmp_path) == []


# -- corrupt and stale entries --------------------------------------------------------
def _good_entry(cache, key):
    cache.store(KIND, key, sample_arrays())
    return cache.path_for(KIND, key)


def _truncated(cache, key):
    path = _good_entry(cache, key)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def _flipped_byte(cache, key):
    """Same length, one byte of array data changed: only the zip CRC can notice."""
    path = _good_entry(cache, key)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF
    path.write_bytes(bytes(data))


def _random_bytes(cache, key):
    cache.directory.mkdir(parents=True, exist_ok=True)
    cache.path_for(KIND, key).write_bytes(np.random.default_rng(3).bytes(5000))


def _empty_file(cache, key):
    cache.directory.mkdir(parents=True, exist_ok=True)
    cache.path_for(KIND, key).write_bytes(b"")


def _wrong_key(cache, key):
    """An entry for another key with the same 32-digit file prefix (a collision)."""
    other = key[:32] + ("0" if key[32] != "0" else "1") + key[33:]
    os.replace(_good_entry(cache, other), cache.path_for(KIND, key))


def _wrong_kind(cache, key):
    """Kinds that sanitise to the same file name must not answer for each other."""
    cache.store("convolution-maps", key, sample_arrays())
    assert cache.path_for("convolution-maps", key) == cache.path_for(KIND, key)


def _old_version(cache, key, monkeypatch):
    monkeypatch.setattr(pc, "FORMAT_VERSION", pc.FORMAT_VERSION - 1)
    _good_entry(cache, key)
    monkeypatch.undo()


def _no_metadata(cache, key):
    cache.directory.mkdir(parents=True, exist_ok=True)
    np.savez(cache.path_for(KIND, key), **sample_arrays())


def _object_array(cache, key):
    """A pickled object array inside an otherwise valid entry (np.savez pickles it)."""
    path = _good_entry(cache, key)
    with np.load(path, allow_pickle=False) as npz:
        members = {name: npz[name] for name in npz.files}
    members["evil"] = np.array([{"code": "run me"}, None], dtype=object)
    with open(path, "wb") as f:
        np.savez(f, **members)


def _bare_npy(cache, key):
    cache.directory.mkdir(parents=True, exist_ok=True)
    with open(cache.path_for(KIND, key), "wb") as f:
        np.save(f, np.arange(10))


@pytest.mark.parametrize("damage", [_truncated, _flipped_byte, _random_bytes, _empty_file,
                                    _wrong_key, _wrong_kind, _old_version, _no_metadata,
                                    _object_array, _bare_npy])
def test_bad_entry_warns_and_is_rebuilt(tmp_path, damage, monkeypatch):
    cache = PrecomputeCache(tmp_path / "cache")
    key = key_for()
    if damage is _old_version:
        damage(cache, key, monkeypatch)
    else:
        damage(cache, key)
    path = cache.path_for(KIND, key)
    assert path.exists()
    build = Builder({"x": np.arange(4.0), "y": np.eye(2, dtype=np.float32)})
    with pytest.warns(PrecomputeCacheWarning, match=path.name):
        got = cache.get_or_build(KIND, key, build)
    assert build.calls == 1
    assert_same(got, build.arrays)
    record = cache.stats["calls"][-1]
    assert record["hit"] is False and isinstance(record["rebuilt"], str) and record["rebuilt"]
    # rewritten: the next call hits without any warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert_same(cache.get_or_build(KIND, key, build), build.arrays)
    assert build.calls == 1
    assert files(cache.directory) == [path.name]


def test_load_of_bad_entry_returns_none_and_deletes_it(tmp_path):
    cache = PrecomputeCache(tmp_path)
    key = key_for()
    _truncated(cache, key)
    with pytest.warns(PrecomputeCacheWarning, match="discarding"):
        assert cache.load(KIND, key) is None
    assert files(tmp_path) == []


def test_plain_miss_is_silent(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path / "not_yet")
    assert cache.load(KIND, key_for()) is None
    assert not (tmp_path / "not_yet").exists()        # loading never creates the directory


# -- atomic and concurrent writes -----------------------------------------------------
def test_store_leaves_no_temp_files(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path)
    for tag in "abc":
        cache.store(KIND, key_for(tag), sample_arrays())
        cache.store(KIND, key_for(tag), sample_arrays())       # overwrite in place
    assert files(tmp_path) == sorted(cache.path_for(KIND, key_for(t)).name for t in "abc")


def test_failed_write_keeps_old_entry_and_no_temp(tmp_path, monkeypatch):
    cache = PrecomputeCache(tmp_path)
    key = key_for()
    old = {"x": np.arange(3.0)}
    cache.store(KIND, key, old)

    def half_write(file, payload):
        file.write(b"PK\x03\x04 half an archive")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pc, "_write_npz", half_write)
    with pytest.warns(PrecomputeCacheWarning, match="No space left"):
        cache.store(KIND, key, {"x": np.arange(1000.0)})
    assert files(tmp_path) == [cache.path_for(KIND, key).name]
    monkeypatch.undo()
    assert_same(cache.load(KIND, key), old)

    def crash(file, payload):
        file.write(b"PK")
        raise KeyboardInterrupt

    monkeypatch.setattr(pc, "_write_npz", crash)
    with pytest.raises(KeyboardInterrupt):
        cache.store(KIND, key, {"x": np.arange(1000.0)})
    assert files(tmp_path) == [cache.path_for(KIND, key).name]


def test_concurrent_stores_of_one_key_leave_a_valid_entry(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path)
    key = key_for()
    arrays = {"big": np.random.default_rng(1).random((256, 512)), "n": np.arange(7)}
    n_threads = 8
    barrier = threading.Barrier(n_threads)
    errors = []

    def worker():
        try:
            barrier.wait()
            for _ in range(5):
                cache.store(KIND, key, arrays)
                got = cache.load(KIND, key)      # readers never see half a file
                assert got is not None
                assert_same(got, arrays)
        except BaseException as exc:            # reported in the main thread
            errors.append(exc)

    threads = [threading.Thread(target=worker) for _ in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    assert files(tmp_path) == [cache.path_for(KIND, key).name]
    assert_same(PrecomputeCache(tmp_path).load(KIND, key), arrays)


def test_concurrent_stores_from_processes(tmp_path, no_warnings):
    code = ("import sys, numpy as np; from tessera.core.precompute_cache import "
            "PrecomputeCache, content_key\n"
            "c = PrecomputeCache(sys.argv[1]); k = content_key('convolution_maps', tag='a')\n"
            "a = {'big': np.random.default_rng(1).random((256, 512))}\n"
            "for _ in range(10):\n"
            "    c.store('convolution_maps', k, a)\n"
            "    assert c.load('convolution_maps', k) is not None\n")
    procs = [subprocess.Popen([sys.executable, "-W", "error", "-c", code, str(tmp_path)])
             for _ in range(3)]
    assert [p.wait(timeout=60) for p in procs] == [0, 0, 0]
    cache = PrecomputeCache(tmp_path)
    assert files(tmp_path) == [cache.path_for(KIND, key_for()).name]
    got = cache.load(KIND, key_for())
    assert np.array_equal(got["big"], np.random.default_rng(1).random((256, 512)))


# -- unwritable directories -----------------------------------------------------------
def _check_unwritable(directory):
    cache = PrecomputeCache(directory)
    build = Builder()
    with pytest.warns(PrecomputeCacheWarning, match="without caching") as record:
        for _ in range(3):
            assert_same(cache.get_or_build(KIND, key_for(), build), build.arrays)
    assert len([w for w in record if issubclass(w.category, PrecomputeCacheWarning)]) == 1
    assert build.calls == 3
    assert [c["bytes"] for c in cache.stats["calls"]] == [0, 0, 0]


def test_read_only_directory_warns_once_and_still_builds(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        probe = ro / "probe"
        try:
            probe.write_bytes(b"")
        except OSError:
            pass
        else:
            probe.unlink()
            pytest.skip("chmod does not restrict this user (root?)")
        _check_unwritable(ro)
        assert files(ro) == []
    finally:
        ro.chmod(0o700)


def test_directory_under_a_file_warns_once_and_still_builds(tmp_path):
    """Unwritable even for root: the cache 'directory' would have to live inside a file."""
    blocker = tmp_path / "blocker"
    blocker.write_bytes(b"not a directory")
    _check_unwritable(blocker / "cache")
    assert blocker.read_bytes() == b"not a directory"


# -- clear, disabled, default directory ------------------------------------------------
def test_clear_removes_only_cache_entries(tmp_path, no_warnings):
    cache = PrecomputeCache(tmp_path)
    cache.store(KIND, key_for("a"), {"x": np.zeros(2)})
    cache.store("tessellation", key_for("b"), {"x": np.zeros(2)})
    unrelated = ["notes.txt", "scene.npz", "Maps-" + "0" * 32 + ".npz",
                 "maps-" + "0" * 31 + ".npz", "maps-" + "0" * 32 + ".npz.bak"]
    for name in unrelated:
        (tmp_path / name).write_bytes(b"keep me")
    (tmp_path / ("dir-" + "0" * 32 + ".npz")).mkdir()
    fresh_temp = tmp_path / (".maps-" + "1" * 32 + ".abc.tmp")
    fresh_temp.write_bytes(b"a store in progress")
    orphan = tmp_path / (".maps-" + "2" * 32 + ".xyz.tmp")
    orphan.write_bytes(b"left by a crash")
    os.utime(orphan, (1e9, 1e9))

    assert cache.clear() == 3
    left = set(files(tmp_path))
    assert left == set(unrelated) | {"dir-" + "0" * 32 + ".npz", fresh_temp.name}
    assert cache.load(KIND, key_for("a")) is None
    assert cache.clear() == 0
    assert PrecomputeCache(tmp_path / "missing").clear() == 0


def test_disabled_cache_never_touches_the_directory(tmp_path, no_warnings):
    existing = tmp_path / "existing"
    PrecomputeCache(existing).store(KIND, key_for(), {"x": np.zeros(2)})
    before = {n: os.stat(existing / n).st_mtime_ns for n in files(existing)}
    missing = tmp_path / "missing"
    for directory in (existing, missing):
        cache = PrecomputeCache(directory, enabled=False)
        build = Builder({"x": np.ones(2)})
        for _ in range(2):
            got = cache.get_or_build(KIND, key_for(), build)
            assert np.array_equal(got["x"], np.ones(2))       # built, not read
        assert build.calls == 2
        assert [c["hit"] for c in cache.stats["calls"]] == [False, False]
        assert cache.load(KIND, key_for()) is None
        cache.store(KIND, key_for("new"), {"x": np.ones(2)})
        assert cache.clear() == 0
    assert not missing.exists()
    assert {n: os.stat(existing / n).st_mtime_ns for n in files(existing)} == before


def test_default_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("TESSERA_CACHE_DIR", str(tmp_path / "own"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "own"
    assert PrecomputeCache().directory == tmp_path / "own"
    monkeypatch.delenv("TESSERA_CACHE_DIR")
    assert default_cache_dir() == tmp_path / "xdg" / "tessera"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "tessera"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "tessera"


def test_the_folder_is_kept_under_its_limit_least_recently_used_first(tmp_path):
    import os
    import time
    from tessera.core.precompute_cache import PrecomputeCache, content_key
    arrays = {"a": np.zeros(25_000, np.float64)}               # about 200 kB an entry
    keys = [content_key("probe", i=i) for i in range(5)]
    cache = PrecomputeCache(tmp_path, limit_bytes=700_000)
    for i, key in enumerate(keys[:3]):
        cache.store("probe", key, arrays)
        os.utime(cache.path_for("probe", key), ns=(i * 10**9, i * 10**9))   # older first
    assert cache.load("probe", keys[0]) is not None        # a hit: now the most recent
    time.sleep(0.01)
    cache.store("probe", keys[3], arrays)                   # 4 x 200 kB > 700 kB: one goes
    present = [cache.path_for("probe", k).exists() for k in keys[:4]]
    assert present == [True, False, True, True], present    # keys[1] was the least recent
    total = sum(p.stat().st_size for p in tmp_path.glob("*.npz"))
    assert total <= 700_000
    unbounded = PrecomputeCache(tmp_path, limit_bytes=None)
    unbounded.store("probe", keys[4], arrays)
    assert len(list(tmp_path.glob("*.npz"))) == 4


def test_an_application_folder_is_the_default_unless_the_environment_names_one(tmp_path, monkeypatch):
    from tessera.core import precompute_cache as pc
    monkeypatch.delenv("TESSERA_CACHE_DIR", raising=False)
    try:
        pc.set_application_cache_dir(tmp_path / "ext")
        assert pc.default_cache_dir() == tmp_path / "ext"
        monkeypatch.setenv("TESSERA_CACHE_DIR", str(tmp_path / "env"))
        assert pc.default_cache_dir() == tmp_path / "env"
    finally:
        pc.set_application_cache_dir(None)
