"""The plugin manager: entry points, duplicates, broken plugins, blocking, test-only packages."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import faceapp
from faceapp import plugins
from faceapp.util import paths
from faceapp.cli import main
from faceapp.util.errors import DuplicateNameError, UserError
from faceapp.hardware.head import parse_head

HEAD_TOML = """
[head]
name = "{name}"
label = "Test head"
[transport]
kind = "null"
[[actuators]]
name = "jaw"
channel = 0
min = 0
max = 100
neutral = 10
learn = true
"""


def make_distribution(root: Path, dist: str, module: str, body: str) -> None:
    """A real installed distribution (dist-info with a `faceapp` entry point) on a sys.path folder."""
    (root / module).mkdir(parents=True)
    (root / module / "__init__.py").write_text(textwrap.dedent(body))
    info = root / f"{dist}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[faceapp]\n{module} = {module}\n")


def head_plugin(name: str) -> str:
    return f'''
        import faceapp
        from faceapp.hardware.head import parse_head
        TOML = {HEAD_TOML.format(name=name)!r}

        @faceapp.hookimpl
        def faceapp_heads():
            return [parse_head(TOML, source="{name}.toml")]
    '''


def test_builtins_are_registered_through_entry_points():
    reg = plugins.build_registries()
    assert {"alab-android", "auflem-prototype"} <= set(reg.heads.names())
    assert {"null", "frame", "maestro"} <= set(reg.transports.names())
    entry = reg.heads.entry("alab-android")
    assert entry.plugin == "faceapp_head_alab" and entry.package == "faceapp"


def test_plugins_json_lists_heads_and_transports_with_package(capsys):
    main(["plugins", "--json"])
    data = json.loads(capsys.readouterr().out)
    by_name = {(c["kind"], c["name"]): c for c in data["contributions"]}
    for key in [("head", "alab-android"), ("head", "auflem-prototype"), ("transport", "null"),
                ("transport", "frame"), ("transport", "maestro")]:
        assert key in by_name, key
        assert by_name[key]["package"] == "faceapp" and by_name[key]["plugin"].startswith("faceapp_")


def test_test_only_distribution_shows_up_in_heads(tmp_path, monkeypatch, capsys):
    make_distribution(tmp_path, "labhead", "labhead_plugin", head_plugin("lab-head"))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["heads", "--json"]) == 0
    rows = {r["name"]: r for r in json.loads(capsys.readouterr().out)}
    assert rows["lab-head"]["source"] == "labhead"
    assert rows["lab-head"]["actuators"] == 1


def test_duplicate_head_is_refused_naming_both_sources(tmp_path, monkeypatch):
    make_distribution(tmp_path, "copycat", "copycat_plugin", head_plugin("alab-android"))
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = plugins.build_registries()
    dup = [f for f in reg.failures if "duplicate" in f.error]
    assert len(dup) == 1
    msg = dup[0].error
    assert "alab-android" in msg and "faceapp_head_alab" in msg and "copycat" in msg
    # the first registration stays in place
    assert reg.heads.entry("alab-android").plugin == "faceapp_head_alab"


def test_registry_add_refuses_duplicates_directly():
    reg = plugins.Registry("heads")
    head = parse_head(HEAD_TOML.format(name="x"))
    reg.add(head, "first", "pkg-a")
    with pytest.raises(DuplicateNameError, match="pkg-a.*pkg-b"):
        reg.add(head, "second", "pkg-b")


def test_plugin_that_raises_on_import_is_reported(tmp_path, monkeypatch, capsys):
    make_distribution(tmp_path, "broken", "broken_plugin", "raise RuntimeError('no driver for the robot')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = plugins.build_registries()
    failure = [f for f in reg.failures if f.name == "broken_plugin"]
    assert failure and "no driver for the robot" in failure[0].error and "broken" in failure[0].source
    # the others still load
    assert "alab-android" in reg.heads
    # and the CLI says so on stderr and in `faceapp plugins`
    plugins.set_registries(None)
    assert main(["plugins"]) == 1
    out = capsys.readouterr().out
    assert "FAILED  broken_plugin" in out and "no driver for the robot" in out
    plugins.set_registries(None)
    main(["heads"])
    assert "broken_plugin" in capsys.readouterr().err


def test_hook_that_raises_is_reported(tmp_path, monkeypatch):
    make_distribution(tmp_path, "faulty", "faulty_plugin", """
        import faceapp
        @faceapp.hookimpl
        def faceapp_heads():
            raise ValueError("head table corrupt")
    """)
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = plugins.build_registries()
    assert any(f.name == "faulty_plugin" and "head table corrupt" in f.error for f in reg.failures)


def test_disable_plugins_blocks_by_name(monkeypatch):
    monkeypatch.setenv("FACEAPP_DISABLE_PLUGINS", "faceapp_head_auflem, faceapp_nonexistent")
    reg = plugins.build_registries()
    assert "auflem-prototype" not in reg.heads
    assert "alab-android" in reg.heads


def test_plugin_registered_on_the_manager_directly():
    pm, failures = plugins.create_manager()

    class InTest:
        @faceapp.hookimpl
        def faceapp_heads(self):
            return [parse_head(HEAD_TOML.format(name="in-test"))]

    pm.register(InTest(), name="in_test")
    reg = plugins.build_registries(pm, failures)
    assert reg.heads.get("in-test").actuators[0].name == "jaw"


def test_unknown_hook_is_refused_by_check_pending():
    import pluggy

    pm, _ = plugins.create_manager()

    class Typo:
        @faceapp.hookimpl
        def faceapp_head(self):  # not a hook
            return []

    pm.register(Typo(), name="typo")
    with pytest.raises(pluggy.PluginValidationError):
        pm.check_pending()


def test_unknown_name_lists_known_ones():
    reg = plugins.build_registries()
    with pytest.raises(UserError, match="unknown head 'nope'.*alab-android"):
        reg.heads.get("nope")


def test_user_config_head_file_is_loaded(tmp_path, monkeypatch, capsys):
    heads_dir = paths.user_heads_dir()
    heads_dir.mkdir(parents=True)
    (heads_dir / "mine.toml").write_text(HEAD_TOML.format(name="my-head"))
    (heads_dir / "broken.toml").write_text("[head]\nname = 3\n")
    reg = plugins.build_registries()
    assert reg.heads.get("my-head").actuators[0].max == 100
    assert any("broken.toml" in f.name and "head.name" in f.error for f in reg.failures)


def test_entry_point_plugins_visible_in_a_fresh_process(tmp_path):
    make_distribution(tmp_path, "subhead", "subhead_plugin", head_plugin("sub-head"))
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin",
           "FACEAPP_CONFIG_DIR": str(tmp_path / "c"), "FACEAPP_DATA_DIR": str(tmp_path / "d")}
    out = subprocess.run([sys.executable, "-m", "faceapp", "heads"], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "sub-head" in out.stdout
