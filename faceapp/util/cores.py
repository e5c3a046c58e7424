"""How many processes to use by default."""
from __future__ import annotations

import contextlib
import os
from typing import Iterator


def default_jobs() -> int:
    """Worker processes when none are asked for: the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


@contextlib.contextmanager
def opencv_threads(n: int) -> Iterator[None]:
    """OpenCV's own thread pool at ``n`` threads for a while.  Where every core already runs one of
    our processes (extraction workers, the recording beside its follower), OpenCV splitting each
    resize or remap over all cores only adds hand-overs: one thread costs less CPU per rendered
    frame (`python benchmarks/opencv_threads.py`: 2.02 against 2.44 ms at load 2, 3.45 against
    3.65 ms at load 7.7) and, on busy cores, less wall time too."""
    import cv2

    old = cv2.getNumThreads()
    cv2.setNumThreads(int(n))
    try:
        yield
    finally:
        cv2.setNumThreads(old)
