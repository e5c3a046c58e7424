"""The built-in ``opencv`` and ``images`` cameras, on real files written with OpenCV."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from faceapp.util.errors import UserError
from faceapp.plugins import build_registries, set_registries
from faceapp.hardware.rig import camera_kind_for, open_camera


@pytest.fixture
def reg():
    r = build_registries()
    set_registries(r)
    return r


def _colour(i: int) -> tuple[int, int, int]:
    return (i * 20 % 256, 255 - i * 20 % 256, 100)


def write_video(path, n=12, fps=25.0, size=(160, 120)):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for i in range(n):
        w.write(np.full((size[1], size[0], 3), _colour(i), np.uint8))
    w.release()
    return path


def test_both_kinds_are_registered_by_the_plugin(reg):
    assert {"opencv", "images"} <= set(reg.frame_sources.names())
    assert reg.frame_sources.entry("opencv").plugin == "faceapp_cameras"


def test_video_file_reads_every_frame_in_order_then_ends(reg, tmp_path):
    video = write_video(tmp_path / "clip.avi")
    assert camera_kind_for(str(video), reg).name == "opencv"
    cam = open_camera(str(video), reg=reg)
    assert cam.frame_count == 12 and cam.fps == pytest.approx(25.0)
    frames = []
    while (f := cam.read()) is not None:
        frames.append(f)
    cam.close()
    assert [f.index for f in frames] == list(range(12))
    for i, f in enumerate(frames):
        assert f.image.shape == (120, 160, 3) and f.image.dtype == np.uint8
        np.testing.assert_allclose(f.image.reshape(-1, 3).mean(axis=0), _colour(i), atol=4)
    np.testing.assert_allclose([f.t for f in frames], np.arange(12) / 25.0, atol=0.05)
    cam.flush()  # a file has no stale buffer: flushing must not skip frames


def test_flush_on_a_file_skips_nothing(reg, tmp_path):
    cam = open_camera(str(write_video(tmp_path / "c.avi", n=3)), reg=reg)
    cam.read()
    cam.flush()
    assert cam.read().index == 1


def test_opencv_errors_are_clear(reg, tmp_path):
    with pytest.raises(UserError, match="cannot open camera 97"):
        open_camera("97", reg=reg)
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"not a video at all")
    with pytest.raises(UserError, match="cannot open video"):
        open_camera(str(bad), reg=reg)
    with pytest.raises(UserError, match="no such video file"):
        open_camera("opencv:" + str(tmp_path / "missing.mp4"), reg=reg)
    with pytest.raises(UserError, match="missing.mp4: no such file or folder"):
        open_camera(str(tmp_path / "missing.mp4"), reg=reg)


def test_image_folder_in_natural_order(reg, tmp_path):
    folder = tmp_path / "imgs"
    folder.mkdir()
    for i in (10, 2, 1):
        cv2.imwrite(str(folder / f"frame{i}.png"), np.full((20, 30, 3), i, np.uint8))
    (folder / "notes.txt").write_text("not an image")
    assert camera_kind_for(str(folder), reg).name == "images"
    cam = open_camera(str(folder), reg=reg)
    assert cam.frame_count == 3
    vals = []
    while (f := cam.read()) is not None:
        vals.append(int(f.image[0, 0, 0]))
    assert vals == [1, 2, 10]


def test_image_folder_errors(reg, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UserError, match="holds no images"):
        open_camera(str(empty), reg=reg)
    (empty / "a.png").write_bytes(b"garbage")
    cam = open_camera("images:" + str(empty), reg=reg)
    with pytest.raises(UserError, match="cannot read image .*a.png"):
        cam.read()
