"""An extractor in a process of its own: frames go in through shared memory, observations come back.

Why: dlib's shape predictor, the dearest part of ``dlib68``, holds the GIL for all of its work
(2-3 predictions a frame), so in the GUI's process every prediction stalls the GUI thread's
painting and the Python parts of the renderers (the simulated person's and the robot's).  In a
process of its own the extraction runs beside them on the second core; the caller's thread waits
for the answer without the GIL (issue 24: the Mirror page at camera rate).

The cost: one process (:class:`~faceapp.util.child_process.Child`), a few
seconds to start it (it imports the extractor and, for dlib68, loads the 100 MB predictor, which
the caller's process then never loads), and per frame one copy of the picture into shared memory
and a pickled :class:`~faceapp.data.observation.Observation` back (well under a millisecond for a
640x480 frame).  Frames keep their order and the extractor its state (tracking, the AU neutral),
since one process serves one stream.  An error in the extractor is raised in the caller with the
extractor's message; a process that dies is reported as such, never waited for forever.

Core code (no Qt): :class:`ProcessExtractor` is an :class:`~faceapp.features.extractor.Extractor`
like any other, and :func:`in_process_registries` gives registries whose chosen kinds create it.
"""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable

from faceapp.data.observation import Observation
from faceapp.features.extractor import Extractor
from faceapp.hardware.camera import Frame
from faceapp.util.child_process import Child, ImageBlock, InChild, described, requests
from faceapp.util.errors import UserError

START_TIMEOUT_S = 180.0
"""Longest wait for the process to start (spawn, imports, model files) before giving up."""


def _serve(conn: Any, kind: str, options: dict[str, Any]) -> None:
    """The process: create the extractor, then answer one frame at a time until told to close."""
    try:
        from faceapp.plugins import registries

        extractor = registries().extractors.get(kind).create(**options)
    except BaseException as exc:  # noqa: BLE001 - told to the caller, who raises it
        conn.send(("error", described(exc)))
        return
    conn.send(("ready", None))
    block = ImageBlock()
    try:
        for msg in requests(conn):
            if msg[0] == "reset":
                extractor.reset()
                continue
            _, picture, t, index, truth = msg
            # a copy: an extractor may keep the picture (a tracking patch) past this call
            image = None if picture is None else block.take(*picture)
            try:
                obs = extractor.extract(Frame(image=image, t=t, index=index, truth=truth))
            except BaseException as exc:  # noqa: BLE001
                conn.send(("error", described(exc)))
            else:
                conn.send(("obs", obs))
    finally:
        block.release()
        close = getattr(extractor, "close", None)
        if callable(close):
            close()


class ProcessExtractor(InChild, Extractor):
    """Runs the registered extractor ``kind`` (created with ``options``) in its own process; see
    the module docstring.  Raises a :class:`UserError` when it cannot start."""

    runs_apart = True

    def __init__(self, kind: str, options: dict[str, Any] | None = None, *, start_timeout: float = START_TIMEOUT_S):
        self.kind = kind
        self.name = kind
        self._block = ImageBlock()
        self._child = Child(_serve, (kind, dict(options or {})), f"faceapp-extract-{kind}",
                            f"the {kind} extractor's process", start_timeout)

    @property
    def _proc(self):
        """The process (its pid, whether it lives)."""
        return self._child.proc

    def extract(self, frame: Frame) -> Observation:
        if self._child.closed:
            raise UserError(f"{self.kind} extractor: extract() after close()")
        picture = None if frame.image is None else self._block.put(frame.image)
        return self._child.ask(("frame", picture, float(frame.t), int(frame.index), frame.truth), "extracting")

    def reset(self) -> None:
        if not self._child.closed:
            self._child.send(("reset",), "resetting")


def in_process_registries(reg: Any, kinds: Iterable[str]) -> Any:
    """``reg`` with each extractor kind named in ``kinds`` (those registered) creating a
    :class:`ProcessExtractor` instead; the other kinds, and every other registry, as they are."""
    from faceapp.plugins import Registry

    wanted = set(kinds)
    extractors = Registry("extractors")
    for entry in reg.extractors.entries():
        item = entry.item
        if item.name in wanted:
            item = dataclasses.replace(item, create=_process_factory(item.name),
                                       description=f"{item.description} (in a process of its own)")
        extractors.add(item, entry.plugin, entry.package, entry.version)
    return dataclasses.replace(reg, extractors=extractors)


def _process_factory(kind: str):
    def create(**options: Any) -> ProcessExtractor:
        return ProcessExtractor(kind, options)
    return create

