"""Plain events for the live models: a list of callbacks, called in order.

The live models (the pose session now; the mirror loop, smoothing and safety later) must not know
Qt, yet the window has to follow them.  So a model announces changes through :class:`Event`
objects, and the GUI connects each event to a Qt signal of its own (napari's ``components/`` vs
``_qt/`` split): widgets then get Qt's usual guarantees (delivery on the GUI thread, disconnection
when a widget is destroyed), while tests and the command line connect plain functions.
"""
from __future__ import annotations

import threading
from typing import Any, Callable

Callback = Callable[..., Any]


class Event:
    """Callbacks run synchronously, on the emitting thread, in the order they were connected.

    A callback that raises stops the emit and the exception reaches the code that changed the
    model, like any other call: a model has no place to hide errors.
    """

    def __init__(self, doc: str = ""):
        self.doc = doc
        self._lock = threading.Lock()
        self._callbacks: list[Callback] = []

    def connect(self, callback: Callback) -> Callback:
        """Call ``callback(*args)`` on every :meth:`emit`; returns it (usable as a decorator)."""
        with self._lock:
            self._callbacks.append(callback)
        return callback

    def disconnect(self, callback: Callback) -> None:
        """Stop calling ``callback``; a callback that is not connected is ignored."""
        with self._lock:
            if callback in self._callbacks:
                self._callbacks.remove(callback)

    def emit(self, *args: Any) -> None:
        # A copy, so a callback may connect or disconnect (itself, too) while the event runs.
        with self._lock:
            callbacks = tuple(self._callbacks)
        for callback in callbacks:
            callback(*args)

    def __len__(self) -> int:
        with self._lock:
            return len(self._callbacks)
