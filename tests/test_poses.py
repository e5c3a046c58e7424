"""Pose libraries: neutral from the head file, clamping, atomic files, import/export."""
from __future__ import annotations

import json

import numpy as np
import pytest

from faceapp.cli import main
from faceapp.util.errors import UserError
from faceapp.plugins import build_registries
from faceapp.hardware.poses import PoseLibrary, default_path


@pytest.fixture
def head():
    return build_registries().heads.get("alab-android")


def test_neutral_comes_from_the_head_file(head):
    lib = PoseLibrary(head)
    np.testing.assert_array_equal(lib.get("neutral"), head.neutral)
    with pytest.raises(UserError, match="reserved"):
        lib.save("neutral", head.neutral)
    with pytest.raises(UserError, match="cannot be deleted"):
        lib.delete("neutral")


def test_save_clamps_and_reloads(head):
    lib = PoseLibrary(head)
    lib.save("smile", {"mouth_corner_up": 400, "jaw_down": -5, "lips_open": 80})
    again = PoseLibrary(head)
    assert again.names() == ["neutral", "smile"]
    pose = again.get("smile")
    assert pose[head.index("mouth_corner_up")] == 255 and pose[head.index("jaw_down")] == 0
    assert pose[head.index("lips_open")] == 80
    assert default_path(head).exists()


def test_values_in_the_file_are_clamped_when_applied(head):
    lib = PoseLibrary(head)
    lib.save("open", {"jaw_down": 100})
    data = json.loads(default_path(head).read_text())
    data["poses"]["open"]["jaw_down"] = 9000  # edited by hand
    default_path(head).write_text(json.dumps(data))
    assert PoseLibrary(head).get("open")[head.index("jaw_down")] == 255


def test_rename_delete_import_export(head, tmp_path):
    lib = PoseLibrary(head)
    lib.save("a", {"nod": 10})
    lib.save("b", {"nod": 20})
    lib.rename("a", "c")
    lib.delete("b")
    assert lib.names() == ["neutral", "c"]
    out = tmp_path / "export.json"
    lib.export_file(out)
    other = PoseLibrary(head, path=tmp_path / "other.json")
    other.save("c", {"nod": 99})
    assert other.import_file(out) == []  # existing names are kept
    assert other.get("c")[head.index("nod")] == 99
    assert other.import_file(out, overwrite=True) == ["c"]
    assert other.get("c")[head.index("nod")] == 10


def test_broken_pose_file_is_a_clear_error(head, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(UserError, match="bad.json"):
        PoseLibrary(head, path=bad)
    bad.write_text(json.dumps({"poses": {"x": {"jaw_down": "wide"}}}))
    with pytest.raises(UserError, match="poses.x.jaw_down must be a finite number"):
        PoseLibrary(head, path=bad)
    assert bad.read_text().startswith("{")  # never overwritten


def test_send_pose_by_name(head, capsys):
    PoseLibrary(head).save("wide", {"jaw_down": 200})
    assert main(["send", "--head", "alab-android", "--transport", "null", "--pose", "wide", "--json"]) == 0
    values = json.loads(capsys.readouterr().out)["values"]
    assert values["jaw_down"] == 200 and values["nod"] == 128
    assert main(["send", "--head", "alab-android", "--transport", "null", "--pose", "frown"]) == 2
    assert "no pose 'frown'" in capsys.readouterr().err


def test_import_refuses_another_heads_file_and_unknown_actuators(head, tmp_path):
    lib = PoseLibrary(head)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"head": "auflem-prototype", "poses": {"x": {"nose_left": 3}}}))
    with pytest.raises(UserError, match="poses for head 'auflem-prototype', not for 'alab-android'"):
        lib.import_file(other)
    typo = tmp_path / "typo.json"
    typo.write_text(json.dumps({"head": "alab-android", "poses": {"x": {"jaw_dwn": 3}}}))
    with pytest.raises(UserError, match="poses.x.jaw_dwn: head 'alab-android' has no actuator"):
        lib.import_file(typo)
    assert lib.names() == ["neutral"]
    nan = tmp_path / "nan.json"
    nan.write_text('{"head": "alab-android", "poses": {"x": {"jaw_down": NaN}}}')
    with pytest.raises(UserError, match="finite number"):
        lib.import_file(nan)
