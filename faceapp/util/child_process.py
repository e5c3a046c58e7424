"""A helper process that answers one request at a time, and pictures handed over in shared memory.

Why: work that holds the GIL (dlib's shape prediction) or simply costs a core (rendering the
simulated person) stalls a GUI's painting when it runs in the GUI's process.  In a process of its
own it runs beside it, and the caller's thread waits for the answer without the GIL (issue 24:
the Mirror page at camera rate).  Used by :mod:`faceapp.features.extract_process` (an extractor)
and :mod:`faceapp.hardware.source_process` (a camera).

The process is started with ``spawn`` (no Qt state or threads are forked).  Its first message
says whether it could start (``("ready", info)`` or ``("error", ...)``); after that each request
gets one answer.  An error in the process reaches the caller with its message (a
:class:`~faceapp.util.errors.UserError` stays one); a process that dies is reported as such and
never waited for forever.  Pictures go through one :class:`ImageBlock` (a shared-memory block,
grown when a larger picture comes; the side that writes owns and unlinks it) and are copied out
by the reader, so either side may keep its array.
"""
from __future__ import annotations

import multiprocessing as mp
from multiprocessing import shared_memory
from typing import Any, Callable, Iterator

import numpy as np

from faceapp.util.errors import UserError

POLL_S = 0.5
"""How often a wait for the process looks whether it is still alive."""


def described(exc: BaseException) -> tuple[bool, str]:
    """(is a user error, its message): exceptions cross the pipe as text, so any type pickles."""
    return isinstance(exc, UserError), str(exc) if isinstance(exc, UserError) else f"{type(exc).__name__}: {exc}"


def requests(conn: Any) -> Iterator[tuple]:
    """In the process: the caller's requests, until it says ``close`` or goes away."""
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg[0] == "close":
            return
        yield msg


class Child:
    """The caller's end of a helper process running ``target(conn, *args)``; ``what`` names it in
    messages ("the dlib68 extractor's process")."""

    def __init__(self, target: Callable[..., None], args: tuple, name: str, what: str, start_timeout: float):
        self.what = what
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=target, args=(child, *args), name=name, daemon=True)
        self.proc.start()
        child.close()
        self.closed = False
        try:
            self.info = self.answer(start_timeout, "starting")
        except BaseException:
            self.close()
            raise

    def send(self, msg: tuple, doing: str) -> None:
        try:
            self._conn.send(msg)
        except OSError:            # a broken pipe: the process is gone
            self.proc.join(1.0)
            raise UserError(f"{self.what} ended while {doing} (exit code {self.proc.exitcode})") from None

    def ask(self, msg: tuple, doing: str, timeout: float | None = None) -> Any:
        """Send ``msg`` and return the answer."""
        self.send(msg, doing)
        return self.answer(timeout, doing)

    def answer(self, timeout: float | None, doing: str) -> Any:
        """The process's next answer; waits without the GIL, looking every :data:`POLL_S` whether
        the process still lives."""
        waited = 0.0
        while not self._conn.poll(POLL_S):
            waited += POLL_S
            if not self.proc.is_alive():
                raise UserError(f"{self.what} ended while {doing} (exit code {self.proc.exitcode})")
            if timeout is not None and waited >= timeout:
                raise UserError(f"{self.what} did not answer within {timeout:.0f} s while {doing}")
        try:
            what, value = self._conn.recv()
        except EOFError:
            raise UserError(f"{self.what} ended while {doing} (exit code {self.proc.exitcode})") from None
        if what == "error":
            user, text = value
            raise UserError(text) if user else RuntimeError(f"{self.what}: {text}")
        return value

    def close(self) -> None:
        """Tell the process to end, and end it if it does not."""
        if self.closed:
            return
        self.closed = True
        try:
            self._conn.send(("close",))
        except (OSError, ValueError):
            pass                                    # the process is gone already
        self.proc.join(5.0)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(2.0)
        self._conn.close()


class ImageBlock:
    """Pictures handed to another process: the writer's :meth:`put` copies a picture into the block
    (created, or replaced by a larger one, as needed) and returns what the reader passes to
    :meth:`take`, which copies it out.  The writer's :meth:`release` unlinks the block."""

    def __init__(self) -> None:
        self._shm: shared_memory.SharedMemory | None = None
        self._owner = False

    def put(self, image: np.ndarray) -> tuple[str, tuple[int, ...], str]:
        img = np.asarray(image)
        if self._shm is None or self._shm.size < img.nbytes:
            self.release()
            self._shm = shared_memory.SharedMemory(create=True, size=max(img.nbytes, 1))
            self._owner = True
        np.ndarray(img.shape, img.dtype, buffer=self._shm.buf)[...] = img
        return self._shm.name, img.shape, img.dtype.str

    def take(self, name: str, shape: tuple[int, ...], dtype: str) -> np.ndarray:
        if self._shm is None or self._shm.name != name:
            self.release()
            # both processes share one resource tracker (spawn passes it on), where the block is
            # registered once whoever opens it; only the writer unlinks it
            self._shm = shared_memory.SharedMemory(name=name)
            self._owner = False
        return np.array(np.ndarray(shape, np.dtype(dtype), buffer=self._shm.buf))

    def release(self) -> None:
        if self._shm is not None:
            self._shm.close()
            if self._owner:
                self._shm.unlink()
            self._shm = None


class InChild:
    """A stand-in whose work runs in a :class:`Child`, with pictures in an :class:`ImageBlock`:
    :meth:`close` ends both, and so does the garbage collector when the owner forgot."""

    _child: Child
    _block: ImageBlock

    def close(self) -> None:
        if not self._child.closed:
            self._child.close()
            self._block.release()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
