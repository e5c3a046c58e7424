"""The recorder on any Transport + FrameSource: here a NullTransport on a VirtualClock and a camera
whose real pixels show the pose the transport last sent (with an optional stale-frame buffer)."""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from faceapp.util.clock import VirtualClock
from faceapp.data.dataset import Dataset
from faceapp.util.errors import UserError
from faceapp.data.featurefile import read_features
from faceapp.data.observation import Observation
from faceapp.plugins import build_registries
from faceapp.data.record import Recording, RecordSettings
from faceapp.data.schedule import ScheduleParams, make_schedule
from faceapp.hardware.transport import NullTransport
from helpers import BAND, PoseCamera





def filmed_values(path: Path, n: int) -> np.ndarray:
    img = cv2.imread(str(path))
    return np.array([img[:, i * BAND + 4: (i + 1) * BAND - 4].mean() for i in range(n)])


@pytest.fixture(scope="module")
def head():
    return build_registries().heads.get("alab-android")


def rig(head, **cam):
    t = NullTransport(head, clock=VirtualClock())
    return t, PoseCamera(t, **cam)


def settings(n=4, **kw):
    return RecordSettings(schedule=ScheduleParams(random_frames=n, seed=kw.pop("seed", 0)), **kw)


def record(head, out, n=4, cam=None, **kw):
    t, c = rig(head, **(cam or {}))
    rec = Recording.create(out, head, settings(n, **kw), camera={"spec": "pose"})
    return rec.run(t, c), c


def digest(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_complete_dataset_matches_schedule(head, tmp_path):
    out = tmp_path / "d"
    res, _ = record(head, out, n=4)
    assert res.status == "complete" and res.rows == res.total == 4 * 36
    ds = Dataset.open(out)
    s = ds.samples()
    sched = make_schedule(head, ScheduleParams(random_frames=4))
    assert len(s) == sched.total_frames
    assert (s.kind == "neutral").sum() == 12 * 7 and (s.kind == "random").sum() == 4 * 7
    assert (s.kind == "interp").sum() == 32
    expected = np.repeat(sched.values, [st.frames for st in sched.steps], axis=0)
    np.testing.assert_array_equal(s.values, expected)
    assert sorted(p.name for p in ds.frames_dir.iterdir()) == sorted(s.frame.tolist())
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["status"] == "complete" and meta["format"] == 1 and meta["seed"] == 0
    assert meta["counts"]["rows"] == len(s) and meta["counts"]["holds_done"] == {"neutral": 12, "random": 4}
    assert meta["protocol"]["hold_frames"] == 7 and meta["protocol"]["settle"] == 0.25
    assert meta["app"]["version"] and meta["head"]["head"]["name"] == "alab-android"
    assert ds.head.names == head.names
    # the virtual clock advanced by the settle time of every step plus one camera frame per row,
    # plus the ramps the safety stage makes of the steps between poses (at most one transport
    # interval per max_speed step of the largest move)
    base = len(sched) * 0.25 + len(s) / 30.0
    ramp = len(sched) * np.ceil(np.max(np.abs(np.diff(sched.values, axis=0)) / np.asarray(head.safety.max_speed), initial=0)
                                * 30.0) / 30.0
    assert base <= res.head_seconds <= base + ramp + 1e-9
    assert np.all(np.diff(s.time) > 0)


def test_flush_defeats_stale_frames(head, tmp_path):
    """With a 4-frame stale buffer the frames still show the commanded pose, because the recorder
    flushes after settling; a camera that ignores flush shows the previous pose (control)."""
    for honour, should_match in [(True, True), (False, False)]:
        out = tmp_path / f"d{honour}"
        record(head, out, n=3, cam={"stale": 4, "honour_flush": honour}, jpeg_quality=95, neutral_jpeg_quality=95,
               interp_frames="full")
        ds = Dataset.open(out)
        s = ds.samples()
        filmed = np.array([filmed_values(ds.frame_path(f), len(head)) for f in s.frame])
        err = np.abs(filmed - s.values).max(axis=1)
        if should_match:
            assert err.max() <= 3  # JPEG q95 on flat bands
        else:
            assert err.max() > 50


def test_ground_truth_goes_to_features_sim_csv(head, tmp_path):
    out = tmp_path / "d"
    record(head, out, n=2, cam={"truth": True, "stale": 2})
    ds = Dataset.open(out)
    assert ds.feature_extractors() == ["sim"]
    table = read_features(ds.features_path("sim"))
    s = ds.samples()
    assert len(table) == len(s)
    np.testing.assert_array_equal(table.frame, np.arange(1, len(s) + 1))
    np.testing.assert_allclose(table.timestamp, s.time, atol=1e-3)
    np.testing.assert_allclose(table.landmarks_2d[:, : len(head), 0], s.values)
    assert ds.meta["ground_truth"] == "features/sim.csv"


def test_png_frames_are_lossless(head, tmp_path):
    out = tmp_path / "d"
    record(head, out, n=1, image_format="png", interp_frames="full")   # the lossless option: every frame whole
    ds = Dataset.open(out)
    s = ds.samples()
    assert s.frame[0].endswith(".png")
    for r in (0, len(s) // 2, len(s) - 1):
        np.testing.assert_array_equal(filmed_values(ds.frame_path(s.frame[r]), len(head)), s.values[r])


def test_default_frames_random_holds_finer_interpolation_as_previews(head, tmp_path):
    """The default footprint (docs/PERFORMANCE.md): random holds at JPEG quality 75, neutral holds at
    40, interpolation frames as quarter-size previews, which extraction skips."""
    out = tmp_path / "d"
    record(head, out, n=1)
    ds = Dataset.open(out)
    s = ds.samples()
    assert ds.meta["frames"] == {"format": "jpg", "jpeg_quality": 75, "neutral_jpeg_quality": 40, "interp": "preview"}
    shape = {k: cv2.imread(str(ds.frame_path(s.frame[s.rows(k)[0]]))).shape for k in ("random", "neutral", "interp")}
    assert shape["random"] == shape["neutral"] and shape["interp"][:2] == (shape["random"][0] // 4, shape["random"][1] // 4)
    size = {k: np.mean([ds.frame_path(f).stat().st_size for f in s.frame[s.rows(k)]]) for k in ("random", "neutral")}
    assert size["random"] > size["neutral"]      # the frames the models learn from are kept finer
    r = s.rows("random")[0]
    assert np.abs(filmed_values(ds.frame_path(s.frame[r]), len(head)) - s.values[r]).max() <= 6
    from faceapp.features.extraction import _frame_paths

    paths = _frame_paths(ds)
    assert [p is None for p in paths] == [k == "interp" for k in s.kind]


def test_interp_frames_none_keeps_rows_without_files_and_resumes(head, tmp_path):
    """``--interp-frames none`` (the demo's choice): interpolation rows keep their values and time
    but no frame file; holds are filmed as before; a resume stopped inside the interpolation
    continues to the same dataset as an uninterrupted run; extraction skips those rows."""
    import threading

    from faceapp.features.extraction import _frame_paths

    full = tmp_path / "full"
    record(head, full, n=3, seed=5, interp_frames="none")
    ds = Dataset.open(full)
    s = ds.samples()
    assert ds.meta["frames"]["interp"] == "none"
    interp = s.kind == "interp"
    assert interp.any() and all(f == "" for f in s.frame[interp]) and all(f for f in s.frame[~interp])
    files = sorted(p.name for p in (full / "frames").iterdir())
    assert files == sorted(s.frame[~interp].tolist())
    r = s.rows("random")[0]
    np.testing.assert_array_equal(filmed_values(ds.frame_path(s.frame[r]), len(head)), s.values[r])
    assert [p is None for p in _frame_paths(ds)] == interp.tolist()

    part = tmp_path / "part"
    t, c = rig(head)
    rec = Recording.create(part, head, settings(3, seed=5, interp_frames="none"), camera={"spec": "pose"})
    first_interp = int(np.flatnonzero(interp)[0])
    stop = threading.Event()
    res = rec.run(t, c, stop=stop, on_progress=lambda done, total: stop.set() if done > first_interp else None)
    assert res.status == "aborted" and res.rows < res.total
    rec2 = Recording.resume(part, head)
    assert rec2.rows_done == res.rows
    assert rec2.run(*rig(head)).status == "complete"
    b = Dataset.open(part).samples()
    assert b.frame.tolist() == s.frame.tolist()
    np.testing.assert_array_equal(b.values, s.values)
    assert sorted(p.name for p in (part / "frames").iterdir()) == files


def test_stop_then_resume_equals_uninterrupted(head, tmp_path):
    full = tmp_path / "full"
    record(head, full, n=3, seed=7)

    part = tmp_path / "part"
    t, c = rig(head)
    rec = Recording.create(part, head, settings(3, seed=7), camera={"spec": "pose"})
    import threading

    stop = threading.Event()
    res = rec.run(t, c, stop=stop, on_progress=lambda done, total: stop.set() if done >= 40 else None)
    assert res.status == "aborted" and 40 <= res.rows < res.total
    assert Dataset.open(part).status == "aborted"
    assert len(Dataset.open(part).samples()) == res.rows
    # the aborted dataset is consistent: every row has its frame, no extra frames
    assert len(list((part / "frames").iterdir())) == res.rows

    t2, c2 = rig(head)
    rec2 = Recording.resume(part, head)
    assert rec2.rows_done == res.rows
    res2 = rec2.run(t2, c2)
    assert res2.status == "complete"
    a, b = Dataset.open(full).samples(), Dataset.open(part).samples()
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.step, b.step)
    np.testing.assert_array_equal(a.index, b.index)
    assert a.frame.tolist() == b.frame.tolist()
    assert len(list((part / "frames").iterdir())) == len(b)
    assert [x["status"] for x in Dataset.open(part).meta["sessions"]] == ["aborted", "complete"]


def test_resume_inside_a_hold_repairs_a_torn_row(head, tmp_path):
    """A crash mid-hold with a half-written last row and an orphan frame: resume cuts the row,
    deletes the orphan and re-films the rest of the hold after sending and settling again."""
    out = tmp_path / "d"
    t, c = rig(head, fail_at=10)  # row 10 is inside the second neutral hold (rows 7..13)
    rec = Recording.create(out, head, settings(2), camera={"spec": "pose"})
    with pytest.raises(RuntimeError):
        rec.run(t, c)
    assert len(Dataset.open(out).samples()) == 10
    with open(out / "samples.csv", "a") as fh:
        fh.write("1,neutral,3,0.9,0,12")  # torn row
    (out / "frames" / "000010.jpg").write_bytes(b"half a jpeg")
    (out / "frames" / "000011.jpg").write_bytes(b"orphan")
    rec2 = Recording.resume(out, head)
    assert rec2.rows_done == 10
    assert not (out / "frames" / "000011.jpg").exists()
    t2, c2 = rig(head)
    rec2.run(t2, c2)
    s = Dataset.open(out).samples()
    assert len(s) == make_schedule(head, ScheduleParams(random_frames=2)).total_frames
    assert s.index[10] == 3 and s.step[10] == 1
    assert cv2.imread(str(out / "frames" / "000010.jpg")) is not None
    assert t2.writes >= 1 and c2.reads == len(s) - 10  # sent the hold's pose again, filmed only the rest


def test_resume_refuses_a_dataset_that_does_not_match(head, tmp_path):
    out = tmp_path / "d"
    t, c = rig(head, fail_at=30)
    with pytest.raises(RuntimeError):
        Recording.create(out, head, settings(2), camera={"spec": "pose"}).run(t, c)
    text = (out / "samples.csv").read_text().splitlines()
    cells = text[5].split(",")
    cells[4] = "99"
    text[5] = ",".join(cells)
    (out / "samples.csv").write_text("\n".join(text) + "\n")
    # row 4 lies inside the first neutral hold: refused as a hold that is not one pose
    with pytest.raises(UserError, match=r"line 6: step 0 has another kind or other commanded values"):
        Recording.resume(out, head)
    other = head.__class__(**{**head.__dict__, "actuators": (head.actuators[0].__class__(
        **{**head.actuators[0].__dict__, "max": 200}),) + head.actuators[1:]})
    with pytest.raises(UserError, match="upper_eyelid_down.max: recorded 255.0, now 200"):
        Recording.resume(out, other)


def test_resume_of_a_complete_dataset_is_refused(head, tmp_path):
    out = tmp_path / "d"
    record(head, out, n=1)
    with pytest.raises(UserError, match="already complete"):
        Recording.resume(out, head)


def test_existing_dataset_is_refused_and_untouched(head, tmp_path):
    out = tmp_path / "d"
    record(head, out, n=1)
    before = digest(out)
    with pytest.raises(UserError, match=r"already holds a dataset \(status complete\).*Resume it"):
        Recording.create(out, head, settings(1), camera={"spec": "pose"})
    assert digest(out) == before
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="is not empty"):
        Recording.create(other, head, settings(1), camera={"spec": "pose"})
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    with pytest.raises(UserError, match="not a folder"):
        Recording.create(other / "notes.txt", head, settings(1), camera={"spec": "pose"})


def test_unwritable_place_is_a_clear_error(head, tmp_path):
    # Tests run as root, which ignores permission bits; /proc refuses new entries even to root,
    # and a path through a regular file fails with ENOTDIR.  Nothing may be created.
    with pytest.raises(UserError, match=r"cannot write .*faceapp-test"):
        Recording.create("/proc/faceapp-test/d", head, settings(1), camera={"spec": "pose"})
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(UserError, match="not a folder"):
        Recording.create(blocker / "d", head, settings(1), camera={"spec": "pose"})
    assert blocker.read_text() == "x"


def test_camera_running_dry_leaves_an_aborted_resumable_dataset(head, tmp_path):
    class Short(PoseCamera):
        def read(self):
            return None if self.reads >= 20 else super().read()

    out = tmp_path / "d"
    t = NullTransport(head, clock=VirtualClock())
    rec = Recording.create(out, head, settings(1), camera={"spec": "pose"})
    with pytest.raises(UserError, match="ran out of frames at row 20"):
        rec.run(t, Short(t))
    ds = Dataset.open(out)
    assert ds.status == "aborted" and len(ds.samples()) == 20
    assert Recording.resume(out, head).rows_done == 20


def test_one_writer_per_dataset(head, tmp_path):
    out = tmp_path / "d"
    t, c = rig(head, fail_at=5)
    with pytest.raises(RuntimeError):
        Recording.create(out, head, settings(1), camera={"spec": "pose"}).run(t, c)
    first = Recording.resume(out, head)  # holds the folder until it runs or is closed
    before = (out / "samples.csv").read_bytes()
    with pytest.raises(UserError, match="being recorded by another faceapp process"):
        Recording.resume(out, head)
    assert (out / "samples.csv").read_bytes() == before
    first.close()
    Recording.resume(out, head).close()


def test_truth_rows_are_exactly_what_featurefile_writes():
    import dataclasses

    from faceapp.data.featurefile import FeatureTable
    from faceapp.data.featurewriter import format_rows
    from faceapp.data.record import round_truth, truth_line

    rng = np.random.default_rng(4)
    ok = Observation(success=True, confidence=0.93, landmarks_2d=rng.normal(300, 50, (68, 2)),
                     landmarks_3d=rng.normal(0, 30, (68, 3)), pose_t=rng.normal(0, 5, 3),
                     pose_r=rng.normal(0, 0.1, 3), aus=rng.uniform(0, 5, 17))
    for obs in (ok, Observation.failed()):
        want = format_rows(FeatureTable.from_observations(
            [dataclasses.replace(round_truth(obs), timestamp=1.25)], start_frame=42))
        assert truth_line(obs, 42, 1.25).decode() == want


# -- `faceapp record --resume` with another head / camera / transport; the sim camera on another transport --

def _images(folder: Path, n: int) -> Path:
    folder.mkdir()
    for i in range(n):
        cv2.imwrite(str(folder / f"f{i:03d}.png"), np.full((24, 32, 3), i % 256, np.uint8))
    return folder


def _aborted_sim_dataset(tmp_path: Path, capsys) -> Path:
    """A dataset of the simulated head on the null transport, aborted when its 10-image camera runs out."""
    from faceapp.cli import main

    out = tmp_path / "d"
    cam = _images(tmp_path / "c1", 10)
    assert main(["record", "--head", "simulated", "--transport", "null", "--camera", str(cam), "--out", str(out),
                 "--random-frames", "2", "--settle", "0", "--quiet"]) == 2
    assert json.loads((out / "dataset.json").read_text())["status"] == "aborted"
    capsys.readouterr()
    return out


def test_cli_resume_refuses_another_head_even_with_the_same_actuators(tmp_path, capsys):
    from faceapp.cli import main

    out = _aborted_sim_dataset(tmp_path, capsys)
    before = (out / "dataset.json").read_text()
    cam = _images(tmp_path / "c2", 100)
    assert main(["record", "--head", "alab-android", "--transport", "null", "--camera", str(cam),
                 "--out", str(out), "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "head name: recorded 'simulated', now 'alab-android'" in err
    assert (out / "dataset.json").read_text() == before


def test_resume_refuses_a_head_whose_channels_differ(head, tmp_path):
    out = tmp_path / "d"
    t, c = rig(head, fail_at=30)
    with pytest.raises(RuntimeError):
        Recording.create(out, head, settings(2), camera={"spec": "pose"}).run(t, c)
    a0, a1 = head.actuators[:2]
    swapped = (a0.__class__(**{**a0.__dict__, "channel": a1.channel}),
               a1.__class__(**{**a1.__dict__, "channel": a0.channel}))
    other = head.__class__(**{**head.__dict__, "actuators": swapped + head.actuators[2:]})
    with pytest.raises(UserError, match=r"upper_eyelid_down\.channel: recorded 0, now 1"):
        Recording.resume(out, other)


def test_cli_resume_warns_about_another_camera_and_transport(tmp_path, capsys):
    from faceapp.cli import main

    out = _aborted_sim_dataset(tmp_path, capsys)
    cam = _images(tmp_path / "c2", 100)
    assert main(["record", "--camera", str(cam), "--out", str(out), "--resume", "--quiet"]) == 0  # sim transport
    err = capsys.readouterr().err
    assert f"warning: resuming with camera {str(cam)!r}" in err and "recorded with camera" in err
    assert "warning: resuming with transport 'sim'" in err and "recorded with transport 'null'" in err
    sessions = json.loads((out / "dataset.json").read_text())["sessions"]
    assert [s["transport"].split()[0] for s in sessions] == ["null", "sim"]
    assert sessions[1]["camera"].endswith("c2")


def test_cli_refuses_the_sim_camera_on_another_transport(tmp_path, capsys):
    from faceapp.cli import main

    out = tmp_path / "d"
    assert main(["record", "--head", "simulated", "--transport", "null", "--camera", "sim", "--out", str(out),
                 "--random-frames", "2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "films the simulated head only when it is driven by the `sim` transport" in err
    assert not out.exists()
