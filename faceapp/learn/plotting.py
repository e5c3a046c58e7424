"""One way to draw a figure file, shared by the correlation heatmap and the evaluation plots."""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator


@contextmanager
def saved_figure(path: Path, figsize: tuple[float, float], dpi: int = 110) -> Iterator[tuple[Any, Any]]:
    """``with saved_figure(path, size) as (fig, ax): ...``: one Agg-rendered figure with one axes,
    laid out tight and saved to ``path`` when the block ends.  No pyplot and no global backend
    switch, so plotting never disturbs a GUI in the same process."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    ax = fig.subplots()
    yield fig, ax
    fig.tight_layout()
    fig.savefig(path)
