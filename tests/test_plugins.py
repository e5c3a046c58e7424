"""The plugin manager: entry points, duplicates, broken plugins, blocking, test-only packages."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

import faceapp
from faceapp import plugins
from faceapp.util import paths
from faceapp.cli import main
from faceapp.util.errors import DuplicateNameError, UserError
from faceapp.hardware.head import parse_head
from helpers import make_distribution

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
    assert reg.heads.entry("my-head").plugin == "faceapp_user_heads"
    assert any("broken.toml" in f.name and "head.name" in f.error for f in reg.failures)


def test_broken_user_head_is_reported_and_everything_else_loads(capsys):
    """The user's folder is a plugin (faceapp_user_heads): a bad file is one failure naming the file,
    the good files and every package's heads still load, and a file reusing a packaged head's name
    is the one refused (the hookimpl is trylast), as when the core added user files last."""
    heads_dir = paths.user_heads_dir()
    heads_dir.mkdir(parents=True)
    (heads_dir / "a-broken.toml").write_text("[head]\nname = 3\n")
    (heads_dir / "b-mine.toml").write_text(HEAD_TOML.format(name="my-head"))
    (heads_dir / "c-clash.toml").write_text(HEAD_TOML.format(name="alab-android"))
    reg = plugins.build_registries()
    assert {"my-head", "alab-android", "auflem-prototype", "simulated"} <= set(reg.heads.names())
    assert reg.heads.entry("alab-android").plugin == "faceapp_head_alab"
    broken = [f for f in reg.failures if f.name == "a-broken.toml"]
    assert len(broken) == 1 and broken[0].source == str(heads_dir / "a-broken.toml")
    assert "head.name" in broken[0].error
    clash = [f for f in reg.failures if "duplicate head name 'alab-android'" in f.error]
    assert len(clash) == 1 and clash[0].name == "faceapp_user_heads"
    assert str(heads_dir / "c-clash.toml") in clash[0].error and "faceapp_head_alab/head.toml" in clash[0].error
    assert len(reg.failures) == 2
    assert main(["plugins"]) == 1
    assert "FAILED  a-broken.toml" in capsys.readouterr().out


def test_disabling_the_user_heads_plugin_ignores_the_folder(monkeypatch):
    heads_dir = paths.user_heads_dir()
    heads_dir.mkdir(parents=True)
    (heads_dir / "mine.toml").write_text(HEAD_TOML.format(name="my-head"))
    monkeypatch.setenv("FACEAPP_DISABLE_PLUGINS", "faceapp_user_heads")
    reg = plugins.build_registries()
    assert "my-head" not in reg.heads and "alab-android" in reg.heads


class _Recorder:
    """A plugin that wraps every faceapp_heads call (pluggy's new-style wrapper)."""

    def __init__(self) -> None:
        self.seen: list[list[str]] = []

    @faceapp.hookimpl(wrapper=True)
    def faceapp_heads(self):
        result = yield
        self.seen.append([h.name for items in result for h in items])
        return result


def _in_test_head_plugin(name: str, **marker):
    class InTest:
        @faceapp.hookimpl(**marker)
        def faceapp_heads(self):
            return [parse_head(HEAD_TOML.format(name=name))]

    return InTest()


def test_hooks_are_called_through_pluggy_one_plugin_at_a_time():
    """On a manager of its own (no entry points): every contribution goes through pluggy's hook
    machinery (hook-call monitoring and other plugins' wrappers see it), each call asks exactly one
    plugin, a plugin whose hook raises is reported without stopping the others, and the order is
    registration order with tryfirst/trylast honoured."""
    pm, failures = plugins.create_manager(load_entrypoints=False)

    class Faulty:
        @faceapp.hookimpl
        def faceapp_heads(self):
            raise ValueError("head table corrupt")

    class NotAList:
        @faceapp.hookimpl
        def faceapp_regressors(self):
            return "ridge"

    recorder = _Recorder()
    pm.register(_in_test_head_plugin("late", trylast=True), name="late")
    pm.register(_in_test_head_plugin("first"), name="first")
    pm.register(Faulty(), name="faulty")
    pm.register(_in_test_head_plugin("second"), name="second")
    pm.register(_in_test_head_plugin("early", tryfirst=True), name="early")
    pm.register(NotAList(), name="not_a_list")
    pm.register(recorder, name="recorder")
    calls: list[tuple[str, list[str]]] = []
    pm.add_hookcall_monitoring(lambda hook, impls, kwargs: calls.append((hook, [i.plugin_name for i in impls])),
                               lambda outcome, hook, impls, kwargs: None)
    reg = plugins.build_registries(pm, failures)

    assert reg.heads.names() == ["early", "first", "second", "late"]
    assert [e.plugin for e in reg.heads.entries()] == ["early", "first", "second", "late"]
    head_calls = [impls for hook, impls in calls if hook == "faceapp_heads"]
    # one call per plugin, and the recorder's wrapper (not a contributor itself) wraps each of them
    assert head_calls == [[p, "recorder"] for p in ("early", "first", "faulty", "second", "late")]
    assert recorder.seen == [["early"], ["first"], ["second"], ["late"]]   # the faulty call raised through it
    assert any(f.name == "faulty" and "faceapp_heads raised ValueError: head table corrupt" in f.error
               and "Traceback" in f.detail for f in reg.failures)
    assert any(f.name == "not_a_list" and "returned str, not a list" in f.error for f in reg.failures)
    assert plugins.plugin_hooks(pm, "recorder") == ["faceapp_heads"]


def test_a_hook_may_return_failures_beside_its_contributions():
    pm, failures = plugins.create_manager(load_entrypoints=False)

    class Mixed:
        @faceapp.hookimpl
        def faceapp_heads(self):
            return [parse_head(HEAD_TOML.format(name="good")),
                    plugins.PluginFailure("bad.toml", "/lab/bad.toml", "not valid TOML")]

    pm.register(Mixed(), name="mixed")
    reg = plugins.build_registries(pm, failures)
    assert reg.heads.names() == ["good"]
    assert reg.failures == [plugins.PluginFailure("bad.toml", "/lab/bad.toml", "not valid TOML")]


def test_trace_env_var_prints_hook_calls(monkeypatch, capsys):
    monkeypatch.setenv("FACEAPP_TRACE_PLUGINS", "1")
    plugins.build_registries()
    err = capsys.readouterr().err
    assert "faceapp trace: faceapp_heads() -> faceapp_head_alab" in err
    assert "faceapp trace: faceapp_heads returned alab-android" in err
    assert "faceapp trace: faceapp_regressors returned mean, linear, ridge" in err
    monkeypatch.delenv("FACEAPP_TRACE_PLUGINS")
    plugins.build_registries()
    assert "faceapp trace" not in capsys.readouterr().err


def test_trace_shows_a_hook_that_raises(monkeypatch, capsys):
    monkeypatch.setenv("FACEAPP_TRACE_PLUGINS", "1")
    pm, failures = plugins.create_manager(load_entrypoints=False)

    class Faulty:
        @faceapp.hookimpl
        def faceapp_transports(self):
            raise RuntimeError("no bus")

    pm.register(Faulty(), name="faulty")
    plugins.build_registries(pm, failures)
    assert "faceapp trace: faceapp_transports raised RuntimeError: no bus" in capsys.readouterr().err


def test_plugins_json_lists_each_plugins_hooks(capsys, monkeypatch):
    monkeypatch.setenv("FACEAPP_DISABLE_PLUGINS", "faceapp_openface")
    assert main(["plugins", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    hooks = {p["name"]: p["hooks"] for p in data["plugins"]}
    assert hooks["faceapp_head_sim"] == ["faceapp_heads", "faceapp_transports", "faceapp_frame_sources",
                                         "faceapp_feature_extractors"]
    assert hooks["faceapp_features"] == ["faceapp_feature_kinds"]
    assert hooks["faceapp_user_heads"] == ["faceapp_heads"]
    assert hooks["faceapp_regressors"] == ["faceapp_regressors"]
    assert "faceapp_openface" not in hooks and data["blocked"] == ["faceapp_openface"]
    assert all(p["package"] == "faceapp" for p in data["plugins"])
    kinds = {c["name"] for c in data["contributions"] if c["kind"] == "feature kind"}
    assert kinds == {"aus", "landmarks", "distances", "appearance"}
    main(["plugins"])
    out = capsys.readouterr().out
    assert "faceapp_features" in out and "faceapp_feature_kinds" in out and "BLOCKED faceapp_openface" in out


def test_every_hook_fills_a_registry_and_is_documented():
    from faceapp import hookspecs

    specs = {n: f for n, f in vars(hookspecs).items() if n.startswith("faceapp_")}
    assert set(specs) == set(plugins.KINDS.values())
    for name, fn in specs.items():
        doc = fn.__doc__ or ""
        assert ":returns:" in doc and "Called" in doc, name
        assert fn.__annotations__["return"].startswith("list["), name


def test_hookspecs_import_nothing_from_faceapp_at_run_time():
    code = ("import sys, faceapp.hookspecs\n"
            "print(sorted(m for m in sys.modules if m.startswith('faceapp.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "['faceapp.hookspecs']"


def test_entry_point_plugins_visible_in_a_fresh_process(tmp_path):
    make_distribution(tmp_path, "subhead", "subhead_plugin", head_plugin("sub-head"))
    env = {"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin",
           "FACEAPP_CONFIG_DIR": str(tmp_path / "c"), "FACEAPP_DATA_DIR": str(tmp_path / "d")}
    out = subprocess.run([sys.executable, "-m", "faceapp", "heads"], capture_output=True, text=True,
                         env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "sub-head" in out.stdout
