"""What the hardware can and cannot express: Pearson correlations between actuators and AUs.

Following Auflem et al. (2022) and Heisler & Becker-Asano (2024, Fig. 3), on the hold-averaged random
holds of a dataset:

- the **actuator x AU** correlation matrix (``correlation.csv``, ``correlation.png``);
- the AUs **no actuator moves**: ``|r| < UNCORRELATED_R`` for every actuator (on the paper's head:
  AU10, since it has no nose actuator).  Training may leave them out, as the paper did;
- the AU pairs **too correlated to control apart**: ``|r| >= ENTANGLED_R`` between the two AUs
  (the paper: AU01/AU02 and AU06/AU07/AU09 on its head).

Thresholds (documented choices, not from the paper, which judged its figure by eye):
``UNCORRELATED_R = 0.2``: below the conventional "weak" band; with 500 holds |r| = 0.2 is far above
chance (p < 1e-5), so an AU under it for every actuator is not driven by the head in any useful way.
On small datasets chance alone reaches 0.2 (n = 50: |r| of pure noise exceeds 0.2 one time in
six), so the threshold used is ``max(UNCORRELATED_R, r_crit)`` where ``r_crit`` is the |r| that
noise reaches for *any* of the k actuators with probability ``CHANCE_P`` (two-sided t test,
Bonferroni over the actuators) at that sample size (:func:`chance_r`).
``ENTANGLED_R = 0.7``: the conventional "strong" band; two AUs that move together this much cannot be
set independently with this head.
"""
from __future__ import annotations

import csv
import json
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

from faceapp.util.errors import UserError
from faceapp.learn.training import TrainingData, au_names_of, load_training_data

UNCORRELATED_R = 0.2
ENTANGLED_R = 0.7
CHANCE_P = 0.01


def chance_r(n: int, p: float = CHANCE_P) -> float:
    """|r| that the correlation of n independent samples exceeds with probability ``p``."""
    from scipy.stats import t as student_t

    if n <= 3:
        return 1.0
    tq = float(student_t.ppf(1.0 - p / 2.0, n - 2))
    return tq / float(np.sqrt(n - 2 + tq * tq))


def unmoved_threshold(n: int, base: float = UNCORRELATED_R, n_actuators: int = 1) -> float:
    """The |r| below which an AU counts as unmoved with ``n`` samples and ``n_actuators`` actuators
    (see the module docstring)."""
    return max(base, chance_r(n, CHANCE_P / max(1, n_actuators)))


def pearson(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pearson r between every column of ``a`` (n, p) and every column of ``b`` (n, q): (p, q).

    A constant column has no defined correlation; its entries are NaN.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"row counts differ: {a.shape[0]} vs {b.shape[0]}")
    za = a - a.mean(axis=0)
    zb = b - b.mean(axis=0)
    na = np.sqrt((za ** 2).sum(axis=0))
    nb = np.sqrt((zb ** 2).sum(axis=0))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = (za.T @ zb) / np.outer(na, nb)
    r[~np.isfinite(r)] = np.nan
    return np.clip(r, -1.0, 1.0)


def uncorrelated_columns(r: np.ndarray, names: Sequence[str], threshold: float = UNCORRELATED_R) -> list[str]:
    """Columns of ``r`` (rows: actuators) whose ``|r|`` is below ``threshold`` for every row
    (a constant column, NaN throughout, counts as uncorrelated)."""
    a = np.nan_to_num(np.abs(np.asarray(r, dtype=float)), nan=0.0)
    return [n for j, n in enumerate(names) if bool((a[:, j] < threshold).all())]


def entangled_pairs(r_aa: np.ndarray, names: Sequence[str], threshold: float = ENTANGLED_R
                    ) -> list[tuple[str, str, float]]:
    """Pairs ``(a, b, r)`` with ``|r| >= threshold``, strongest first."""
    out = []
    n = len(names)
    for i in range(n):
        for j in range(i + 1, n):
            v = r_aa[i, j]
            if np.isfinite(v) and abs(v) >= threshold:
                out.append((names[i], names[j], float(v)))
    return sorted(out, key=lambda t: -abs(t[2]))


@dataclass
class Analysis:
    """Correlations of one dataset and what they mean for the head."""

    actuators: list[str]
    actuator_labels: list[str]
    aus: list[str]
    r: np.ndarray                          # (n_actuators, n_aus)
    r_aus: np.ndarray                      # (n_aus, n_aus)
    uncorrelated: list[str]
    entangled: list[tuple[str, str, float]]
    n_samples: int
    source: str = ""
    extractor: str = ""
    head: str = ""
    thresholds: dict[str, float] = field(default_factory=lambda: {"uncorrelated": UNCORRELATED_R,
                                                                  "entangled": ENTANGLED_R})

    def strongest(self) -> dict[str, tuple[str, float]]:
        """For each actuator, the AU it correlates with most (by |r|)."""
        out = {}
        for i, a in enumerate(self.actuators):
            row = np.nan_to_num(np.abs(self.r[i]), nan=-1.0)
            j = int(np.argmax(row))
            out[a] = (self.aus[j], float(self.r[i, j]))
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source, "extractor": self.extractor, "head": self.head,
            "n_samples": self.n_samples, "thresholds": dict(self.thresholds),
            "actuators": self.actuators, "aus": self.aus,
            "correlation": {a: {au: _num(self.r[i, j]) for j, au in enumerate(self.aus)}
                            for i, a in enumerate(self.actuators)},
            "uncorrelated_aus": self.uncorrelated,
            "entangled_au_pairs": [{"a": a, "b": b, "r": r} for a, b, r in self.entangled],
            "strongest": {a: {"au": au, "r": r} for a, (au, r) in self.strongest().items()},
        }


def _num(v: float) -> float | None:
    return None if not np.isfinite(v) else round(float(v), 4)


def analyze_arrays(Y: np.ndarray, A: np.ndarray, actuators: Sequence[str], aus: Sequence[str],
                   labels: Sequence[str] | None = None, uncorrelated_r: float = UNCORRELATED_R,
                   entangled_r: float = ENTANGLED_R) -> Analysis:
    """Correlations between commanded values ``Y`` (n, k) and AU intensities ``A`` (n, 17).

    ``thresholds["uncorrelated"]`` is the threshold actually used (raised above ``uncorrelated_r``
    on small samples, see :func:`unmoved_threshold`)."""
    r = pearson(Y, A)
    r_aa = pearson(A, A)
    n = int(np.asarray(Y).shape[0])
    limit = unmoved_threshold(n, uncorrelated_r, len(actuators))
    return Analysis(list(actuators), list(labels or actuators), list(aus), r, r_aa,
                    uncorrelated_columns(r, aus, limit), entangled_pairs(r_aa, aus, entangled_r), n,
                    thresholds={"uncorrelated": round(limit, 4), "uncorrelated_base": uncorrelated_r,
                                "entangled": entangled_r})


def unmoved_au_columns(Y: np.ndarray, X: np.ndarray, actuators: Sequence[str], columns: Sequence[str]
                       ) -> list[str]:
    """The ``aus`` feature columns (``AU10_r``, ...) of the AUs no actuator moves in ``Y`` / ``X``
    (pass the training rows only): what the AU models leave out, as in the paper."""
    an = analyze_arrays(Y, X, actuators, au_names_of(columns))
    return [f"{au}_r" for au in an.uncorrelated]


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
