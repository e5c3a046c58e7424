"""What the hardware can and cannot express, on a dataset: the actuator x AU correlations of its
random holds, the files they are written to, the heatmap, and the lines an operator reads.

The statistics themselves (Pearson r, the thresholds and why they are what they are) are
:mod:`faceapp.learn.correlation_stats`, which training uses too; this module adds the dataset.
Files (:func:`write_analysis`): ``correlation.csv`` (actuators x AUs), ``au_correlation.csv``,
``correlation.png`` and ``analysis.json``.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Sequence

import numpy as np

from faceapp.learn.correlation_stats import ENTANGLED_R, UNCORRELATED_R, Analysis, analyze_arrays, au_names_of
from faceapp.learn.plotting import saved_figure
from faceapp.learn.training import TrainingData, load_training_data
from faceapp.util.errors import UserError


def analyze_data(data: TrainingData, uncorrelated_r: float = UNCORRELATED_R,
                 entangled_r: float = ENTANGLED_R) -> Analysis:
    """:func:`analyze_arrays` on the ``aus`` training data of a dataset."""
    if data.feature_kind != "aus":
        raise ValueError("analysis needs the 'aus' features")
    labels = [data.head.actuator(n).label for n in data.actuators]
    res = analyze_arrays(data.Y, data.X, data.actuators, au_names_of(data.feature_names), labels,
                         uncorrelated_r, entangled_r)
    res.source, res.extractor, res.head = data.source, data.extractor, data.head.name
    return res


def analyze_dataset(path: str | Path, extractor: str | None = None, uncorrelated_r: float = UNCORRELATED_R,
                    entangled_r: float = ENTANGLED_R) -> Analysis:
    """Read a dataset's random holds and analyse them."""
    data = load_training_data(path, kinds=("aus",), extractor=extractor)["aus"]
    return analyze_data(data, uncorrelated_r, entangled_r)


# -- writing -------------------------------------------------------------------------------------------

def write_analysis(res: Analysis, out: str | Path) -> dict[str, Path]:
    """``correlation.csv`` (actuators x AUs), ``au_correlation.csv``, ``correlation.png`` and
    ``analysis.json`` in ``out``; returns them by role."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output folder {out}: {exc}") from None
    paths = {"csv": out / "correlation.csv", "au_csv": out / "au_correlation.csv",
             "png": out / "correlation.png", "json": out / "analysis.json"}
    _write_matrix(paths["csv"], "actuator", res.actuators, res.aus, res.r)
    _write_matrix(paths["au_csv"], "au", res.aus, res.aus, res.r_aus)
    paths["json"].write_text(json.dumps(res.to_dict(), indent=2) + "\n", encoding="utf-8")
    plot_heatmap(res, paths["png"])
    return paths


def _write_matrix(path: Path, corner: str, rows: Sequence[str], cols: Sequence[str], m: np.ndarray) -> None:
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow([corner, *cols])
        for name, row in zip(rows, m):
            w.writerow([name, *("" if not np.isfinite(v) else f"{v:.4f}" for v in row)])


def plot_heatmap(res: Analysis, path: Path) -> Path:
    """The actuator x AU matrix as a diverging heatmap with the value in each cell."""
    from matplotlib.patches import Rectangle

    with saved_figure(path, (1.0 + 0.55 * len(res.aus), 1.2 + 0.45 * len(res.actuators))) as (fig, ax):
        im = ax.imshow(np.nan_to_num(res.r, nan=0.0), cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
        ax.set_xticks(range(len(res.aus)), res.aus, rotation=90)
        ax.set_yticks(range(len(res.actuators)), res.actuator_labels)
        for i in range(len(res.actuators)):
            for j in range(len(res.aus)):
                v = res.r[i, j]
                text = "n/a" if not np.isfinite(v) else f"{v:.2f}"  # n/a: the AU never changed
                ax.text(j, i, text, ha="center", va="center", fontsize=6,
                        color="white" if np.isfinite(v) and abs(v) > 0.6 else "black")
        for j, au in enumerate(res.aus):
            if au in res.uncorrelated:
                ax.add_patch(Rectangle((j - 0.5, -0.5), 1, len(res.actuators), fill=False,
                                       edgecolor="black", linestyle="--", linewidth=1.0))
        fig.colorbar(im, ax=ax, label="Pearson r")
        title = f"Actuators x AUs ({res.n_samples} random holds"
        title += f", {res.extractor})" if res.extractor else ")"
        ax.set_title(title + ("\ndashed: no actuator moves it" if res.uncorrelated else ""), fontsize=9)
    return path


def summary_lines(res: Analysis) -> list[str]:
    """What an operator reads on the terminal."""
    lines = [f"correlations over {res.n_samples} random holds ({res.extractor or 'features'}):"]
    for a, (au, r) in res.strongest().items():
        lines.append(f"  {a:<20} strongest with {au} (r = {r:+.2f})")
    if res.uncorrelated:
        lines.append(f"AUs no actuator moves (|r| < {res.thresholds['uncorrelated']:.2f} for all): "
                     + ", ".join(res.uncorrelated))
    else:
        lines.append(f"every AU correlates with at least one actuator (|r| >= {res.thresholds['uncorrelated']:g})")
    if res.entangled:
        lines.append(f"AU pairs too correlated to control apart (|r| >= {res.thresholds['entangled']:g}): "
                     + ", ".join(f"{a}/{b} ({r:+.2f})" for a, b, r in res.entangled))
    else:
        lines.append(f"no AU pair correlates with |r| >= {res.thresholds['entangled']:g}")
    return lines
