"""Full, read-only and size-limited disks: ``faceapp record`` stops with a clear message, keeps
what was written whole, and touches nothing that was there before.

The real conditions are used: a tmpfs of a few hundred KB (really full), a tmpfs mounted read-only
(EROFS, which root cannot override) and RLIMIT_FSIZE in a child process (the kernel refuses the
write with EFBIG).  The tmpfs tests need mount rights and skip without them.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from faceapp.data.dataset import Dataset

FACEAPP = [sys.executable, "-m", "faceapp"]


def camera_folder(folder: Path, n: int = 40, big: set[int] = frozenset()) -> Path:
    """Small flat images, and noisy (large) ones at the indices in ``big``."""
    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(n):
        img = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8) if i in big else \
            np.full((240, 320, 3), i * 5 % 256, np.uint8)
        cv2.imwrite(str(folder / f"f{i}.png"), img)
    return folder


def record_cmd(out: Path, cam: Path, *extra: str, settle: str = "0") -> list[str]:
    return FACEAPP + ["record", "--head", "alab-android", "--transport", "null", "--settle", settle,
                      "--random-frames", "1", "--camera", str(cam), "--out", str(out), "--quiet", *extra]


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, **kw)


def test_file_size_limit_stops_cleanly_and_resumes(tmp_path):
    cam = camera_folder(tmp_path / "cam", big={20})
    out = tmp_path / "d"

    def limit() -> None:  # in the child: files may not grow past 50 kB (a noisy frame is bigger)
        resource.setrlimit(resource.RLIMIT_FSIZE, (50_000, 50_000))

    r = run(record_cmd(out, cam, "--neutral-jpeg-quality", "95", "--interp-frames", "full"), preexec_fn=limit)
    assert r.returncode == 2, r.stderr
    assert "faceapp: error: cannot write" in r.stderr and "000020.jpg" in r.stderr
    assert "File too large" in r.stderr and "Traceback" not in r.stderr
    ds = Dataset.open(out)
    assert ds.status == "aborted"
    assert len(ds.samples()) == 20
    assert sorted(p.name for p in ds.frames_dir.iterdir()) == [f"{i:06d}.jpg" for i in range(20)]

    r = run(record_cmd(out, cam, "--resume"))
    assert r.returncode == 0, r.stderr
    ds = Dataset.open(out)
    assert ds.status == "complete" and len(ds.samples()) == 36


def _mount(path: Path, options: str) -> None:
    path.mkdir(exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.decode().strip()})")


def _umount(path: Path) -> None:
    subprocess.run(["umount", str(path)], capture_output=True)


def test_full_disk(tmp_path):
    cam = camera_folder(tmp_path / "cam", big=set(range(40)))
    disk = tmp_path / "disk"
    _mount(disk, "size=400k")
    try:
        (disk / "precious.txt").write_text("keep me")
        r = run(record_cmd(disk / "d", cam))
        assert r.returncode == 2
        assert "No space left on device" in r.stderr and "the disk is full" in r.stderr
        assert "Traceback" not in r.stderr
        assert (disk / "precious.txt").read_text() == "keep me"
        ds = Dataset.open(disk / "d")
        s = ds.samples()  # whole rows only, each with its frame
        assert 0 < len(s) < 36
        assert all(ds.frame_path(f).stat().st_size > 0 for f in s.frame)
        assert len(list(ds.frames_dir.iterdir())) == len(s)
        meta = json.loads((disk / "d" / "dataset.json").read_text())
        assert meta["status"] in ("aborted", "recording")  # "recording" if even dataset.json could not be replaced
    finally:
        _umount(disk)


def test_read_only_disk(tmp_path):
    cam = camera_folder(tmp_path / "cam", n=2)
    disk = tmp_path / "ro"
    _mount(disk, "size=1m")
    try:
        (disk / "old").mkdir()
        (disk / "old" / "notes.txt").write_text("old data")
        subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
        r = run(record_cmd(disk / "new", cam))
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert "Read-only file system" in r.stderr and "record elsewhere" in r.stderr
        r = run(record_cmd(disk / "old", cam))
        assert r.returncode == 2 and "is not empty" in r.stderr
        assert sorted(os.listdir(disk)) == ["old"]
        assert (disk / "old" / "notes.txt").read_text() == "old data"
    finally:
        _umount(disk)


def test_ctrl_c_leaves_an_aborted_dataset_that_resumes(tmp_path):
    import signal
    import time

    cam = camera_folder(tmp_path / "cam", n=40)
    out = tmp_path / "d"
    cmd = record_cmd(out, cam, settle="0.1")  # real clock (null transport): 12 steps take >= 1.2 s
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples = out / "samples.csv"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        if samples.exists() and samples.read_text().count("\n") > 8:
            break
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "stopping after the frames in flight" in err and "--resume" in err
    ds = Dataset.open(out)
    assert ds.status == "aborted"
    n = len(ds.samples())
    assert 8 <= n < 36
    assert len(list(ds.frames_dir.iterdir())) == n
    r = run(record_cmd(out, cam, "--resume", settle="0.1"))
    assert r.returncode == 0, r.stderr
    assert len(Dataset.open(out).samples()) == 36
