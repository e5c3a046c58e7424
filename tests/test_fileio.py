"""Whole-file writes: atomic, ordinary permissions, never replacing special files."""
from __future__ import annotations

import os
import stat

import pytest

from faceapp.util.files import atomic_write


def test_replaces_whole_or_not_at_all(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_write(target) as fh:
            fh.write("half of the new")
            raise RuntimeError("crash while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]  # no temporary left behind
    with atomic_write(target) as fh:
        fh.write("new")
    assert target.read_text() == "new"


def test_new_files_follow_the_umask_and_replaced_files_keep_their_mode(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_write(tmp_path / "new.bin", binary=True) as fh:
            fh.write(b"x")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "new.bin").stat().st_mode) == 0o644
    kept = tmp_path / "kept.txt"
    kept.write_text("x")
    kept.chmod(0o640)
    with atomic_write(kept) as fh:
        fh.write("y")
    assert stat.S_IMODE(kept.stat().st_mode) == 0o640


def test_refuses_links_devices_and_folders(tmp_path):
    real = tmp_path / "real.txt"
    real.write_text("keep")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with pytest.raises(OSError, match="not a regular file"):
        with atomic_write(link) as fh:
            fh.write("x")
    assert link.is_symlink() and real.read_text() == "keep"
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(OSError, match="not a regular file"):
        with atomic_write(fifo) as fh:
            fh.write("x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    (tmp_path / "dir").mkdir()
    with pytest.raises(IsADirectoryError):
        with atomic_write(tmp_path / "dir") as fh:
            fh.write("x")


def test_without_overwrite_a_file_that_appeared_meanwhile_is_kept(tmp_path):
    target = tmp_path / "frame.png"
    with pytest.raises(FileExistsError):
        with atomic_write(target, binary=True, overwrite=False) as fh:
            fh.write(b"new")
            target.write_bytes(b"someone else's")   # appears while we write
    assert target.read_bytes() == b"someone else's"
    assert [p.name for p in tmp_path.iterdir()] == ["frame.png"]
    target.unlink()
    with atomic_write(target, binary=True, overwrite=False) as fh:
        fh.write(b"new")
    assert target.read_bytes() == b"new"
