"""Fault injection for recording (issue 11): racing writers, a crash at every write point of a
recording (torn and empty files), damage a power loss leaves, and stopping a long wait.

The promise under test: a failure loses nothing that was whole, a resume says what it cut and why,
and no second recorder ever deletes or mixes into a dataset it did not make.  Hostile inputs (numbers,
nesting, special files, sizes) are in ``test_hostile_inputs.py``.
"""
from __future__ import annotations

import fcntl
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from faceapp.data.dataset import Dataset, write_meta
from faceapp.data.featurefile import read_features
from faceapp.data.record import Recording, RecordSettings
from faceapp.data.record import folder as folder_mod
from faceapp.data.record import loop as loop_mod
from faceapp.data.record.folder import lock_folder
from faceapp.data.record.writer import line_offsets
from faceapp.data.schedule import ScheduleParams
from faceapp.hardware.transport import NullTransport
from faceapp.plugins import build_registries
from faceapp.util.clock import RealClock, VirtualClock
from faceapp.util.errors import UserError
from helpers import PoseCamera

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def head():
    return build_registries().heads.get("alab-android")


def rig(head, clock=None):
    t = NullTransport(head, clock=clock or VirtualClock())
    return t, PoseCamera(t, truth=True)


def settings(n: int = 1) -> RecordSettings:
    return RecordSettings(schedule=ScheduleParams(random_frames=n, seed=3))


def new_recording(head, out: Path, n: int = 1) -> Recording:
    return Recording.create(out, head, settings(n), camera={"spec": "pose", "kind": "pose"})


def assert_whole(folder: Path, reference: Path | None = None) -> None:
    """A complete dataset whose rows, frames and ground truth agree (and match ``reference``'s rows)."""
    ds = Dataset.open(folder)
    s = ds.samples()
    assert ds.status == "complete"
    assert sorted(p.name for p in ds.frames_dir.iterdir()) == sorted(s.frame.tolist())
    assert all(cv2.imread(str(ds.frames_dir / f)) is not None for f in s.frame)
    truth = read_features(ds.features_path("sim"))
    assert len(truth) == len(s)
    np.testing.assert_allclose(truth.landmarks_2d[:, : len(ds.head), 0], s.values)  # each row's own pose
    if reference is not None:
        r = Dataset.open(reference).samples()
        np.testing.assert_array_equal(s.values, r.values)
        np.testing.assert_array_equal(s.step, r.step)
        np.testing.assert_array_equal(s.index, r.index)
        assert s.frame.tolist() == r.frame.tolist()


# -- racing writers ------------------------------------------------------------------------------------

def test_two_recorders_racing_on_one_new_folder_keep_one_whole_dataset(tmp_path):
    """Five rounds of the benchmark (``benchmarks/race_recorders.py`` runs 20): two real `faceapp
    record` processes released at the same moment on a folder that does not exist yet."""
    sys.path.insert(0, str(REPO / "benchmarks"))
    try:
        from race_recorders import race_once
    finally:
        sys.path.pop(0)
    for _ in range(5):
        result = race_once(tmp_path)
        assert result["problems"] == [], result


class OtherRecorder:
    """Another process's hold on a folder: its lock (a separate open file, as flock sees it)."""

    def __init__(self):
        self.fds: list[int] = []

    def lock(self, folder: Path) -> None:
        self.fds.append(lock_folder(folder))

    def release(self) -> None:
        for fd in self.fds:
            os.close(fd)
        self.fds.clear()


def test_a_folder_another_recorder_made_and_locked_first_is_left_alone(head, tmp_path, monkeypatch):
    """The bug of the issue: the other run made the folder and locked it between our check and our
    mkdir.  We are refused, and the folder (which we did not make) is not deleted."""
    out = tmp_path / "d"
    other = OtherRecorder()
    real = folder_mod.make_folder

    def other_gets_there_first(path: Path) -> bool:
        path.mkdir(parents=True)
        other.lock(path)
        (path / "frames").mkdir()  # the other run has started writing
        return real(path)

    monkeypatch.setattr(loop_mod, "make_folder", other_gets_there_first)
    try:
        with pytest.raises(UserError, match="is being recorded by another faceapp process"):
            new_recording(head, out)
        assert (out / "frames").is_dir() and (out / ".lock").exists()
    finally:
        other.release()


def test_the_loser_never_deletes_a_folder_it_made_once_another_run_holds_it(head, tmp_path, monkeypatch):
    """We made the folder, but the other run locked it before we did: it is theirs now."""
    out = tmp_path / "d"
    other = OtherRecorder()
    real = folder_mod.make_folder

    def other_locks_right_after_our_mkdir(path: Path) -> bool:
        made = real(path)
        other.lock(path)
        return made

    monkeypatch.setattr(loop_mod, "make_folder", other_locks_right_after_our_mkdir)
    try:
        with pytest.raises(UserError, match="is being recorded by another faceapp process"):
            new_recording(head, out)
        assert out.is_dir()
    finally:
        other.release()


def test_a_dataset_another_run_finished_before_we_locked_is_refused_and_intact(head, tmp_path, monkeypatch):
    out = tmp_path / "d"
    real = folder_mod.make_folder

    def other_records_a_whole_dataset_meanwhile(path: Path) -> bool:
        monkeypatch.setattr(loop_mod, "make_folder", real)
        new_recording(head, path).run(*rig(head))
        return False

    monkeypatch.setattr(loop_mod, "make_folder", other_records_a_whole_dataset_meanwhile)
    with pytest.raises(UserError, match="another recorder started on .* just before this one; .* already holds a "
                                        "dataset"):
        new_recording(head, out)
    assert_whole(out)


def test_an_empty_folder_nobody_holds_is_used(head, tmp_path):
    out = tmp_path / "d"
    out.mkdir()
    (out / ".lock").touch()  # left by a run killed while creating: not data
    new_recording(head, out).run(*rig(head))
    assert_whole(out)


def test_a_lock_file_replaced_while_locking_is_not_trusted(tmp_path, monkeypatch):
    """A run that removed its folder (a failed create) unlinks the lock while holding it; a run that
    opened the old lock file just before must not go on with that stale lock."""
    folder = tmp_path / "d"
    folder.mkdir()
    real = fcntl.flock

    def flock_then_replaced(fd, op):
        real(fd, op)
        (folder / ".lock").unlink()
        (folder / ".lock").touch()

    monkeypatch.setattr(fcntl, "flock", flock_then_replaced)
    with pytest.raises(UserError, match="was removed or replaced by another faceapp process"):
        lock_folder(folder)


@pytest.mark.parametrize("pre_existing", [False, True])
def test_a_failed_create_removes_only_what_it_made(head, tmp_path, monkeypatch, pre_existing):
    out = tmp_path / "d"
    if pre_existing:
        out.mkdir()

    def disk_full(*_a, **_k):
        raise OSError(28, "No space left on device", str(out / "dataset.json"))

    monkeypatch.setattr(loop_mod, "write_meta", disk_full)
    with pytest.raises(UserError, match="the disk is full"):
        new_recording(head, out)
    if pre_existing:
        assert out.is_dir() and [p.name for p in out.iterdir()] in ([], [".lock"])
    else:
        assert not out.exists()


def test_a_second_resume_of_a_folder_being_recorded_is_refused(head, tmp_path):
    out = tmp_path / "d"
    rec = new_recording(head, out)
    try:
        with pytest.raises(UserError, match="being recorded by another faceapp process"):
            Recording.resume(out, head)
    finally:
        rec.close()


# -- a crash at every write point ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def reference(head, tmp_path_factory) -> Path:
    """One uninterrupted recording (36 rows, ground truth in features/sim.csv)."""
    out = tmp_path_factory.mktemp("ref") / "d"
    new_recording(head, out).run(*rig(head))
    assert_whole(out)
    return out


def crash_state(reference: Path, dst: Path, rows: int, phase: str) -> Path:
    """The folder as a crash leaves it while row ``rows`` is being written: every row before it
    whole, and row ``rows`` at ``phase`` of its writing order (frame, ground-truth row, sample row)."""
    shutil.copytree(reference, dst)
    meta = json.loads((dst / "dataset.json").read_text())
    meta["status"] = "recording"
    meta["sessions"] = []
    write_meta(dst, meta)
    samples, truth = dst / "samples.csv", dst / "features" / "sim.csv"
    s_off, t_off = line_offsets(samples), line_offsets(truth)
    s_data, t_data = samples.read_bytes(), truth.read_bytes()
    frame = dst / "frames" / f"{rows:06d}.jpg"
    whole_frame = frame.read_bytes()
    for p in (dst / "frames").iterdir():
        if int(p.stem) >= rows:
            p.unlink()
    samples.write_bytes(s_data[: s_off[rows]])
    truth.write_bytes(t_data[: t_off[rows]])
    if phase == "frame empty":
        frame.write_bytes(b"")
    elif phase == "frame torn":
        frame.write_bytes(whole_frame[: len(whole_frame) // 2])
    elif phase == "frame whole":
        frame.write_bytes(whole_frame)
    else:
        frame.write_bytes(whole_frame)
        t_row = t_data[t_off[rows]: t_off[rows + 1]]
        if phase == "truth torn":
            truth.write_bytes(t_data[: t_off[rows]] + t_row[: len(t_row) // 2])
        else:
            truth.write_bytes(t_data[: t_off[rows + 1]])
            if phase == "sample torn":
                s_row = s_data[s_off[rows]: s_off[rows + 1]]
                samples.write_bytes(s_data[: s_off[rows]] + s_row[: len(s_row) // 2])
    return dst


PHASES = ("frame empty", "frame torn", "frame whole", "truth torn", "truth whole", "sample torn")


@pytest.mark.parametrize("rows", [0, 1, 6, 7, 20, 35])
@pytest.mark.parametrize("phase", PHASES)
def test_a_crash_at_any_write_point_resumes_to_the_same_dataset(head, reference, tmp_path, rows, phase):
    folder = crash_state(reference, tmp_path / "d", rows, phase)
    rec = Recording.resume(folder, head)
    assert rec.rows_done == rows  # every whole row kept, the one in flight dropped
    if phase == "sample torn":
        assert any("half-written last row" in n for n in rec.repair_notes)
    if phase in ("frame empty", "frame torn", "frame whole", "truth whole"):
        assert any("in flight at the crash" in n for n in rec.repair_notes)
    rec.run(*rig(head))
    assert_whole(folder, reference)
    assert Dataset.open(folder).meta["sessions"][-1].get("repaired", []) == rec.repair_notes


@pytest.mark.parametrize("state", ["only dataset.json", "frames/ but no samples.csv", "samples.csv empty",
                                   "samples.csv header torn", "sim.csv empty", "sim.csv header torn",
                                   "temporary dataset.json left"])
def test_a_crash_while_the_dataset_is_being_created_resumes(head, reference, tmp_path, state):
    folder = crash_state(reference, tmp_path / "d", 0, "frame whole")
    (folder / "frames" / "000000.jpg").unlink()
    header = (folder / "samples.csv").read_bytes()
    if state == "only dataset.json":
        shutil.rmtree(folder / "frames")
        shutil.rmtree(folder / "features")
        (folder / "samples.csv").unlink()
    elif state == "frames/ but no samples.csv":
        shutil.rmtree(folder / "features")
        (folder / "samples.csv").unlink()
    elif state == "samples.csv empty":
        (folder / "samples.csv").write_bytes(b"")
    elif state == "samples.csv header torn":
        (folder / "samples.csv").write_bytes(header[:25])
    elif state == "sim.csv empty":
        (folder / "features" / "sim.csv").write_bytes(b"")
    elif state == "sim.csv header torn":
        (folder / "features" / "sim.csv").write_bytes(b"frame, face_id, times")
    else:
        (folder / ".dataset.json.k2j3.tmp").write_text('{"format": 1, "sta')
    rec = Recording.resume(folder, head)
    assert rec.rows_done == 0
    rec.run(*rig(head))
    assert_whole(folder, reference)


def test_an_empty_ground_truth_file_is_rebuilt_and_the_cut_is_said(head, reference, tmp_path):
    """Finding 2: resume with an empty features/sim.csv behind 20 recorded rows."""
    folder = crash_state(reference, tmp_path / "d", 20, "frame whole")
    (folder / "features" / "sim.csv").write_bytes(b"")
    rec = Recording.resume(folder, head)
    assert rec.rows_done == 0
    notes = "\n".join(rec.repair_notes)
    assert "features/sim.csv (ground truth) had no complete header" in notes
    assert "holds ground truth for 0 of 20 rows: samples.csv was cut back to 0 rows (20 rows dropped" in notes
    rec.run(*rig(head))
    assert_whole(folder, reference)
    table = read_features(folder / "features" / "sim.csv")  # a header again, so it reads
    assert len(table) == 36


def test_a_missing_ground_truth_file_is_started_again_when_the_dataset_had_one(head, reference, tmp_path):
    folder = crash_state(reference, tmp_path / "d", 20, "frame whole")
    (folder / "features" / "sim.csv").unlink()
    rec = Recording.resume(folder, head)
    assert rec.rows_done == 0 and any("is missing although" in n for n in rec.repair_notes)
    rec.run(*rig(head))
    assert_whole(folder, reference)


def test_a_ground_truth_shorter_than_samples_cuts_samples_and_says_so(head, reference, tmp_path):
    """What a power loss can leave: samples.csv reached the disk further than sim.csv."""
    folder = crash_state(reference, tmp_path / "d", 30, "frame whole")
    truth = folder / "features" / "sim.csv"
    truth.write_bytes(truth.read_bytes()[: line_offsets(truth)[25]])
    rec = Recording.resume(folder, head)
    assert rec.rows_done == 25
    assert any("holds ground truth for 25 of 30 rows" in n and "5 rows dropped" in n for n in rec.repair_notes)
    rec.run(*rig(head))
    assert_whole(folder, reference)


@pytest.mark.parametrize("damage", ["missing", "empty", "cut short"])
def test_a_damaged_frame_in_the_middle_says_how_many_rows_were_cut(head, reference, tmp_path, damage):
    """Finding 3: one frame of an aborted dataset gone: the resume names it and the rows it cut."""
    folder = crash_state(reference, tmp_path / "d", 30, "frame whole")
    frame = folder / "frames" / "000012.jpg"
    if damage == "missing":
        frame.unlink()
    elif damage == "empty":
        frame.write_bytes(b"")
    else:
        frame.write_bytes(frame.read_bytes()[:-100])
    rec = Recording.resume(folder, head)
    assert rec.rows_done == 12
    note = next(n for n in rec.repair_notes if "000012.jpg" in n)
    assert f"frames/000012.jpg is {damage}" in note
    assert "samples.csv was cut back from 30 to 12 rows (18 rows dropped" in note
    rec.run(*rig(head))
    assert_whole(folder, reference)


def test_the_cli_prints_what_a_resume_cut(tmp_path, capsys):
    from faceapp.cli import main

    out = tmp_path / "d"
    assert main(["record", "--head", "simulated", "--random-frames", "1", "--out", str(out), "--quiet"]) == 0
    meta = json.loads((out / "dataset.json").read_text())
    meta["status"] = "aborted"
    write_meta(out, meta)
    (out / "frames" / "000010.jpg").unlink()
    capsys.readouterr()
    assert main(["record", "--out", str(out), "--resume", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "faceapp: warning: frames/000010.jpg is missing: samples.csv was cut back from 36 to 10 rows" in err
    assert "Traceback" not in err
    assert len(Dataset.open(out).samples()) == 36


@pytest.mark.parametrize("bad", ["empty", "torn", "another header", "not a dataset"])
def test_a_damaged_dataset_json_or_samples_header_is_refused_and_nothing_changes(head, reference, tmp_path, bad):
    folder = crash_state(reference, tmp_path / "d", 20, "frame whole")
    if bad == "empty":
        (folder / "dataset.json").write_bytes(b"")
    elif bad == "torn":
        (folder / "dataset.json").write_bytes((folder / "dataset.json").read_bytes()[:300])
    elif bad == "another header":
        data = (folder / "samples.csv").read_bytes()
        (folder / "samples.csv").write_bytes(b"step,kind,index,time,a,b,frame\n" + data.split(b"\n", 1)[1])
    else:
        (folder / "dataset.json").write_text("[1, 2, 3]")
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    with pytest.raises(UserError):
        Recording.resume(folder, head)
    assert {p: p.read_bytes() for p in folder.rglob("*") if p.is_file()} == before


# -- stopping a long wait -------------------------------------------------------------------------------

def test_a_stop_ends_a_long_rate_limit_gap_and_settle_at_once(head, tmp_path):
    """Real clock, one command per 100 s and a 30 s settle: a stop set after 0.3 s ends the run in
    well under a second, with the dataset consistent and marked aborted."""
    slow = head.__class__(**{**head.__dict__, "transport": {**head.transport, "rate_hz": 0.1}})
    t = NullTransport(slow, rate_hz=0.01, clock=RealClock())
    cam = PoseCamera(t)
    cam.clock = VirtualClock()  # frames come at once; only the recorder's waits are real
    rec = Recording.create(tmp_path / "d", slow, RecordSettings(schedule=ScheduleParams(random_frames=1),
                                                                settle=30.0), camera={"spec": "pose"})
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    t0 = time.monotonic()
    res = rec.run(t, cam, stop=stop)
    assert time.monotonic() - t0 < 1.5
    assert res.status == "aborted" and res.reason == "stopped"
    assert len(Dataset.open(tmp_path / "d").samples()) == res.rows


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_sigterm_or_one_ctrl_c_stops_a_record_waiting_out_a_long_rate_gap(tmp_path, sig):
    cam = tmp_path / "cam"
    cam.mkdir()
    for i in range(20):
        cv2.imwrite(str(cam / f"f{i}.png"), np.full((48, 64, 3), i * 10, np.uint8))
    head_file = tmp_path / "slow.toml"
    text = (REPO / "heads" / "faceapp_head_alab" / "head.toml").read_text()
    head_file.write_text(text.replace('name = "alab-android"', 'name = "slow-head"').replace("rate_hz = 30",
                                                                                            "rate_hz = 0.1"))
    out = tmp_path / "d"
    proc = subprocess.Popen([sys.executable, "-m", "faceapp", "record", "--head-file", str(head_file),
                             "--transport", "null", "--camera", str(cam), "--settle", "0", "--random-frames", "1",
                             "--out", str(out), "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:  # the first hold (7 frames) is filmed, then a 10 s gap
        if (out / "samples.csv").exists() and (out / "samples.csv").read_text().count("\n") >= 8:
            break
        time.sleep(0.02)
    time.sleep(0.3)
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert time.monotonic() - t0 < 3.0, err
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "--resume" in err
    ds = Dataset.open(out)
    assert ds.status == "aborted" and len(ds.samples()) == 7
