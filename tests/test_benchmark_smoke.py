"""Smoke check of benchmarks/equal_time.py (slow: runs only with --runslow)."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_equal_time_quick_runs_and_writes_its_table():
    pytest.importorskip("matplotlib", reason="the benchmark's plots need the bench extra: "
                        "pip install -e '.[bench]'")
    tag = f"pytest-smoke-{os.getpid()}"
    outdir = os.path.join(ROOT, "benchmarks", "out", "equal_time", tag)
    try:
        proc = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "equal_time.py"),
                               "--quick", "--scenes", "diffuse", "--strategies", "regions", "mis",
                               "--tag", tag], capture_output=True, text=True, timeout=900)
        assert proc.returncode == 0, proc.stderr[-3000:]
        with open(os.path.join(outdir, "table.md")) as f:
            text = f.read()
        assert "| diffuse | 32x24 |" in text
        assert "regions cold ÷ Cycles" in text and "mis warm ÷ Cycles" in text
        for fn in ("plot_diffuse.png", "crops_diffuse.png", "results.json"):
            assert os.path.getsize(os.path.join(outdir, fn)) > 0
    finally:
        shutil.rmtree(outdir, ignore_errors=True)
