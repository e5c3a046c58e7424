"""Pearson correlations between actuators and AUs, and what they say about a head: pure statistics
on arrays, with no dataset behind them.

Training leaves out the AUs no actuator moves (as the paper did) and needs only these arrays, so this
module imports nothing from the rest of :mod:`faceapp.learn`; the dataset-level analysis, its files
and its heatmap are :mod:`faceapp.learn.correlation`.

Following Auflem et al. (2022) and Heisler & Becker-Asano (2024, Fig. 3), on the hold-averaged random
holds of a dataset:

- the **actuator x AU** correlation matrix;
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

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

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


def au_names_of(columns: Sequence[str]) -> list[str]:
    """``AU01`` for ``AU01_r`` (feature column names of the ``aus`` kind)."""
    return [c[:-2] if c.endswith("_r") else c for c in columns]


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
