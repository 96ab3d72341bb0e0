"""The `tessera` command as a user runs it: outputs, stats, and one-line errors."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from tessera.core.image_io import read_image

ROOT = os.path.dirname(os.path.dirname(__file__))
GLOSSY = os.path.join(ROOT, "sample_blends", "glossy.blend")
OCCLUSION = os.path.join(ROOT, "sample_blends", "occlusion.blend")


def tessera(*args):
    return subprocess.run([sys.executable, "-m", "tessera.addon.cli", *args],
                          capture_output=True, text=True, timeout=300)


def test_render_exr_with_stats(tmp_path):
    out, stats = tmp_path / "g.exr", tmp_path / "s.json"
    r = tessera("render", GLOSSY, "-o", str(out), "--samples", "2", "--resolution", "40x30",
                "--seed", "4", "--stats-json", str(stats), "--strategy", "pixel")
    assert r.returncode == 0, r.stderr
    assert "Read blend" not in r.stdout      # Blender's own log stays out of our output
    img = read_image(str(out))
    assert img.shape == (30, 40, 4)
    assert np.isfinite(img).all() and (img[..., 3] == 1).all()
    assert img[..., :3].mean() > 0.05      # lit, not a black frame
    s = json.loads(stats.read_text())
    assert s["strategy"] == "pixel" and s["resolution"] == [40, 30]
    assert s["samples_per_pixel"]["min"] == 2
    for key in ("bvh", "environment", "render", "export"):
        assert key in s["time"]
    assert s["rays"]["shadow_rays"] > 0 and s["est_relmse"] > 0


def test_png_percentage_and_same_seed_same_pixels(tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    for path in (a, b):
        r = tessera("render", GLOSSY, "-o", str(path), "--samples", "1", "--percentage", "10",
                    "--quiet")
        assert r.returncode == 0, r.stderr
    ia, ib = read_image(str(a)), read_image(str(b))
    assert ia.shape == (24, 32, 4)
    assert np.array_equal(ia, ib)


def test_region_settings_reach_the_renderer_and_the_cache(tmp_path):
    out, stats, cache = tmp_path / "r.exr", tmp_path / "s.json", tmp_path / "cache"
    args = ["render", GLOSSY, "-o", str(out), "--samples", "1", "--resolution", "24x18",
            "--strategy", "regions", "--regions", "40", "--map-res", "8", "--light-samples", "3",
            "--precompute-cache-dir", str(cache), "--stats-json", str(stats), "--quiet"]
    r = tessera(*args)
    assert r.returncode == 0, r.stderr
    s = json.loads(stats.read_text())
    assert s["strategy"] == "regions" and s["light_samples"] == 3
    assert any("40 regions" in b for b in s["built"]) and any("16x8" in b for b in s["built"])
    assert s["precompute"]["cache"] and not any(c["hit"] for c in s["precompute"]["cache"])
    assert any(cache.iterdir())
    again = tessera(*args)
    assert again.returncode == 0, again.stderr
    assert all(c["hit"] for c in json.loads(stats.read_text())["precompute"]["cache"])


def test_visibility_cache_settings_reach_the_pre_pass(tmp_path):
    out, stats = tmp_path / "r.exr", tmp_path / "s.json"
    base = ["render", OCCLUSION, "-o", str(out), "--samples", "1", "--resolution", "32x24",
            "--regions", "16", "--map-res", "8", "--no-precompute-cache", "--stats-json", str(stats), "--quiet"]
    r = tessera(*base, "--visibility-res", "4", "--visibility-rays", "64", "--visibility-spacing", "4")
    assert r.returncode == 0, r.stderr
    s = json.loads(stats.read_text())
    v = s["precompute"]["visibility"]
    assert (v["resolution"], v["rays_per_point"], v["spacing_px"]) == (4, 64, 4)
    assert v["rays"] == 64 * v["points"] + v["probe_rays"] and v["points"] >= v["coarse_points"] > 0
    assert v["dropped"] is None and any("visibility cache:" in b for b in s["built"])
    r = tessera(*base, "--no-visibility-cache")
    assert r.returncode == 0, r.stderr
    s = json.loads(stats.read_text())
    assert "visibility" not in s["precompute"]
    assert any("visibility cache: turned off" in x for x in s["skipped"])


@pytest.mark.parametrize("args, words", [
    (["render", GLOSSY, "-o", "x.exr", "--visibility-res", "0"], "(visibility_resolution) must be in [1, 64]"),
    (["render", GLOSSY, "-o", "x.exr", "--visibility-rays", "0"], "Rays per Point (visibility_rays)"),
    (["render", GLOSSY, "-o", "x.exr", "--visibility-spacing", "0"], "Point Spacing (visibility_spacing)"),
    (["render", GLOSSY, "-o", "x.exr", "--regions", "0"], "Regions (regions) must be in [1, 16384], got 0"),
    (["render", GLOSSY, "-o", "x.exr", "--map-res", "1"], "Map Resolution (map_res) must be in [2, 256]"),
    (["render", "missing.blend", "-o", "x.exr"], "does not exist"),
    (["render", GLOSSY, "-o", "x.jpg"], ".exr or .png"),
    (["render", GLOSSY, "-o", "x.exr", "--samples", "0"], "sample count, a time limit"),
    (["render", GLOSSY, "-o", "x.exr", "--percentage", "0"], "percentage"),
    (["render", GLOSSY, "-o", "x.exr", "--threads", "-3"], "Threads (threads) must be in [0, 1024]"),
    (["render", GLOSSY, "-o", "x.exr", "--light-samples", "100000"], "(light_samples) must be in [0, 256]"),
    (["render", GLOSSY, "-o", "x.exr", "--seed", str(2 ** 64)], "Seed (seed) must be in [0, 2147483647]"),
    (["render", GLOSSY, "-o", "x.exr", "--resolution", "65536x65536"],
     "image buffers 859.0 GB"),
    (["render", GLOSSY, "-o", os.path.join(GLOSSY, "x.exr")], "its folder cannot be created"),
    (["render", GLOSSY, "-o", "x.exr", "--stats-json", os.path.join(GLOSSY, "s.json")],
     "cannot write stats"),
])
def test_user_errors_are_one_line_and_exit_2(args, words):
    r = tessera(*args)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = [l for l in r.stderr.splitlines() if l.startswith("tessera: error")]
    assert len(lines) == 1 and words in lines[0], r.stderr


def test_an_output_that_cannot_be_written_is_refused_before_the_render(tmp_path):
    # a folder in the way of the output file: refused at once, nothing left behind
    folder = tmp_path / "out.exr"
    folder.mkdir()
    (folder / "keep.txt").write_text("mine")
    r = tessera("render", GLOSSY, "-o", str(folder), "--samples", "64")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "it is a folder" in r.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["keep.txt", "out.exr"]


def test_a_failed_final_rename_leaves_no_temporary_file(tmp_path):
    from tessera.core.image_io import write_image
    folder = tmp_path / "out.exr"
    folder.mkdir()
    with pytest.raises(OSError, match="cannot write"):
        write_image(str(folder), np.ones((4, 4, 4), np.float32))
    assert [p.name for p in tmp_path.iterdir()] == ["out.exr"]


def test_a_file_that_is_not_a_blend_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.blend"
    bad.write_bytes(b"BLENDER-but-not-really" * 10)
    r = tessera("render", str(bad), "-o", str(tmp_path / "x.exr"))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "cannot open" in r.stderr


def test_scene_without_camera_is_a_clear_error(tmp_path):
    bpy = pytest.importorskip("bpy")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    path = str(tmp_path / "nocam.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    r = tessera("render", path, "-o", str(tmp_path / "x.exr"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "no camera" in r.stderr


def test_the_blends_settings_are_the_defaults_and_options_override_them(tessera_registered, tmp_path):
    import bpy
    bpy.ops.wm.open_mainfile(filepath=GLOSSY)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 24, 18
    scene.render.resolution_percentage = 100
    p = scene.tessera
    p.samples, p.strategy, p.use_visibility_cache, p.use_precompute_cache = 3, "mis", False, False
    blend = tmp_path / "artist.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), copy=True)

    def stats(*options):
        out, js = tmp_path / "o.exr", tmp_path / "s.json"
        r = tessera("render", str(blend), "-o", str(out), "--stats-json", str(js), "--quiet", *options)
        assert r.returncode == 0, r.stderr
        return json.loads(js.read_text())
    s = stats()
    assert s["strategy"] == "mis" and s["samples_per_pixel"]["min"] == 3
    assert s["resolution"] == [24, 18]
    assert s["precompute"] == {"cache_dir": None, "cache": []}   # cache off, nothing built
    # --time-limit keeps the .blend's sample count (0 = no limit); --samples overrides it
    s = stats("--time-limit", "0")
    assert s["samples_per_pixel"]["min"] == 3 and not s["time_limit_reached"]
    s = stats("--samples", "2", "--strategy", "regions", "--regions", "16", "--map-res", "8",
              "--visibility-cache", "--precompute-cache")
    assert s["strategy"] == "regions" and s["samples_per_pixel"]["min"] == 2
    assert "visibility" in s["precompute"] and s["precompute"]["cache_dir"]
    s = stats("--strategy", "regions", "--regions", "16", "--map-res", "8", "--no-precompute-cache")
    assert "visibility" not in s["precompute"] and s["precompute"]["cache_dir"] is None
    assert any("visibility cache: turned off" in x for x in s["skipped"])


def test_png_alpha_is_straight_and_exr_premultiplied(tmp_path):
    from tessera.core.image_io import write_image
    rgba = np.zeros((1, 3, 4), np.float32)
    rgba[0, 0] = (0.25, 0.25, 0.25, 0.5)     # half-covered silhouette pixel, premultiplied
    rgba[0, 1] = (0.0, 0.0, 0.0, 0.0)        # the transparent world
    rgba[0, 2] = (0.5, 0.5, 0.5, 1.0)
    write_image(str(tmp_path / "a.png"), rgba)
    write_image(str(tmp_path / "a.exr"), rgba)
    import OpenImageIO as oiio
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)       # the file's own values
    png_file = oiio.ImageInput.open(str(tmp_path / "a.png"), config)
    png = png_file.read_image(oiio.FLOAT)
    png_file.close()
    np.testing.assert_allclose(png[0, 0], [188 / 255] * 3 + [128 / 255], atol=0.5 / 255)
    np.testing.assert_allclose(png[0, 1], 0.0)
    np.testing.assert_allclose(png[0, 2, :3], 188 / 255, atol=0.5 / 255)
    np.testing.assert_array_equal(read_image(str(tmp_path / "a.exr")), rgba)


@pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="counts Linux's threads")
@pytest.mark.parametrize("asked,threads", [(None, 1), ("2", 2)])
def test_the_command_line_keeps_openblas_to_one_thread_unless_told(asked, threads):
    # OpenBLAS's threads woke for each BLAS call of the export and the precompute and then
    # spun beside the render's own; a user's OPENBLAS_NUM_THREADS is kept
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if asked:
        env["OPENBLAS_NUM_THREADS"] = asked
    code = ("import os\nfrom tessera.addon import cli\nimport numpy\n"
            "numpy.ones((512, 512)) @ numpy.ones((512, 512))\n"
            "print('THREADS', len(os.listdir('/proc/self/task')))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120)
    assert f"THREADS {threads}" in done.stdout, done.stdout + done.stderr
