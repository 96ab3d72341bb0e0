"""The Blender extension package: tools/build_extension.py builds a zip that Blender's own
tool validates, that holds the package and its bundled wheels and nothing of development,
and that installs, registers and unregisters cleanly in a fresh bpy with a private user
resource folder (never the user's own)."""
import importlib.util
import json
import os
import subprocess
import sys
import textwrap
import tomllib
import zipfile
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
BUILD_SCRIPT = REPO / "tools" / "build_extension.py"
MODULE = "bl_ext.user_default.tessera"   # the module Blender gives the installed extension
MARK = "TESSERA_PROBE_JSON:"             # the stdout line of a probe's results
# what the zip holds besides the wheels: these files and every module of these packages
SHIPPED_FILES = ("__init__.py", "blender_manifest.toml", "README.md", "LICENSE")
SHIPPED_PACKAGES = ("addon", "core", "operators")


def _load(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def build_tool():
    return _load("tessera_build_extension", BUILD_SCRIPT)


@pytest.fixture(scope="module")
def blender_ext(build_tool):
    """Blender's blender_ext.py, as a module (its functions tell how Blender reads wheels)."""
    path, _ = build_tool.blender_tools()
    return _load("blender_ext_for_tests", path)


@pytest.fixture(scope="module")
def manifest():
    with open(REPO / "blender_manifest.toml", "rb") as fh:
        return tomllib.load(fh)


def _wheel_members(manifest):
    return [w.removeprefix("./") for w in manifest["wheels"]]


def _run_build(output_dir, *extra):
    result = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--output-dir", str(output_dir), *extra],
                            capture_output=True, text=True, timeout=900)
    if result.returncode != 0:
        pytest.fail(f"build_extension.py failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")
    return result


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory, manifest):
    """The package, built once for the module (the first build downloads the wheels)."""
    out = tmp_path_factory.mktemp("extension-dist")
    _run_build(out, "--all-platforms")
    path = out / f"{manifest['id']}-{manifest['version']}.zip"
    assert path.is_file(), sorted(p.name for p in out.iterdir())
    return path


def _probe(script, *args, env=None, cwd):
    """Runs `script` in a fresh Python and returns the JSON it printed on its MARK line."""
    path = Path(cwd) / "probe.py"
    path.write_text(textwrap.dedent(script))
    result = subprocess.run([sys.executable, str(path), *args], capture_output=True, text=True,
                            env=env, cwd=cwd, timeout=300)
    lines = [line for line in result.stdout.splitlines() if line.startswith(MARK)]
    if result.returncode != 0 or not lines:
        pytest.fail(f"probe failed ({result.returncode}):\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}")
    data = json.loads(lines[-1][len(MARK):])
    assert "error" not in data, data["error"]
    return data


# A fresh interpreter that imports embreex, numba and scipy with the extension's site-packages
# first on sys.path, and uses them: a ray query, a compiled loop, a k-d tree / sparse product.
WHEEL_PROBE = r'''
import json, os, sys
MARK = "TESSERA_PROBE_JSON:"
site = sys.argv[1]
sys.path.insert(0, site)
import numpy as np
import embreex, numba, scipy
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
import scipy.sparse
from scipy.spatial import cKDTree

verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
scene = rtcore_scene.EmbreeScene()
mesh = TriangleMesh(scene, verts, np.array([[0, 1, 2]], np.int32))
origins = np.array([[0.25, 0.25, 1.0], [2.0, 2.0, 1.0]], np.float32)
dirs = np.array([[0, 0, -1], [0, 0, -1]], np.float32)
hit = scene.run(origins, dirs, output=1)
dist, nearest = cKDTree(verts.astype(np.float64)).query([0.9, 0.1, 0.0])
row_sums = scipy.sparse.csr_matrix(np.eye(3) * 2.0) @ np.ones(3)
compiled_sum = numba.njit(lambda a: a.sum() * 2)(np.arange(4.0))
native = []
if os.path.exists("/proc/self/maps"):
    with open("/proc/self/maps") as fh:
        native = sorted({line.split()[-1] for line in fh if "libembree" in line})
print("\n" + MARK + json.dumps({
    "embreex_file": embreex.__file__, "scipy_file": scipy.__file__,
    "scipy_version": scipy.__version__,
    "numba_file": numba.__file__, "numba_version": numba.__version__,
    "compiled_sum": float(compiled_sum),
    "prim": hit["primID"].tolist(), "tfar": float(hit["tfar"][0]),
    "nearest": int(nearest), "row_sums": row_sums.tolist(), "native_embree": native,
}), flush=True)
'''

# A fresh bpy: installs the zip into the user_default repository of BLENDER_USER_RESOURCES,
# enabled; records what got registered; runs WHEEL_PROBE on the extension's site-packages;
# disables the extension and records what is left.
INSTALL_PROBE = r'''
import json, os, subprocess, sys, traceback
MARK = "TESSERA_PROBE_JSON:"
MODULE = "bl_ext.user_default.tessera"
zip_path, wheel_probe, sample_blend = sys.argv[1], sys.argv[2], sys.argv[3]


class NoRepositoryTessera:
    """The repository is installed (editable) as `tessera` in this venv; Blender has no
    such module, so importing it here would hide an absolute import in the extension."""
    @staticmethod
    def find_spec(name, path=None, target=None):
        if name == "tessera" or name.startswith("tessera."):
            raise ImportError(f"{name}: only the installed extension may be imported")
        return None


sys.meta_path.insert(0, NoRepositoryTessera)
import bpy


def subclasses(cls, seen=None):
    seen = set() if seen is None else seen
    for sub in cls.__subclasses__():
        if sub not in seen:
            seen.add(sub)
            yield sub
            yield from subclasses(sub, seen)


def engine_settable():
    render = bpy.context.scene.render
    before = render.engine
    try:
        render.engine = "TESSERA"
    except TypeError:
        return False
    ok = render.engine == "TESSERA"
    render.engine = before
    return ok


def state():
    """What the extension has put into Blender: only registered classes count (Python keeps
    the class objects of an unregistered extension alive in sys.modules)."""
    registered = [c for c in subclasses(bpy.types.bpy_struct) if getattr(c, "is_registered", False)]
    registered += [t for t in (getattr(bpy.types, n) for n in dir(bpy.types)) if isinstance(t, type)]
    engines = {getattr(c, "bl_idname", None) for c in registered if issubclass(c, bpy.types.RenderEngine)}
    compat = sorted({getattr(c, "bl_idname", c.__name__) for c in registered
                     if "TESSERA" in (getattr(c, "COMPAT_ENGINES", None) or ())})
    own = sorted({c.__name__ for c in registered if c.__module__.startswith(MODULE)})
    return {
        "enabled": MODULE in bpy.context.preferences.addons,
        "engine_registered": "TESSERA" in engines,
        "engine_settable": engine_settable(),
        "scene_has_tessera": hasattr(bpy.types.Scene, "tessera"),
        "compat_panels": compat,
        "own_classes_registered": own,
    }


out = {}
try:
    out["user_extensions"] = bpy.utils.user_resource("EXTENSIONS")
    out["install"] = sorted(bpy.ops.extensions.package_install_files(
        filepath=zip_path, repo="user_default", enable_on_install=True))
    out["enabled_state"] = state()
    ext = sys.modules.get(MODULE)
    out["extension_file"] = getattr(ext, "__file__", None)
    out["loaded_outside_extension"] = sorted(
        n for n, m in sys.modules.items()
        if (n == MODULE or n.startswith(MODULE + ".")) and getattr(m, "__file__", None)
        and not os.path.abspath(m.__file__).startswith(os.path.dirname(os.path.abspath(ext.__file__))))
    bpy.context.scene.render.engine = "TESSERA"
    out["engine_set"] = bpy.context.scene.render.engine
    out["scene_tessera_type"] = type(bpy.context.scene.tessera).__name__

    # a farm frame, as `blender -b farm.blend -E TESSERA -o //out_#### -f 1` renders it
    import shutil
    work = os.path.dirname(os.path.abspath(wheel_probe))
    blend = os.path.join(work, "farm.blend")
    shutil.copy(sample_blend, blend)
    bpy.ops.wm.open_mainfile(filepath=blend)
    scene = bpy.context.scene
    scene.render.engine = "TESSERA"                          # -E TESSERA
    scene.render.resolution_x, scene.render.resolution_y = 40, 30
    scene.render.resolution_percentage = 100
    scene.tessera.samples, scene.tessera.seed, scene.tessera.regions = 3, 11, 64
    scene.tessera.strategy = "regions"      # maps to cache (auto takes mis here, without)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    bpy.ops.wm.save_mainfile()
    scene.render.filepath = "//out_####"                      # -o //out_####
    scene.frame_start = scene.frame_end = 1                   # -f 1 renders the range 1..1
    bpy.ops.render.render(animation=True)
    out["farm_blend"] = blend
    out["farm_frame"] = os.path.join(work, "out_0001.exr")
    bpy.context.scene.render.engine = "CYCLES"

    site = bpy.utils.user_resource(
        "EXTENSIONS", path=".local/lib/python{}.{}/site-packages".format(*sys.version_info[:2]))
    out["site_packages"] = site
    out["site_before"] = sorted(os.listdir(site)) if os.path.isdir(site) else None
    probe = subprocess.run([sys.executable, wheel_probe, site], capture_output=True, text=True, timeout=120)
    lines = [l for l in probe.stdout.splitlines() if l.startswith(MARK)]
    out["wheel_probe"] = (json.loads(lines[-1][len(MARK):]) if probe.returncode == 0 and lines
                          else {"failed": probe.returncode, "stderr": probe.stderr[-3000:]})

    out["disable"] = sorted(bpy.ops.preferences.addon_disable(module=MODULE))
    out["disabled_state"] = state()
    out["site_after"] = sorted(os.listdir(site)) if os.path.isdir(site) else None
except Exception:
    out["error"] = traceback.format_exc()
print("\n" + MARK + json.dumps(out), flush=True)
'''


@pytest.fixture(scope="module")
def install_run(built_zip, tmp_path_factory):
    user = tmp_path_factory.mktemp("blender-user")
    work = tmp_path_factory.mktemp("probe")
    (work / "wheel_probe.py").write_text(textwrap.dedent(WHEEL_PROBE))
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(user))
    env.pop("TESSERA_CACHE_DIR", None)      # the installed extension picks its own folder
    data = _probe(INSTALL_PROBE, str(built_zip), str(work / "wheel_probe.py"),
                  str(REPO / "sample_blends" / "glossy.blend"), env=env, cwd=work)
    data["user"] = str(user)
    return data


# ---- the manifest -----------------------------------------------------------------------

def test_manifest_bundles_its_wheels_for_each_platform(manifest, build_tool, blender_ext):
    assert set(manifest["permissions"]) == {"files"}
    wheels = [Path(w).name for w in manifest["wheels"]]
    assert all(w in build_tool.PINNED_SHA256 for w in wheels)   # every one sha256-pinned
    for platform in manifest["platforms"]:
        names = sorted(w.split("-")[0] for w in wheels
                       if blender_ext.blender_platform_compatible_with_wheel_platform_from_filepath(platform, w))
        assert names == ["embreex", "llvmlite", "numba", "scipy"], platform
    assert blender_ext.python_versions_from_wheels(wheels) == {(3, 11)}
    assert not any(w.lower().startswith(("numpy", "openimageio")) for w in wheels)  # Blender's own


# ---- the zip ----------------------------------------------------------------------------

def test_versions_license_and_blender_range_agree(manifest):
    with open(REPO / "pyproject.toml", "rb") as fh:
        project = tomllib.load(fh)["project"]
    from tessera.core import __version__
    assert manifest["version"] == project["version"] == __version__
    # the manifest's licence is the LICENSE file's
    assert manifest["license"] == ["SPDX:GPL-3.0-or-later"]
    text = (REPO / "LICENSE").read_text()
    assert "GNU GENERAL PUBLIC LICENSE" in text and "Version 3, 29 June 2007" in text
    # every wheel is for CPython 3.11, the Python of Blender 4.2 to 5.0: the range must
    # end before a Blender with another Python
    assert {w.split("-")[2] for w in _wheel_members(manifest)} == {"cp311"}
    assert manifest["blender_version_min"] == "4.2.0"
    assert manifest["blender_version_max"] == "5.1.0"


def test_cli_version():
    out = subprocess.run([sys.executable, "-m", "tessera.addon.cli", "--version"],
                         capture_output=True, text=True, timeout=120)
    from tessera.core import __version__
    assert out.returncode == 0 and out.stdout.startswith(f"tessera {__version__} "), out


def test_zip_passes_blender_validate(built_zip, build_tool):
    tool, tags = build_tool.blender_tools()
    result = subprocess.run([sys.executable, str(tool), "validate", f"--valid-tags={tags}", str(built_zip)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_zip_holds_exactly_the_extension_modules_and_the_listed_wheels(built_zip, manifest):
    with zipfile.ZipFile(built_zip) as zf:
        names = {n for n in zf.namelist() if not n.endswith("/")}
    modules = {p.relative_to(REPO).as_posix() for folder in SHIPPED_PACKAGES
               for p in (REPO / folder).glob("*.py")}
    for required in ("core/__init__.py", "core/tracing.py", "addon/engine.py",
                     "operators/__init__.py", "operators/show_tessellation.py"):
        assert required in modules, required       # the globs above found the package
    wheels = _wheel_members(manifest)
    assert {n for n in names if n.startswith("wheels/")} == set(wheels)
    assert names == set(SHIPPED_FILES) | modules | set(wheels)
    with zipfile.ZipFile(built_zip) as zf:   # stored as they are: Blender installs them
        for w in wheels:
            assert zf.getinfo(w).file_size == (REPO / w).stat().st_size


def test_zip_leaves_out_development_files(built_zip):
    with zipfile.ZipFile(built_zip) as zf:
        names = zf.namelist()
        sources = {n: zf.read(n).decode() for n in names if n.endswith(".py")}
    top_banned = ("tests/", "benchmarks/", "tools/", "sample_blends/", ".venv/", "dist/",
                  "build/", ".git/", ".ci/")
    assert not {"setup.sh", "pyproject.toml"} & set(names)
    # the Cycles harness (tests/support/cycles_reference.py) is no part of the extension
    assert not [n for n in names if "cycles_reference" in n or n.endswith("/reference.py")]
    assert not [n for n, text in sources.items() if "def render_cycles" in text]
    for name in names:
        parts = name.split("/")
        assert not name.startswith(top_banned), name
        assert "__pycache__" not in parts and not name.endswith(".pyc"), name
        assert not any(p.startswith(".") for p in parts), name   # .gitignore, .pytest_cache, downloads
        assert not any(p.endswith(".egg-info") for p in parts), name
        assert not name.endswith((".blend1", ".zip")), name


def test_the_default_build_is_one_zip_per_platform(tmp_path, manifest, blender_ext):
    _run_build(tmp_path)
    stem = f"{manifest['id']}-{manifest['version']}"
    assert sorted(p.name for p in tmp_path.glob("*.zip")) == sorted(
        f"{stem}-{p.replace('-', '_')}.zip" for p in manifest["platforms"])
    for platform in manifest["platforms"]:
        path = tmp_path / f"{stem}-{platform.replace('-', '_')}.zip"
        with zipfile.ZipFile(path) as zf:
            wheels = [n for n in zf.namelist() if n.startswith("wheels/")]
            generated = tomllib.loads(zf.read("blender_manifest.toml").decode())["build"]["generated"]
        assert sorted(Path(w).name.split("-")[0] for w in wheels) == [
            "embreex", "llvmlite", "numba", "scipy"], platform
        assert all(blender_ext.blender_platform_compatible_with_wheel_platform_from_filepath(platform, w)
                   for w in wheels)
        assert generated["platforms"] == [platform]


# ---- the build script's failures --------------------------------------------------------

def test_a_wheel_not_matching_its_pinned_hash_is_never_used(build_tool, tmp_path, monkeypatch):
    monkeypatch.setattr(build_tool, "REPO", tmp_path)
    name = "embreex-4.4.0.post1-cp311-cp311-win_amd64.whl"
    (tmp_path / "wheels").mkdir()
    (tmp_path / "wheels" / name).write_bytes(b"not the published wheel")
    with pytest.raises(build_tool.BuildError, match="differs from the pinned"):
        build_tool.ensure_wheels({"wheels": [f"./wheels/{name}"]}, download=False)
    (tmp_path / "wheels" / "other.whl").write_bytes(b"")
    with pytest.raises(build_tool.BuildError, match="missing"):
        build_tool.ensure_wheels({"wheels": ["./wheels/" + name.replace("win_amd64", "macosx_13_0_arm64")]},
                                 download=False)


def test_an_unpinned_wheel_is_an_error(build_tool, tmp_path, monkeypatch):
    monkeypatch.setattr(build_tool, "REPO", tmp_path)
    with pytest.raises(build_tool.BuildError, match="PINNED_SHA256"):
        build_tool.ensure_wheels({"wheels": ["./wheels/numpy-2.0.0-cp311-cp311-win_amd64.whl"]})


def test_build_script_fails_with_a_clear_error(tmp_path):
    result = subprocess.run([sys.executable, str(BUILD_SCRIPT), "--no-download", "--output-dir",
                             str(tmp_path), "--blender-ext", str(tmp_path / "missing.py")],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    assert "build_extension.py: error:" in result.stderr
    assert not list(tmp_path.glob("*.zip"))


# ---- installing into Blender ------------------------------------------------------------

def test_install_registers_the_engine_and_its_settings(install_run):
    run = install_run
    assert Path(run["user_extensions"]).is_relative_to(run["user"])   # never the user's own folder
    assert run["install"] == ["FINISHED"]
    enabled = run["enabled_state"]
    assert enabled["enabled"] and enabled["engine_registered"] and enabled["engine_settable"]
    assert enabled["scene_has_tessera"]
    assert enabled["compat_panels"], "no panel lists TESSERA in its COMPAT_ENGINES"
    assert enabled["own_classes_registered"]
    assert run["engine_set"] == "TESSERA"
    assert run["scene_tessera_type"] != "NoneType"
    assert Path(run["extension_file"]).is_relative_to(Path(run["user_extensions"]) / "user_default" / "tessera")
    assert run["loaded_outside_extension"] == []


def test_bundled_wheels_install_into_the_extension_site_packages(install_run):
    site = Path(install_run["site_packages"])
    assert site.is_relative_to(install_run["user"])
    for package in ("embreex", "numba", "llvmlite", "scipy", "embreex-4.4.0.post1.dist-info",
                    "numba-0.61.2.dist-info", "llvmlite-0.44.0.dist-info", "scipy-1.15.3.dist-info"):
        assert package in install_run["site_before"], install_run["site_before"]
    probe = install_run["wheel_probe"]
    assert "failed" not in probe, probe
    assert Path(probe["embreex_file"]).is_relative_to(site)
    assert Path(probe["scipy_file"]).is_relative_to(site)
    assert probe["scipy_version"] == "1.15.3"
    assert Path(probe["numba_file"]).is_relative_to(site)
    assert probe["numba_version"] == "0.61.2" and probe["compiled_sum"] == 12.0
    if Path("/proc/self/maps").exists():     # Linux: the Embree library loaded is the bundled one
        assert probe["native_embree"] and all(Path(lib).is_relative_to(site) for lib in probe["native_embree"])
    assert probe["prim"] == [0, -1]          # the ray through the triangle hits it, the other misses
    assert probe["tfar"] == pytest.approx(1.0)
    assert probe["nearest"] == 1
    assert probe["row_sums"] == [2.0, 2.0, 2.0]


def test_disabling_leaves_nothing_behind(install_run):
    assert install_run["disable"] == ["FINISHED"]
    assert install_run["disabled_state"] == {
        "enabled": False, "engine_registered": False, "engine_settable": False,
        "scene_has_tessera": False, "compat_panels": [], "own_classes_registered": []}
    assert install_run["site_after"] in (None, [])   # Blender removes the wheels it installed


def test_the_installed_extension_caches_in_its_user_folder(install_run):
    # Blender's extension user folder (removed with the extension), not ~/.cache
    entries = list(Path(install_run["user"]).glob("extensions/.user/*/tessera/precompute_cache/*.npz"))
    assert entries, sorted(str(p) for p in Path(install_run["user"]).rglob("*precompute*"))


def test_installed_engine_renders_a_farm_frame_equal_to_the_cli(install_run, tmp_path):
    frame = Path(install_run["farm_frame"])
    assert frame.is_file(), "the engine wrote no out_0001.exr"
    out = tmp_path / "cli.exr"
    # the tessera command reads the settings the artist saved in the .blend
    result = subprocess.run([sys.executable, "-m", "tessera.addon.cli", "render",
                             install_run["farm_blend"], "-o", str(out), "--quiet"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    from tessera.core.image_io import read_image
    engine_image, cli_image = read_image(str(frame)), read_image(str(out))
    assert engine_image.shape == (30, 40, 4) and engine_image[..., :3].mean() > 0.05
    # equal to rounding, not bit for bit: the installed extension's first render shades
    # with NumPy (its kernels compile after it), the command line with the compiled
    # kernels, whose convolution maps match NumPy's to float32 rounding (tests/test_compiled.py)
    np.testing.assert_allclose(engine_image, cli_image, rtol=1e-3, atol=1e-4)
