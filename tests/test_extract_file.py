"""The core of ``faceapp extract-file``: :func:`faceapp.features.inputs.extract_file` on an image, a
video and a feature CSV, with progress, stop and the output file; and the stop flag of
:func:`faceapp.features.extraction.extract_dataset`."""
from __future__ import annotations

import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from faceapp.data.featurefile import FeatureTable, read_features
from faceapp.features.inputs import extract_file
from faceapp.plugins import registries
from faceapp.util.errors import UserError

N_FRAMES = 5


@pytest.fixture(scope="module")
def sim_frames() -> list[np.ndarray]:
    """Frames of the simulated camera at a few poses (the jaw opening more each frame)."""
    reg = registries()
    head = reg.heads.get("simulated")
    transport = reg.transports.get("sim").open(head)
    cam = reg.frame_sources.get("sim").open("sim", head=head, transport=transport)
    frames = []
    try:
        for i in range(N_FRAMES):
            values = head.neutral.astype(float).copy()
            values[head.index("jaw_down")] = 50.0 * i
            transport.send_now(values)
            transport.clock.sleep(head.settle)
            cam.flush()
            frames.append(cam.read().image)
    finally:
        cam.close()
        transport.close()
    return frames


@pytest.fixture(scope="module")
def media(sim_frames, tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("media")
    image = folder / "face.png"
    cv2.imwrite(str(image), sim_frames[0])
    video = folder / "clip.avi"
    h, w = sim_frames[0].shape[:2]
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (w, h))
    for f in sim_frames:
        vw.write(f)
    vw.release()
    return {"image": image, "video": video}


def test_one_image(media, tmp_path):
    out = tmp_path / "one.csv"
    res = extract_file(media["image"], "dlib68", out=out)
    assert (res.type, res.frames, res.frames_with_face, res.stopped) == ("image", 1, 1, False)
    assert res.groups == ["pose", "landmarks_2d", "landmarks_3d", "aus"]
    assert res.aus_are_estimates and res.extractor_note       # dlib68's AUs come from geometry
    assert res.out == str(out) and len(read_features(out)) == 1
    doc = res.to_dict()
    assert doc["input"] == str(media["image"]) and doc["aus_note"] == res.extractor_note


def test_video_reports_progress_and_timestamps(media, tmp_path):
    calls: list[tuple[int, int]] = []
    res = extract_file(media["video"], "dlib68", out=tmp_path / "v.csv",
                       on_progress=lambda done, total: calls.append((done, total)))
    assert (res.type, res.frames, res.frames_with_face) == ("video", N_FRAMES, N_FRAMES)
    assert calls == [(i, N_FRAMES) for i in range(1, N_FRAMES + 1)]
    assert [o.timestamp for o in res.features] == pytest.approx([i / 10 for i in range(N_FRAMES)])
    table = read_features(tmp_path / "v.csv")
    np.testing.assert_array_equal(table.frame, np.arange(1, N_FRAMES + 1))
    # The jaw opens frame by frame: the chin (landmark 8) moves down in the picture.
    chin_y = table.landmarks_2d[:, 8, 1]
    assert chin_y[-1] > chin_y[0] + 5


def test_stop_returns_the_frames_so_far_and_writes_nothing(media, tmp_path):
    stop = threading.Event()

    def progress(done: int, total: int) -> None:
        if done == 2:
            stop.set()

    out = tmp_path / "never.csv"
    res = extract_file(media["video"], "dlib68", out=out, on_progress=progress, stop=stop)
    assert res.stopped and res.frames == 2 and res.out is None
    assert not out.exists()
    assert res.to_dict()["stopped"] is True


def test_a_feature_csv_is_read_with_openface_and_written_back_unchanged(media, tmp_path):
    first = tmp_path / "first.csv"
    extract_file(media["video"], "dlib68", out=first)
    again = tmp_path / "again.csv"
    res = extract_file(first, "openface", out=again)
    assert res.type == "csv" and isinstance(res.features, FeatureTable)
    assert res.frames == N_FRAMES and not res.aus_are_estimates
    assert again.read_bytes() == first.read_bytes()
    with pytest.raises(UserError, match="only the openface extractor reads feature CSV files"):
        extract_file(first, "dlib68")


def test_refusals_come_before_any_work(media, tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        extract_file(tmp_path / "missing.png", "dlib68")
    with pytest.raises(UserError, match="is the input file"):
        extract_file(media["image"], "dlib68", out=media["image"], overwrite=True)
    existing = tmp_path / "kept.csv"
    existing.write_text("keep me")
    with pytest.raises(UserError, match="already exists"):
        extract_file(media["image"], "dlib68", out=existing)
    assert existing.read_text() == "keep me"
    with pytest.raises(UserError, match="unknown extractor 'nosuch'"):
        extract_file(media["image"], "nosuch")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UserError, match="holds no images"):
        extract_file(empty, "dlib68")


def test_extract_dataset_stops_and_resumes(tmp_path):
    """A stopped dataset extraction keeps every row it did; the next run continues after them."""
    from helpers import make_dataset as _make_dataset

    from faceapp.features.extraction import extract_dataset

    ds = _make_dataset(tmp_path / "d", rows=6)
    stop = threading.Event()
    calls: list[tuple[int, int]] = []

    def progress(done: int, total: int) -> None:
        calls.append((done, total))
        if done == 4:
            stop.set()

    res = extract_dataset(ds, "dlib68", progress=False, on_progress=progress, stop=stop)
    assert res.stopped and res.written == 4 and not res.complete
    assert calls == [(i, 6) for i in range(1, 5)]
    assert len(read_features(ds / "features" / "dlib68.csv")) == 4
    res = extract_dataset(ds, "dlib68", progress=False)
    assert res.rows_before == 4 and res.written == 2 and res.complete and not res.stopped
