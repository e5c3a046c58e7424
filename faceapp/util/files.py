"""Writing files so that a crash never leaves half of one.

Pose libraries, settings, dataset metadata, feature files and model files are all replaced whole or
not at all: the content goes to a temporary file beside the target, is flushed to disk, and is then
renamed over the target (atomic on POSIX and Windows).  A failure removes the temporary file and
leaves the old target untouched.  The new file gets the permissions an ordinary ``open`` would give
it (the user's umask, or the mode of the file it replaces), so a dataset shared in a lab stays
readable; only regular files are replaced, never a device, a folder or the target of a link.
"""
from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path
from typing import IO, Iterator


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_write(path: str | Path, binary: bool = False, newline: str | None = None,
                 overwrite: bool = True) -> Iterator[IO]:
    """``with atomic_write(path) as fh: fh.write(...)``; the folder must exist.

    Raises ``IsADirectoryError`` or ``OSError`` (callers turn it into a message naming the path)
    when ``path`` exists and is not a regular file.  With ``overwrite=False`` the file is put in
    place with a hard link, which fails with ``FileExistsError`` if ``path`` appeared meanwhile
    (checked at the last moment, not only before the work started).
    """
    path = Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        mode = 0o666 & ~_umask()
    else:
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError(f"{path} is a folder")
        if not stat.S_ISREG(st.st_mode):
            raise OSError(f"{path} is not a regular file (a device, link or pipe); not replaced")
        mode = stat.S_IMODE(st.st_mode)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, mode)
        kwargs = {} if binary else {"encoding": "utf-8", "newline": newline}
        with os.fdopen(fd, "wb" if binary else "w", **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)
            os.unlink(tmp)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def check_out_file(path: str | Path, overwrite: bool = False, example: str = "output") -> Path:
    """Refuse an unusable output file before any work is done: a folder, an existing file
    (unless ``overwrite``), a missing, non-folder or unwritable parent.  Parents are never created,
    so a typo in a path does not scatter folders; a full disk can still fail the write later."""
    from faceapp.util.errors import OutputExistsError, UserError

    path = Path(path)
    if path.is_dir():
        raise UserError(f"output file {path} is a folder; give a file name such as {path / example}")
    if path.exists() and not overwrite:
        raise OutputExistsError(f"output file {path} already exists; choose another name, or allow replacing it")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.exists():
        raise UserError(f"output file {path}: folder {folder} does not exist")
    if not folder.is_dir():
        raise UserError(f"output file {path}: {folder} is a file, not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"output file {path}: folder {folder} is not writable")
    return path


def json_default(o: object) -> object:
    """``json.dump(..., default=json_default)``: NumPy scalars and arrays as plain numbers/lists."""
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
