import os
import sys

import pytest

# tests import the package as `tessera` (installed editable by setup.sh)
sys.path.insert(0, os.path.dirname(__file__))


@pytest.fixture(autouse=True, scope="session")
def _compiled_kernels():
    """Every test shades with the compiled kernels (core/jit.py), compiled here once if
    the cache lacks them (about 10 s), so that no render's path depends on whether a
    background compile had finished; tests/test_compiled.py compares them with NumPy."""
    from tessera.core import jit, jit_warmup
    if not jit.UNAVAILABLE and not jit.compiled():
        jit_warmup.compile_all()
    jit.enabled = jit.compiled()
    yield


@pytest.fixture(autouse=True, scope="session")
def _private_precompute_cache(tmp_path_factory):
    """Renders in tests cache their precomputation in a folder of the session, never in
    the user's cache."""
    old = os.environ.get("TESSERA_CACHE_DIR")
    os.environ["TESSERA_CACHE_DIR"] = str(tmp_path_factory.mktemp("precompute-cache"))
    yield
    if old is None:
        os.environ.pop("TESSERA_CACHE_DIR", None)
    else:
        os.environ["TESSERA_CACHE_DIR"] = old


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", help="also run tests marked slow")
    parser.addoption("--benchmark", action="store_true", help="also run benchmark-marked tests")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if "slow" in item.keywords and not config.getoption("--runslow"):
            item.add_marker(pytest.mark.skip(reason="slow: run with --runslow"))
        if "benchmark" in item.keywords and not config.getoption("--benchmark"):
            item.add_marker(pytest.mark.skip(reason="benchmark: run with --benchmark"))


@pytest.fixture(scope="session")
def tessera_registered():
    """The extension's classes registered in this process's bpy, as Blender would on
    enabling it; unregistered at the end of the session."""
    import bpy  # noqa: F401  (bpy before the extension's Blender modules)
    import tessera
    tessera.register()
    yield tessera
    tessera.unregister()
