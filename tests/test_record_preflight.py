"""The rules checked before a recording starts (faceapp.data.record.preflight), called directly as a GUI
wizard would: no command line.  The head is the A-Lab head on the null transport; the camera an image
folder, so that every test is fast and deterministic."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from faceapp.data.record import (RecordRequest, RecordSettings, check_camera_films_transport, plan_recording,
                                 prepare_recording, resume_conflicts, rig_warnings)
from faceapp.plugins import build_registries
from faceapp.util.errors import UserError


@pytest.fixture(scope="module")
def reg():
    return build_registries()


@pytest.fixture(scope="module")
def head(reg):
    return reg.heads.get("alab-android")


def images(folder: Path, n: int) -> str:
    folder.mkdir()
    for i in range(n):
        cv2.imwrite(str(folder / f"f{i:03d}.png"), np.full((24, 32, 3), i % 256, np.uint8))
    return str(folder)


def new_request(out: Path, head, camera: str, **params) -> RecordRequest:
    return RecordRequest(out=out, head=head, params={"random_frames": 1, "settle": 0.0, **params}, camera=camera,
                         transport="null")


def aborted(tmp_path: Path, reg, head) -> Path:
    """A dataset aborted after 10 rows (its camera ran out of images)."""
    out = tmp_path / "d"
    with prepare_recording(new_request(out, head, images(tmp_path / "c1", 10)), reg=reg) as prep:
        with pytest.raises(UserError, match="ran out of frames at row 10"):
            prep.run()
    assert json.loads((out / "dataset.json").read_text())["status"] == "aborted"
    return out


def test_a_new_plan_takes_defaults_and_the_heads_settle(tmp_path, head):
    plan = plan_recording(RecordRequest(out=tmp_path / "d", head=head))
    assert plan.settings == RecordSettings(settle=head.settle)
    assert plan.camera_spec == str(head.extra.get("camera", "0"))
    plan = plan_recording(RecordRequest(out=tmp_path / "d", head=head, camera="x",
                                        params={"random_frames": 3, "sampler": "sobol", "settle": 0.5}))
    assert plan.settings.schedule.random_frames == 3 and plan.settings.schedule.sampler == "sobol"
    assert plan.settings.settle == 0.5 and plan.camera_spec == "x"
    assert not (tmp_path / "d").exists()  # planning changes nothing


def test_a_new_plan_refuses_bad_parameters_naming_them(tmp_path, head):
    with pytest.raises(UserError) as err:
        plan_recording(RecordRequest(out=tmp_path / "d", head=head, params={"settle": -1.0}))
    assert str(err.value) == "settle time must be >= 0 s, got -1"
    with pytest.raises(UserError, match="JPEG quality must be <= 100, got 101"):
        plan_recording(RecordRequest(out=tmp_path / "d", head=head, params={"jpeg_quality": 101}))
    with pytest.raises(UserError, match="needs a head"):
        plan_recording(RecordRequest(out=tmp_path / "d"))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="is not empty"):
        plan_recording(RecordRequest(out=tmp_path / "full", head=head))


def test_record_then_resume_through_the_core(tmp_path, reg, head):
    out = aborted(tmp_path, reg, head)
    cam2 = images(tmp_path / "c2", 100)
    req = RecordRequest(out=out, resume=True, camera=cam2, transport="null",
                        params={"random_frames": 1})  # equal to the stored value: fine
    with prepare_recording(req, reg=reg) as prep:
        s = prep.summary()
        assert s["resuming"] and s["rows_done"] == 10 and s["to_go"] == s["total"] - 10 == 26
        assert s["settle"] == 0.0 and s["head"] == "alab-android"
        assert len(prep.warnings) == 1 and prep.warnings[0].startswith(f"resuming with camera {cam2!r}")
        assert prep.run().status == "complete"
    sessions = json.loads((out / "dataset.json").read_text())["sessions"]
    assert [x["status"] for x in sessions] == ["aborted", "complete"]


def test_resume_refuses_contradicting_parameters_before_touching_the_folder(tmp_path, reg, head):
    out = aborted(tmp_path, reg, head)
    before = (out / "samples.csv").read_bytes(), (out / "dataset.json").read_bytes()
    req = RecordRequest(out=out, resume=True, params={"random_frames": 3, "sampler": "sobol", "settle": 0.5})
    with pytest.raises(UserError) as err:
        prepare_recording(req, reg=reg)
    text = str(err.value)
    assert "random poses 3 (recorded with 1)" in text and "sampler sobol (recorded with uniform)" in text
    assert "settle time 0.5 (recorded with 0)" in text and "--" not in text
    assert ((out / "samples.csv").read_bytes(), (out / "dataset.json").read_bytes()) == before
    stored = RecordSettings.from_meta(json.loads((out / "dataset.json").read_text()))
    assert resume_conflicts(stored, {"random_frames": 1, "image_format": "jpg"}) == []
    assert resume_conflicts(stored, {"image_format": "png"}) == ["image format png (recorded with jpg)"]


def test_resume_refuses_another_head_even_with_the_same_actuators(tmp_path, reg, head):
    out = aborted(tmp_path, reg, head)
    before = (out / "dataset.json").read_bytes()
    renamed = dataclasses.replace(head, name="alab-copy")
    with pytest.raises(UserError, match="head name: recorded 'alab-android', now 'alab-copy'"):
        plan_recording(RecordRequest(out=out, resume=True, head=renamed), reg=reg)
    assert (out / "dataset.json").read_bytes() == before
    with pytest.raises(UserError, match="cannot resume: .* is not a dataset folder"):
        plan_recording(RecordRequest(out=tmp_path / "nothing", resume=True), reg=reg)


def test_the_sim_camera_is_refused_on_another_transport_and_nothing_is_created(tmp_path, reg):
    sim = reg.heads.get("simulated")
    out = tmp_path / "d"
    with pytest.raises(UserError, match="films the simulated head only when it is driven by the `sim` transport"):
        prepare_recording(RecordRequest(out=out, head=sim, camera="sim", transport="null",
                                        params={"random_frames": 1}), reg=reg)
    assert not out.exists()


def test_camera_and_transport_checks_on_stand_ins():
    world = object()
    sim_camera = SimpleNamespace(world=world, describe=lambda: "sim camera")
    check_camera_films_transport(sim_camera, SimpleNamespace(world=world, kind="sim"))
    with pytest.raises(UserError, match="transport is 'null'"):
        check_camera_films_transport(sim_camera, SimpleNamespace(kind="null"))
    check_camera_films_transport(SimpleNamespace(describe=lambda: "webcam 0"), SimpleNamespace(kind="null"))

    meta = {"camera": {"spec": "0", "description": "webcam 0"}, "transport": {"kind": "alab", "description": "x"}}
    same = rig_warnings(meta, "0", SimpleNamespace(describe=lambda: "webcam 0"),
                        SimpleNamespace(kind="alab", describe=lambda: "x"))
    assert same == []
    changed = rig_warnings(meta, "1", SimpleNamespace(describe=lambda: "webcam 1"),
                           SimpleNamespace(kind="null", describe=lambda: "null transport"))
    assert len(changed) == 2
    assert "resuming with camera '1'" in changed[0] and "recorded with camera '0'" in changed[0]
    assert "resuming with transport 'null'" in changed[1] and "recorded with transport 'alab'" in changed[1]
