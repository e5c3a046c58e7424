"""Long work off the GUI thread, the superqt ``thread_worker`` way.

A job is plain core code: either a generator (each ``yield`` is progress, the worker checks for a
stop between yields) or a function that takes ``on_progress=`` and ``stop=`` keywords (a
``threading.Event``; the core's recording, extraction, evaluation and training jobs are such
functions).  :class:`Worker` runs it on a thread and reports through the signals superqt's
``GeneratorWorker`` has: ``started``, ``yielded(object)``, ``returned(object)``, ``errored(object)``,
``aborted`` and ``finished``; :meth:`Worker.quit` asks the job to stop.

Progress is throttled: a function job that reports every frame still reaches the GUI at most
:data:`PROGRESS_HZ` times a second (the newest report wins, the last one always arrives), so the
event loop is never flooded.  A function job that returns after ``stop`` was set counts as
aborted, whatever it returns (the core jobs return ``None`` or a partial result then).

Plain Python threads, not a ``QThreadPool``: a job may block for a long time (a recording), and the
window waits for its workers when it closes (:meth:`Worker.wait`).
"""
from __future__ import annotations

import inspect
import threading
import time
from typing import Any, Callable

from PySide6.QtCore import QObject, Signal, Slot

PROGRESS_HZ = 20.0


class Worker(QObject):
    """Runs one job once on a worker thread; see the module docstring."""

    started = Signal()
    yielded = Signal(object)
    """Progress: a generator's yielded value, or the ``on_progress`` arguments as a tuple."""
    returned = Signal(object)
    errored = Signal(object)
    """The exception the job raised."""
    aborted = Signal()
    finished = Signal()
    """After returned, errored or aborted."""
    _event = Signal(str, object)
    """From the job's thread to :meth:`_dispatch` on the GUI thread, which emits the public signals
    there, so a lambda connected to them runs on the GUI thread too."""

    def __init__(self, fn: Callable[..., Any], *args: Any, progress_hz: float = PROGRESS_HZ,
                 stop: threading.Event | None = None, parent: QObject | None = None, **kwargs: Any):
        super().__init__(parent)
        self.fn, self.args, self.kwargs = fn, args, kwargs
        self.stop_event = stop or threading.Event()
        self.is_generator = inspect.isgeneratorfunction(fn)
        self._min_interval = 1.0 / progress_hz if progress_hz > 0 else 0.0
        self._last_emit = 0.0
        self._pending: tuple | None = None
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self.result: Any = None
        self.error: BaseException | None = None
        self.outcome = ""   # "returned", "errored" or "aborted" once finished
        self._event.connect(self._dispatch)

    # -- GUI thread ----------------------------------------------------------------------------
    def start(self, name: str = "faceapp-job") -> "Worker":
        if self._thread is not None:
            raise RuntimeError("a Worker runs once; make a new one")
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()
        return self

    def quit(self) -> None:
        """Ask the job to stop (it stops at its next check; a fit in progress finishes first)."""
        self.stop_event.set()

    @property
    def abort_requested(self) -> bool:
        return self.stop_event.is_set()

    @property
    def is_running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the job's thread ended (True) or ``timeout`` passed (False)."""
        if self._thread is None:
            return True
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @Slot(str, object)
    def _dispatch(self, what: str, value: Any) -> None:
        if what == "yielded":
            self.yielded.emit(value)
        elif what == "returned":
            self.returned.emit(value)
        elif what == "errored":
            self.errored.emit(value)
        elif what == "aborted":
            self.aborted.emit()
        elif what == "started":
            self.started.emit()
        elif what == "finished":
            self.finished.emit()

    # -- worker thread -------------------------------------------------------------------------
    def _progress(self, *args: Any) -> None:
        now = time.monotonic()
        with self._lock:
            if now - self._last_emit < self._min_interval:
                self._pending = args
                return
            self._last_emit, self._pending = now, None
        self._event.emit("yielded", args)

    def _flush_progress(self) -> None:
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            self._event.emit("yielded", pending)

    def _run(self) -> None:
        self._event.emit("started", None)
        try:
            if self.is_generator:
                gen = self.fn(*self.args, **self.kwargs)
                value: Any = None
                while True:
                    if self.stop_event.is_set():
                        gen.close()
                        raise _Aborted
                    try:
                        item = gen.send(value) if value is not None else next(gen)
                    except StopIteration as end:
                        self.result = end.value
                        break
                    self._event.emit("yielded", item)
            else:
                self.result = self.fn(*self.args, on_progress=self._progress, stop=self.stop_event, **self.kwargs)
                self._flush_progress()
                if self.stop_event.is_set():
                    raise _Aborted
        except _Aborted:
            self.outcome = "aborted"
            self._event.emit("aborted", None)
        except BaseException as exc:  # noqa: BLE001 - handed to the GUI, shown to the operator
            self.error, self.outcome = exc, "errored"
            self._event.emit("errored", exc)
        else:
            self.outcome = "returned"
            self._event.emit("returned", self.result)
        finally:
            self._event.emit("finished", None)


class _Aborted(Exception):
    pass


def run_job(fn: Callable[..., Any], *args: Any, on_yield: Callable[[Any], None] | None = None,
            on_return: Callable[[Any], None] | None = None, on_error: Callable[[BaseException], None] | None = None,
            on_abort: Callable[[], None] | None = None, on_finish: Callable[[], None] | None = None,
            parent: QObject | None = None, **kwargs: Any) -> Worker:
    """Make a :class:`Worker`, connect the given callbacks (they run on the GUI thread) and start it."""
    w = Worker(fn, *args, parent=parent, **kwargs)
    for sig, cb in ((w.yielded, on_yield), (w.returned, on_return), (w.errored, on_error),
                    (w.aborted, on_abort), (w.finished, on_finish)):
        if cb is not None:
            sig.connect(cb)
    return w.start()
