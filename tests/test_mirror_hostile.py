"""Mirror mode with hostile input (issue 23, findings 6, 7, 8 and 15): a damaged or crafted
``--neutral`` file, OpenFace CSVs with bad timestamps, other faces, missing columns or degenerate
landmarks, out-of-range ``sim-person`` options, a corrupt video, a calibration that never completes.

Every source here is a small file written in ``tmp_path`` (an OpenFace CSV of a simulated person's
ground truth, 90 rows at 25 fps, or a tiny video), mirrored with the tiny model of
:func:`helpers.tiny_mirror_model` on the virtual clock unless a test needs the real one.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from faceapp.data.featurewriter import write_features
from faceapp.hardware.camera import Frame, FrameSource
from faceapp.hardware.rig import open_camera, resolve_head
from faceapp.learn.modelfile import save_model
from faceapp.live.alignment import NeutralFace
from faceapp.live.feed import Feed
from faceapp.live.mirror_job import open_session, run_session
from faceapp.live.mirror_settings import MirrorSettings
from faceapp.live.playback import read_pose_stream
from faceapp.live.smoothing import Ema, OneEuro
from faceapp.util.clock import RealClock
from faceapp.util.errors import UserError
from helpers import tiny_mirror_model

ROOT = Path(__file__).resolve().parents[1]
ROWS = 90


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    est, meta = tiny_mirror_model(60, seed=7)
    return save_model(tmp_path_factory.mktemp("hostile") / "tiny.faceapp", est, meta)


@pytest.fixture(scope="module")
def face_rows(tmp_path_factory):
    """The lines of a clean 90-row OpenFace CSV (header first), 25 fps."""
    cam = open_camera(f"sim-person:identity=1,render=0,neutral=0.5,hold=0.4,frames={ROWS}")
    observations = []
    while (f := cam.read()) is not None:
        o = f.truth
        o.timestamp = 0.04 * f.index
        observations.append(o)
    path = write_features(tmp_path_factory.mktemp("face") / "face.csv", observations)
    return path.read_text().splitlines()


def _csv(tmp_path: Path, lines: list[str], name: str = "face.csv", edit=None, drop: tuple[str, ...] = ()) -> Path:
    """The CSV with ``edit(row_index, {column: text}) -> {column: text}`` applied to each row and the
    columns whose names start with one of ``drop`` left out."""
    header = [c.strip() for c in lines[0].split(",")]
    keep = [j for j, c in enumerate(header) if not c.startswith(drop)] if drop else list(range(len(header)))
    out = [", ".join(header[j] for j in keep)]
    for i, line in enumerate(lines[1:]):
        row = dict(zip(header, (v.strip() for v in line.split(","))))
        if edit is not None:
            row = edit(i, row)
        out.append(", ".join(row[header[j]] for j in keep))
    path = tmp_path / name
    path.write_text("\n".join(out) + "\n")
    return path


def _run(model_file, camera, out=None, **settings):
    s = MirrorSettings.from_values({"calibrate_frames": 10, "alignment": "minmax", **settings})
    session = open_session(model_file, str(camera), s, out=out)
    return session, run_session(session)


def _commands(out: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps, learned actuator commands)`` of a session's mirror.csv."""
    head = resolve_head("simulated")
    lines = (out / "mirror.csv").read_text().splitlines()
    header = lines[0].split(",")
    rows = [dict(zip(header, line.split(","))) for line in lines[1:]]
    t = np.array([float(r["timestamp"]) for r in rows])
    return t, np.array([[float(r[a]) for a in head.learned_names] for r in rows])


def _in_thread(fn, timeout: float):
    """``fn()`` on a daemon thread: ``(finished, result or exception)``; a hang fails instead of
    blocking the test run."""
    box: dict = {}

    def target():
        try:
            box["result"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test
            box["result"] = exc

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(timeout)
    return not th.is_alive(), box.get("result")


# -- 6. --neutral FILE is read as untrusted -------------------------------------------------------------

def _neutral_dict() -> dict:
    rng = np.random.default_rng(3)
    return NeutralFace(rng.normal(0, 30, (68, 3)), np.full(17, 0.5), np.zeros(3), 1.0, 10).to_dict()


@pytest.mark.parametrize("content, why", [
    ("[" * 5000 + "]" * 5000, "nested"),
    ('{"landmarks": [' + "1" * 5000 + "]}", "cannot be read"),
    ("NaN", "the content must be a finite number"),
    ("[1, 2]", "not a neutral face"),
    ({"landmarks": [[1e308, 1e308, 1e308]] * 68}, "beyond"),
    ({"landmarks": [[0.0, 0.0, 0.0]] * 68}, "one point"),
    ({"landmarks": [[5.0, float(i), 1.0] for i in range(68)]}, "one point or on one line"),
    ({"landmarks": "NaN"}, "not a neutral face"),
    ({"pose_r": [1e300, 0, 0]}, "pose_r"),
    ({"aus": [1e9] * 17}, "aus"),
])
def test_hostile_neutral_file_is_refused_naming_it(tmp_path, content, why):
    path = tmp_path / "neutral.json"
    if isinstance(content, dict):
        content = json.dumps({**_neutral_dict(), **content})
    path.write_text(content)
    with pytest.raises(UserError, match=why) as err:
        NeutralFace.load(path)
    assert str(path) in str(err.value) or why == "nested"


def test_neutral_file_json_nan_is_refused_by_field(tmp_path):
    d = _neutral_dict()
    text = json.dumps(d).replace(str(d["landmarks"][3][1]), "NaN", 1)
    (tmp_path / "n.json").write_text(text)
    with pytest.raises(UserError, match=r"landmarks\[3\]\[1\] must be a finite number"):
        NeutralFace.load(tmp_path / "n.json")


def test_neutral_fifo_is_refused_at_once(tmp_path):
    fifo = tmp_path / "neutral.json"
    os.mkfifo(fifo)
    try:
        finished, result = _in_thread(lambda: NeutralFace.load(fifo), timeout=5)
    finally:
        try:  # release a reader blocked on the FIFO (the code before the fix)
            os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass
    assert finished, "reading a FIFO as --neutral blocked"
    assert isinstance(result, UserError) and "not a regular file" in str(result)


def test_cli_refuses_a_degenerate_neutral_before_moving_the_head(model_file, tmp_path, capsys):
    from faceapp.cli import main

    bad = tmp_path / "zeros.json"
    bad.write_text(json.dumps({**_neutral_dict(), "landmarks": [[0, 0, 0]] * 68}))
    code = main(["mirror", "--model", str(model_file), "--camera", "sim-person:render=0,neutral=0.5",
                 "--frames", "20", "--alignment", "displacement", "--neutral", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code != 0 and str(bad) in err and "Traceback" not in err
    assert not (tmp_path / "o" / "mirror.csv").exists()


# -- 7. bad timestamps do not freeze the head; mirror.csv always plays -------------------------------------

def _timestamps(kind):
    def edit(i, row):
        if kind == "nan":
            row["timestamp"] = "nan" if i == 40 else row["timestamp"]
        elif kind == "constant":
            row["timestamp"] = "0"
        elif kind == "backwards":
            row["timestamp"] = f"{3.6 - 0.04 * i:.2f}"
        return row
    return edit


@pytest.mark.parametrize("kind", ["nan", "missing", "constant", "backwards"])
def test_bad_timestamps_do_not_freeze_the_head(model_file, face_rows, tmp_path, kind):
    csv = _csv(tmp_path, face_rows, edit=_timestamps(kind), drop=("timestamp",) if kind == "missing" else ())
    _, summary = _run(model_file, csv, out=tmp_path / "out")
    assert summary["frames"] == ROWS and summary["ended"] == "source ended"
    t, cmd = _commands(tmp_path / "out")
    assert np.isfinite(cmd).all()
    late = cmd[50:]
    assert len(np.unique(late.round(1), axis=0)) > 30, "the head froze on one pose"
    assert any("timestamp" in w for w in summary["warnings"]), summary["warnings"]
    assert np.isfinite(t).all() and (np.diff(t) > 0).all()
    stream = read_pose_stream(tmp_path / "out" / "mirror.csv", resolve_head("simulated"))   # plays
    assert len(stream.times) == ROWS


@pytest.mark.parametrize("make", [Ema, OneEuro])
def test_smoothers_recover_from_non_finite_times_and_values(make):
    f = make()
    for i in range(10):
        f(np.array([100.0, 50.0]), i / 30)
    f(np.array([100.0, 50.0]), float("nan"))          # a NaN time: starts afresh, never poisons
    f(np.array([np.nan, 50.0]), 11 / 30)               # a NaN value: that actuator has no past
    out = [f(np.array([200.0, 50.0]), (12 + i) / 30) for i in range(30)]
    assert np.isfinite(out).all()
    assert out[-1][0] > 190 and out[-1][1] == pytest.approx(50.0)
    f(np.array([0.0, 0.0]), 100.0)
    back = f(np.array([80.0, 80.0]), 1.0)              # time went backwards: starts afresh
    assert np.allclose(back, [80.0, 80.0])


# -- 8. huge timestamps, unbounded parameters, stoppable waits ----------------------------------------------

@pytest.mark.parametrize("value, clock", [("inf", "virtual"), ("1e12", "virtual"), ("1e12", "real"),
                                          ("3e5", "real")])
def test_huge_timestamps_end_on_both_clocks(model_file, face_rows, tmp_path, value, clock):
    csv = _csv(tmp_path, face_rows, edit=lambda i, row: {**row, "timestamp": value if i == 5 else row["timestamp"]})
    finished, result = _in_thread(lambda: _run(model_file, csv, frames=12, clock=clock)[1], timeout=60)
    assert finished, f"a timestamp of {value} hung the {clock} clock"
    assert isinstance(result, dict), result
    assert result["frames"] == 12 and result["ended"] == "frames"
    assert any("line 7" in w and "timestamp" in w for w in result["warnings"]), result["warnings"]


@pytest.mark.parametrize("spec, option", [
    ("sim-person:fps=0.0000001", "fps"), ("sim-person:fps=1e-300", "fps"), ("sim-person:fps=1e6", "fps"),
    ("sim-person:hold=1e-9,neutral=0", "hold"), ("sim-person:neutral=1e300", "neutral"),
    ("sim-person:neutral_ratio=3", "neutral_ratio"), ("sim:fps=0.0000001", "fps"),
])
def test_simulated_camera_parameters_are_bounded(spec, option):
    finished, result = _in_thread(lambda: open_camera(spec).read(), timeout=20)
    assert finished and isinstance(result, UserError), result
    assert f"{option}" in str(result) and spec in str(result)


class _TwoFrames(FrameSource):
    """A recording whose second frame is due 3000 s after the first (a plausible, long gap)."""

    frame_count = 2

    def __init__(self):
        self.i = 0

    def read(self):
        if self.i >= 2:
            return None
        self.i += 1
        return Frame(np.zeros((2, 2, 3), np.uint8), t=3000.0 * (self.i - 1), index=self.i - 1)


def test_a_long_wait_of_the_feed_ends_when_stopped():
    stop = threading.Event()
    feed = Feed(_TwoFrames(), RealClock(), stop=stop).start()
    assert feed.next().index == 0
    threading.Timer(0.2, stop.set).start()
    t0 = time.monotonic()
    feed.next()
    assert time.monotonic() - t0 < 5.0
    feed.close()


def test_sigterm_during_a_long_wait_ends_the_mirror(model_file, face_rows, tmp_path):
    csv = _csv(tmp_path, face_rows, edit=lambda i, row: {**row, "timestamp": str(3000 + 0.04 * i) if i >= 20
                                                          else row["timestamp"]})
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(ROOT / p) for p in ("", "plugins", "heads"))}
    out_dir = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "faceapp", "mirror", "--model", str(model_file), "--camera",
                             str(csv), "--clock", "real", "--calibrate-frames", "5", "--quiet", "--out", str(out_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)

    def rows_written() -> int:
        files = list(tmp_path.rglob("mirror.csv"))
        return max((len(f.read_text().splitlines()) - 1 for f in files), default=0)

    # mirroring has begun and the rows stopped coming: the feed waits for row 21's far timestamp (how
    # many rows come first depends on the load: a late row is skipped on the real clock).  Not a
    # fixed sleep: on a loaded machine the start-up alone took longer than one, and SIGTERM came
    # before the handler was installed
    deadline, last, still_since = time.monotonic() + 120, -1, time.monotonic()
    while proc.poll() is None and time.monotonic() < deadline:
        n = rows_written()
        if n != last:
            last, still_since = n, time.monotonic()
        elif n > 0 and time.monotonic() - still_since > 1.0:
            break
        time.sleep(0.1)
    if proc.poll() is not None or last <= 0:
        proc.kill()
        proc.communicate()
        pytest.fail("the mirror never reached the far timestamp")
    proc.terminate()
    try:
        out, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail("SIGTERM did not end a mirror waiting for a far timestamp")
    assert proc.returncode == 130, err
    assert out.startswith("stopped")


# -- 15. calibration, columns, faces, corrupt videos, degenerate landmarks -------------------------------

def test_calibration_that_never_completes_says_so(model_file, tmp_path, capsys):
    from faceapp.cli import main

    code = main(["mirror", "--model", str(model_file), "--camera", "sim-person:render=0,neutral=0.5,frames=20",
                 "--calibrate-frames", "60", "--json"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert summary["calibrated"] is False and summary["frames_mirrored"] == 0
    assert "calibration did not complete" in captured.err and "20 of the 60" in captured.err
    assert code == 1


def test_missing_3d_landmark_columns_are_refused_before_any_frame(model_file, face_rows, tmp_path):
    csv = _csv(tmp_path, face_rows, drop=("X_", "Y_", "Z_"))
    with pytest.raises(UserError, match=r"missing column\(s\) X_0"):
        open_session(model_file, str(csv), MirrorSettings.from_values({"alignment": "minmax"}))


def test_a_face_id_switch_is_a_new_person(model_file, face_rows, tmp_path):
    csv = _csv(tmp_path, face_rows, edit=lambda i, row: {**row, "face_id": "1" if i >= 45 else "0"})
    _, summary = _run(model_file, csv, out=tmp_path / "out")
    assert summary["frames"] == ROWS and summary["calibrations"] == 2
    assert any("line 47" in w and "face_id changes from 0 to 1" in w for w in summary["warnings"])
    _, cmd = _commands(tmp_path / "out")
    assert len(np.unique(cmd[60:].round(1), axis=0)) > 10     # mirroring the new person


def test_other_faces_in_the_same_frames_are_left_out(model_file, face_rows, tmp_path):
    lines = list(face_rows)
    header = [c.strip() for c in lines[0].split(",")]
    j = header.index("face_id")
    twins = []
    for line in lines[1:]:
        twins.append(line)
        f = line.split(", ")
        f[j] = "1"
        twins.append(", ".join(f))
    csv = _csv(tmp_path, [lines[0], *twins])
    _, summary = _run(model_file, csv)
    assert summary["frames"] == ROWS and summary["calibrations"] == 1
    assert any("90 row(s) of other faces" in w for w in summary["warnings"]), summary["warnings"]


def test_corrupt_video_is_a_source_failure_naming_the_frame(model_file, tmp_path):
    cv2 = pytest.importorskip("cv2")
    path = tmp_path / "face.mp4"
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25, (64, 48))
    rng = np.random.default_rng(0)
    for _ in range(70):
        w.write(rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    w.release()
    data = bytearray(path.read_bytes())
    third = len(data) // 3
    data[third:2 * third] = bytes(third)                      # the middle third overwritten
    path.write_bytes(bytes(data))
    _, summary = _run(model_file, path, extractor="dlib68")    # pixels: the model's `sim` reads truth only
    assert summary["ended"] == "source failed", summary
    assert str(path.name) in summary["error"] and "read error at frame" in summary["error"]
    assert "of 70" in summary["error"] and summary["frames"] < 70


def test_degenerate_landmarks_are_frames_without_a_face(model_file, face_rows, tmp_path):
    def flatten(i, row):
        if i >= 40:
            for c in row:
                if c[:2] in ("x_", "y_", "X_", "Y_", "Z_"):
                    row[c] = "7.0"
        return row

    csv = _csv(tmp_path, face_rows, edit=flatten)
    _, summary = _run(model_file, csv, out=tmp_path / "out", hold=0.2)
    assert summary["frames"] == ROWS and summary["frames_with_face"] == 40
    assert any("not usable" in w for w in summary["warnings"])
    _, cmd = _commands(tmp_path / "out")
    head = resolve_head("simulated")
    neutral = head.neutral[[head.index(a) for a in head.learned_names]]
    assert np.allclose(cmd[60:], neutral)                    # eased to neutral, no strong expression
