"""Test set-up: offscreen Qt, per-test user folders, fresh registries, seeded randomness, and the
``each_plugin`` marker that runs a test once per registered plugin of a kind.

Nothing here imports Qt (or anything from faceapp at module level): the Qt-free tests must run
where PySide6 is not installed, and the GUI test modules skip themselves there.
"""
from __future__ import annotations

import functools
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@contextmanager
def isolated_user_dirs(base: Path) -> Iterator[None]:
    """Empty config and data folders under ``base``, no plugins disabled, and registries built
    afresh on first use: nothing leaks in from the user's home (their head files, their
    ``FACEAPP_DISABLE_PLUGINS``), nor from one test into the next."""
    from faceapp import plugins

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FACEAPP_CONFIG_DIR", str(base / "config"))
        mp.setenv("FACEAPP_DATA_DIR", str(base / "data"))
        mp.delenv("FACEAPP_DISABLE_PLUGINS", raising=False)
        plugins.set_registries(None)
        try:
            yield
        finally:
            plugins.set_registries(None)


@pytest.fixture(autouse=True)
def _isolated_user_dirs(tmp_path_factory):
    """Every test runs inside :func:`isolated_user_dirs`."""
    with isolated_user_dirs(tmp_path_factory.mktemp("user")):
        yield


@pytest.fixture(autouse=True)
def _shut_mirror_pages():
    """Mirror pages a test opened with ``mirror_pages.open_page`` are shut down after it (their
    sessions' processes and threads end with them); nothing is imported unless a test used it."""
    yield
    import sys

    pages = getattr(sys.modules.get("mirror_pages"), "PAGES", None)
    while pages:
        pages.pop().shutdown()


# -- one test per registered plugin -----------------------------------------------------------------
def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "each_plugin(kind): run the test once per registered plugin of "
                                       "that kind (e.g. 'heads'); the test takes the `plugin_entry` fixture")


@functools.cache
def registered_names() -> dict[str, tuple[str, ...]]:
    """The names of every registered plugin, by kind, for collection.  Built once, under the same
    isolation as a test, so the cases pytest collects are exactly the plugins a test will find."""
    from faceapp.plugins import KINDS, build_registries

    with tempfile.TemporaryDirectory(prefix="faceapp-collect-") as base, isolated_user_dirs(Path(base)):
        reg = build_registries()
        return {kind: tuple(reg.registry(kind).names()) for kind in KINDS}


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    marker = metafunc.definition.get_closest_marker("each_plugin")
    if marker is not None:
        metafunc.parametrize("plugin_name", registered_names()[marker.args[0]])


@pytest.fixture
def plugin_entry(request: pytest.FixtureRequest, plugin_name: str) -> Any:
    """The :class:`~faceapp.plugins.Entry` an ``each_plugin`` test runs for, taken from the
    test's own (isolated) registries."""
    from faceapp.plugins import registries

    kind = request.node.get_closest_marker("each_plugin").args[0]
    entries = {e.name: e for e in registries().registry(kind).entries()}
    if plugin_name not in entries:
        pytest.fail(f"{kind} {plugin_name!r} was registered when the tests were collected but is not now")
    return entries[plugin_name]


# -- small shared fixtures -------------------------------------------------------------------------
@pytest.fixture
def rng():
    return np.random.default_rng(0)


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data`` beside the repo; tests that need it skip when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DATA}")
    return SHARED_DATA


@pytest.fixture
def pty():
    """A pseudo-terminal pair (see tests/serialpty.py)."""
    from serialpty import Pty

    p = Pty()
    yield p
    p.close()
