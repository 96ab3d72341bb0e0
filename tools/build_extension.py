"""Builds Tessera's Blender extension packages: one zip per platform, dist/tessera-<version>-<platform>.zip.

    python tools/build_extension.py [--all-platforms] [--output-dir DIR]

1. Every wheel that blender_manifest.toml lists (embreex, numba, llvmlite and scipy, one
   of each for every platform) is downloaded into wheels/ when it is not there yet, with
   `pip download --no-deps --only-binary=:all:` for that wheel's own platform tag and
   CPython 3.11, and its sha256 is checked against the hash pinned below: the same
   manifest always gives the same package.
2. Blender's own extension tool (blender_ext.py, shipped in the bpy module's
   scripts/addons_core/bl_pkg/cli/) builds the package, with the tags list Blender's
   `blender --command extension build` checks against, and then validates every zip built.

By default one zip per platform of the manifest (tessera-<version>-linux_x64.zip, ...),
each holding that platform's wheels only; --all-platforms makes one zip for all of them
(tessera-<version>.zip, about four times the size).
Exit status 0 on success, 1 on any failure (with the reason on stderr).
"""
import argparse
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
MANIFEST = REPO / "blender_manifest.toml"

# sha256 of every wheel the manifest may list, as published on PyPI. A wheel the manifest
# lists but this table lacks is an error: add its hash here when changing a version.
PINNED_SHA256 = {
    "embreex-4.4.0.post1-cp311-cp311-manylinux_2_27_x86_64.manylinux_2_28_x86_64.whl":
        "2cd0f7d5c6342e6247e31f700761689cae7829454d8c6de0c41e62124a023e1f",
    "embreex-4.4.0.post1-cp311-cp311-win_amd64.whl":
        "3df27becf6a12b59f5a469bc5271622e26387d52a15880edd29aa564246e7176",
    "embreex-4.4.0.post1-cp311-cp311-macosx_13_0_x86_64.whl":
        "85d9b232805e95be845ee5d77ddea4e6b21c992b7e60fa7bdf4f578b84797a15",
    "embreex-4.4.0.post1-cp311-cp311-macosx_13_0_arm64.whl":
        "3ed370224566681071f245bbc5104feebee1354097679ab69cb3a70c94633cb3",
    "numba-0.61.2-cp311-cp311-manylinux2014_x86_64.manylinux_2_17_x86_64.whl":
        "3945615cd73c2c7eba2a85ccc9c1730c21cd3958bfcf5a44302abae0fb07bb60",
    "numba-0.61.2-cp311-cp311-win_amd64.whl":
        "76bcec9f46259cedf888041b9886e257ae101c6268261b19fda8cfbc52bec9d1",
    "numba-0.61.2-cp311-cp311-macosx_10_14_x86_64.whl":
        "efd3db391df53aaa5cfbee189b6c910a5b471488749fd6606c3f33fc984c2ae2",
    "numba-0.61.2-cp311-cp311-macosx_11_0_arm64.whl":
        "49c980e4171948ffebf6b9a2520ea81feed113c1f4890747ba7f59e74be84b1b",
    "llvmlite-0.44.0-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl":
        "c5d22c3bfc842668168a786af4205ec8e3ad29fb1bc03fd11fd48460d0df64c1",
    "llvmlite-0.44.0-cp311-cp311-win_amd64.whl":
        "d8489634d43c20cd0ad71330dde1d5bc7b9966937a263ff1ec1cebb90dc50955",
    "llvmlite-0.44.0-cp311-cp311-macosx_10_14_x86_64.whl":
        "eed7d5f29136bda63b6d7804c279e2b72e08c952b7c5df61f45db408e0ee52f3",
    "llvmlite-0.44.0-cp311-cp311-macosx_11_0_arm64.whl":
        "ace564d9fa44bb91eb6e6d8e7754977783c68e90a471ea7ce913bff30bd62427",
    "scipy-1.15.3-cp311-cp311-manylinux_2_17_x86_64.manylinux2014_x86_64.whl":
        "39cb9c62e471b1bb3750066ecc3a3f3052b37751c7c3dfd0fd7e48900ed52982",
    "scipy-1.15.3-cp311-cp311-win_amd64.whl":
        "ae48a786a28412d744c62fd7816a4118ef97e5be0bee968ce8f0a2fba7acf3bb",
    "scipy-1.15.3-cp311-cp311-macosx_10_13_x86_64.whl":
        "993439ce220d25e3696d1b23b233dd010169b62f6456488567e830654ee37a6b",
    "scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl":
        "34716e281f181a02341ddeaad584205bd2fd3c242063bd3423d61ac259ca7eba",
}

# name-version(-build)?-python-abi-platform.whl
_WHEEL_NAME = re.compile(
    r"^(?P<name>[^-]+)-(?P<version>[^-]+)(-\d[^-]*)?-(?P<python>[^-]+)-(?P<abi>[^-]+)-(?P<platform>[^-]+)\.whl$")


class BuildError(Exception):
    pass


def log(message):
    print(message, flush=True)


def read_manifest(path=MANIFEST):
    try:
        with open(path, "rb") as fh:
            manifest = tomllib.load(fh)
    except FileNotFoundError:
        raise BuildError(f"no manifest at {path}") from None
    except tomllib.TOMLDecodeError as ex:
        raise BuildError(f"{path.name} is not valid TOML: {ex}") from None
    for key in ("id", "version"):
        if not isinstance(manifest.get(key), str):
            raise BuildError(f"{path.name} has no {key!r}")
    return manifest


def sha256_of(path):
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def wheel_target(relative):
    """The absolute path of a wheel listed in the manifest (`./wheels/NAME.whl`), which
    must lie inside the repository."""
    path = (REPO / relative).resolve()
    if REPO not in path.parents:
        raise BuildError(f"wheel path {relative!r} points outside the repository")
    return path


def pip_download(filename, dest_dir):
    """Downloads the one wheel named `filename` from the package index into dest_dir
    with pip, for its own platform tag(s), and returns its path."""
    match = _WHEEL_NAME.match(filename)
    if match is None:
        raise BuildError(f"{filename!r} is not a wheel file name (name-version-python-abi-platform.whl)")
    cpython = re.fullmatch(r"cp(\d)(\d+)", match["python"])
    if cpython is None:
        raise BuildError(f"{filename}: only CPython wheels (cpXY) are supported")
    command = [
        sys.executable, "-m", "pip", "download", "--no-deps", "--only-binary=:all:",
        "--no-input", "--disable-pip-version-check", "--progress-bar", "off",
        "--python-version", f"{cpython[1]}.{cpython[2]}", "--implementation", "cp",
        "--abi", match["abi"],
    ]
    for platform_tag in match["platform"].split("."):
        command += ["--platform", platform_tag]
    command += [f"{match['name']}=={match['version']}", "--dest", str(dest_dir)]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        tail = "\n".join((result.stdout + result.stderr).strip().splitlines()[-15:])
        raise BuildError(f"pip could not download {filename}:\n{tail}")
    got = dest_dir / filename
    if not got.is_file():
        found = ", ".join(sorted(p.name for p in dest_dir.iterdir())) or "nothing"
        raise BuildError(f"pip download of {filename} gave {found} instead")
    return got


def ensure_wheels(manifest, download=True):
    """Makes every wheel the manifest lists present under wheels/ with its pinned sha256.
    Returns the wheels' paths."""
    paths = []
    for relative in manifest.get("wheels", []):
        target = wheel_target(relative)
        filename = target.name
        pinned = PINNED_SHA256.get(filename)
        if pinned is None:
            raise BuildError(
                f"the manifest lists {filename} but tools/build_extension.py pins no sha256 "
                "for it: add it to PINNED_SHA256 (from the package index's published hash)")
        shown = target.relative_to(REPO)
        if target.is_file():
            digest = sha256_of(target)
            if digest == pinned:
                paths.append(target)
                continue
            if not download:
                raise BuildError(f"{shown}: sha256 {digest} differs from the pinned {pinned} "
                                 "(and --no-download was given)")
            log(f"{shown}: sha256 differs from the pinned one, downloading it again")
            target.unlink()
        elif not download:
            raise BuildError(f"{shown} is missing (and --no-download was given)")
        target.parent.mkdir(parents=True, exist_ok=True)
        log(f"downloading {filename}")
        # a private folder beside the target: a parallel build never sees a partial file
        with tempfile.TemporaryDirectory(prefix=".download-", dir=target.parent) as tmp:
            got = pip_download(filename, Path(tmp))
            digest = sha256_of(got)
            if digest != pinned:
                raise BuildError(f"{filename}: sha256 {digest} does not match the pinned {pinned}")
            os.replace(got, target)
        paths.append(target)
    return paths


def find_bpy_scripts():
    """The `scripts` folder inside the installed bpy module (bpy/<version>/scripts), found
    without importing bpy."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError(
            f"the bpy module is not installed for {sys.executable}: "
            "run setup.sh, or pass --blender-ext with the path of blender_ext.py")
    candidates = []
    for location in spec.submodule_search_locations:
        for scripts in Path(location).glob("*/scripts"):
            if (scripts / "addons_core/bl_pkg/cli/blender_ext.py").is_file():
                version = tuple(int(p) for p in re.findall(r"\d+", scripts.parent.name))
                candidates.append((version, scripts))
    if not candidates:
        raise BuildError("the installed bpy module has no scripts/addons_core/bl_pkg/cli/blender_ext.py")
    return max(candidates)[1]


def blender_tools(blender_ext=None):
    """(blender_ext.py, the tags file Blender's own `extension build` validates against,
    or None when it cannot be found)."""
    if blender_ext is not None:
        blender_ext = Path(blender_ext).resolve()
        if not blender_ext.is_file():
            raise BuildError(f"no file {blender_ext}")
        scripts = blender_ext.parents[3] if len(blender_ext.parents) > 3 else None
    else:
        scripts = find_bpy_scripts()
        blender_ext = scripts / "addons_core/bl_pkg/cli/blender_ext.py"
    tags = scripts / "modules/_bpy_internal/extensions/tags.py" if scripts else None
    return blender_ext, (tags if tags is not None and tags.is_file() else None)


def run_blender_ext(blender_ext, args):
    result = subprocess.run([sys.executable, str(blender_ext), *args], capture_output=True, text=True)
    output = (result.stdout + result.stderr).strip()
    return result.returncode, output


def expected_zips(manifest, output_dir, split_platforms):
    stem = f"{manifest['id']}-{manifest['version']}"
    if not split_platforms:
        return [output_dir / f"{stem}.zip"]
    return [output_dir / f"{stem}-{p.replace('-', '_')}.zip" for p in manifest["platforms"]]


def check_output_dir(output_dir):
    """An output folder inside the repository must be one the manifest excludes, or the
    next build would pack the previous package into itself."""
    if output_dir == REPO or REPO in output_dir.parents:
        top = output_dir.relative_to(REPO).parts[:1]
        if top not in (("dist",), ("build",), ("out",)):
            raise BuildError(
                f"output folder {output_dir} lies in the source tree outside dist/, build/ "
                "and out/: its zips would go into the next package")


def build(output_dir, split_platforms=False, download=True, blender_ext=None, verbose=False):
    """Builds (and validates) the package(s); returns the zips' paths."""
    manifest = read_manifest()
    if split_platforms and not manifest.get("platforms"):
        raise BuildError("--split-platforms needs a 'platforms' list in the manifest")
    output_dir = Path(output_dir).resolve()
    check_output_dir(output_dir)
    blender_ext, tags = blender_tools(blender_ext)   # before any download: fail early
    ensure_wheels(manifest, download=download)

    output_dir.mkdir(parents=True, exist_ok=True)
    zips = expected_zips(manifest, output_dir, split_platforms)
    for stale in zips:
        stale.unlink(missing_ok=True)
    args = ["build", "--source-dir", str(REPO), "--output-dir", str(output_dir)]
    if tags is not None:
        args.append(f"--valid-tags={tags}")
    if split_platforms:
        args.append("--split-platforms")
    if verbose:
        args.append("--verbose")
    log(f"building with {blender_ext}")
    code, output = run_blender_ext(blender_ext, args)
    if verbose or code != 0:
        log(output)
    if code != 0:
        raise BuildError(f"blender_ext.py build failed (exit status {code})")
    missing = [z for z in zips if not z.is_file()]
    if missing:
        raise BuildError("blender_ext.py build made no " + ", ".join(str(z) for z in missing))

    for zip_path in zips:
        args = ["validate", str(zip_path)]
        if tags is not None:
            args.insert(1, f"--valid-tags={tags}")
        code, output = run_blender_ext(blender_ext, args)
        if code != 0:
            log(output)
            raise BuildError(f"{zip_path.name} does not pass blender_ext.py validate (exit status {code})")
        with zipfile.ZipFile(zip_path) as zf:
            bad = zf.testzip()
        if bad is not None:
            raise BuildError(f"{zip_path.name}: member {bad} is corrupt")
        log(f"built {zip_path} ({zip_path.stat().st_size / 2**20:.1f} MiB), valid")
    return zips


def main(argv=None):
    parser = argparse.ArgumentParser(
        prog="build_extension.py",
        description="Build Tessera's Blender extension zip: download the manifest's wheels "
                    "(sha256-checked) into wheels/, build with Blender's blender_ext.py, validate.")
    parser.add_argument("--output-dir", default=str(REPO / "dist"),
                        help="folder of the zip(s) (default: dist/ of the repository)")
    parser.add_argument("--all-platforms", action="store_true",
                        help="one zip with every platform's wheels (default: one zip per platform)")
    parser.add_argument("--split-platforms", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--no-download", action="store_true",
                        help="fail rather than download a missing wheel")
    parser.add_argument("--blender-ext", metavar="PATH",
                        help="Blender's blender_ext.py to build with (default: the one in the installed bpy module)")
    parser.add_argument("--verbose", action="store_true", help="show Blender's tool's output")
    args = parser.parse_args(argv)
    try:
        build(args.output_dir, split_platforms=not args.all_platforms, download=not args.no_download,
              blender_ext=args.blender_ext, verbose=args.verbose)
    except BuildError as ex:
        print(f"build_extension.py: error: {ex}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
