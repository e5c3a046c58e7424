"""Head files: parsing, validation with field paths, clamping and mirror links."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.cli import main
from faceapp.util.errors import HeadFileError
from faceapp.hardware.head import head_from_dict, load_head_file, parse_head
from faceapp.plugins import build_registries

GOOD = """
[head]
name = "bench-head"
label = "Bench head"
settle = 0.3
[transport]
kind = "null"
rate_hz = 20
[[actuators]]
name = "brow"
channel = 0
min = 0
max = 200
neutral = 50
learn = true
[[actuators]]
name = "brow_right"
channel = 1
min = 10
max = 110
neutral = 60
mirror = "brow"
mirror_invert = true
"""

BROKEN = """
[head]
name = "Bad Name"
settle = -1
[transport]
kind = "null"
baudrate = "fast"
parity = "X"
[[actuators]]
name = "a"
channel = 0
min = 10
max = 5
neutral = 7
[[actuators]]
name = "a"
channel = 0
min = 0
max = 255
neutral = 300
learn = "yes"
colour = "red"
[[actuators]]
name = "c"
channel = 2
max = 1
neutral = 0
mirror = "nobody"
"""


def test_alab_android_has_the_papers_layout():
    head = build_registries().heads.get("alab-android")
    assert len(head.actuators) == 14
    assert [a.channel for a in head.actuators] == list(range(14))
    learned = [i + 1 for i, a in enumerate(head.actuators) if a.learn]
    assert learned == [1, 4, 5, 6, 7, 8, 9, 10, 11]
    assert head.names[10] == "jaw_down" and head.actuators[10].label.startswith("11 ")
    assert all(a.min == 0 and a.max == 255 for a in head.actuators)
    assert head.transport_kind == "frame"


def test_auflem_prototype_learns_three_values_on_a_maestro():
    head = build_registries().heads.get("auflem-prototype")
    assert head.transport_kind == "maestro"
    assert head.learned_names == ["nose_left", "eyebrow_left", "cheek_left"]
    assert {a.mirror for a in head.actuators if a.mirror} == set(head.learned_names)


def test_every_problem_is_reported_with_its_field_path():
    with pytest.raises(HeadFileError) as info:
        parse_head(BROKEN, source="broken.toml")
    paths = {p for p, _ in info.value.problems}
    assert {"head.name", "head.settle", "transport.baudrate", "transport.parity", "actuators[0].max",
            "actuators[1].neutral", "actuators[1].learn", "actuators[1].colour", "actuators[1].name",
            "actuators[1].channel", "actuators[2].min", "actuators[2].mirror"} <= paths
    assert str(info.value).startswith("broken.toml: ")


def test_validate_command_lists_each_problem_and_fails(tmp_path, capsys):
    f = tmp_path / "broken.toml"
    f.write_text(BROKEN)
    assert main(["head", "validate", str(f)]) == 1
    out = capsys.readouterr().out
    for path in ["head.name", "actuators[0].max", "actuators[1].neutral", "actuators[2].mirror"]:
        assert f"  {path}: " in out


def test_validate_checks_transport_settings(tmp_path, capsys):
    text = (load_head_file.__globals__["Path"](__file__).parent.parent / "heads" / "faceapp_head_alab"
            / "head.toml").read_text()
    f = tmp_path / "h.toml"
    f.write_text(text.replace('checksum = "sum8"', 'checksum = "crc99"'))
    assert main(["head", "validate", str(f)]) == 1
    assert "transport.frame.checksum" in capsys.readouterr().out
    f.write_text(text)
    assert main(["head", "validate", str(f)]) == 0


def test_validate_unknown_transport_kind(tmp_path, capsys):
    f = tmp_path / "h.toml"
    f.write_text(GOOD.replace('kind = "null"', 'kind = "carrier-pigeon"'))
    assert main(["head", "validate", str(f)]) == 1
    assert "transport.kind: unknown transport kind 'carrier-pigeon'" in capsys.readouterr().out


def test_unreadable_and_invalid_toml_files(tmp_path):
    with pytest.raises(HeadFileError, match="file not found"):
        load_head_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[head\nname=")
    with pytest.raises(HeadFileError, match="not valid TOML"):
        load_head_file(bad)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(HeadFileError, match="cannot read"):
        load_head_file(binary)


def test_clamp_and_mirror_links():
    head = parse_head(GOOD)
    assert head.settle == 0.3
    np.testing.assert_allclose(head.clamp([500, -20]), [200, 10])
    np.testing.assert_allclose(head.clamp([np.nan, np.inf]), [50, 60])  # non-finite -> neutral
    # brow at 3/4 of its range -> brow_right at 1/4 of its own (inverted)
    np.testing.assert_allclose(head.resolve({"brow": 150}), [150, 35])
    np.testing.assert_allclose(head.resolve([1e9, 0]), [200, 10])


def test_to_dict_round_trips():
    for head in build_registries().heads:
        again = head_from_dict(head.to_dict(), source="again")
        assert again.actuators == head.actuators
        assert dict(again.transport) == dict(head.transport)
        assert again.settle == head.settle and again.name == head.name


def test_head_show_and_send_with_head_file(tmp_path, capsys):
    f = tmp_path / "good.toml"
    f.write_text(GOOD)
    assert main(["send", "--head-file", str(f), "--values", "brow=999"]) == 0
    captured = capsys.readouterr()
    assert "sent to bench-head via null: 200, 10" in captured.out
    assert "brow: 999 clamped to 200" in captured.err
    assert main(["head", "show", "alab-android"]) == 0
    assert "jaw_down" in capsys.readouterr().out
