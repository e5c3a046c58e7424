"""The forward map of a head: actuator values -> AU intensities, learned on a dataset.

The paper learns the inverse (AUs -> actuator values), which is ill posed: many faces give the same
AU estimates and many AU patterns are no face the head can make.  The forward direction is well
posed (one actuator setting gives one face), smooth, and small (9 inputs), so a quadratic response
surface fits it well: degree-2 polynomial features of the actuator values (scaled to 0..1 by the
head's limits), standardised, then ridge regression with the penalty chosen by leave-one-out
(``RidgeCV``).  On the 200-pose simulated dataset its 5-fold R² is about 0.9 for most AUs (a linear
map: 0.4-0.9).  :func:`fit_forward` reports the cross-validated R² of each AU.

:class:`AuData` is what the expression methods need from a dataset: the hold-averaged AU
intensities of its random holds and the commanded values, the AUs the head moves (the
correlation analysis of :mod:`faceapp.learn.correlation_stats`: an AU no actuator correlates
with is not reachable), and each AU's training range.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from faceapp.hardware.head import Head
from faceapp.learn.correlation_stats import Analysis, analyze_arrays, au_names_of
from faceapp.learn.training import load_training_data

ALPHAS = np.logspace(-3, 3, 13)
CV_FOLDS = 5


@dataclass
class AuData:
    """One sample per random hold: commanded values ``Y`` (n, k) and AU intensities ``A`` (n, m)."""

    Y: np.ndarray
    A: np.ndarray
    actuators: list[str]
    aus: list[str]
    head: Head
    analysis: Analysis
    source: str = ""
    extractor: str = ""

    @property
    def moved(self) -> list[str]:
        """AUs some actuator moves (not flagged as uncorrelated by the correlation analysis)."""
        unmoved = set(self.analysis.uncorrelated)
        return [a for a in self.aus if a not in unmoved]

    @property
    def au_min(self) -> np.ndarray:
        return self.A.min(axis=0)

    @property
    def au_max(self) -> np.ndarray:
        return self.A.max(axis=0)


def load_au_data(dataset: str | Path, extractor: str | None = None, reg: Any = None) -> AuData:
    d = load_training_data(dataset, kinds=("aus",), extractor=extractor, reg=reg)["aus"]
    aus = au_names_of(d.feature_names)
    an = analyze_arrays(d.Y, d.X, d.actuators, aus)
    return AuData(d.Y, d.X, list(d.actuators), aus, d.head, an, d.source, d.extractor)


@dataclass
class ForwardModel:
    """Predicts AU intensities (``aus`` order) from the values of ``actuators``."""

    actuators: list[str]
    aus: list[str]
    lo: np.ndarray
    hi: np.ndarray
    estimator: Any
    cv_r2: dict[str, float]

    def scale(self, values: np.ndarray) -> np.ndarray:
        return (np.asarray(values, dtype=float) - self.lo) / (self.hi - self.lo)

    def predict(self, values: np.ndarray) -> np.ndarray:
        """AUs for one value vector ``(k,)`` or many ``(n, k)`` (actuator units)."""
        v = np.asarray(values, dtype=float)
        one = v.ndim == 1
        out = self.predict_scaled(self.scale(v.reshape(1, -1) if one else v))
        return out[0] if one else out

    def predict_scaled(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(self.estimator.predict(np.atleast_2d(u)), dtype=float)


def _estimator() -> Any:
    from sklearn.linear_model import RidgeCV
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import PolynomialFeatures, StandardScaler

    return make_pipeline(PolynomialFeatures(2), StandardScaler(), RidgeCV(alphas=ALPHAS))


def fit_forward(Y: np.ndarray, A: np.ndarray, actuators: Sequence[str], aus: Sequence[str],
                lo: np.ndarray, hi: np.ndarray, seed: int = 0) -> ForwardModel:
    """Fit ``Y -> A`` (see the module docstring); ``lo``/``hi`` are the actuators' limits."""
    from sklearn.model_selection import KFold, cross_val_predict

    Y = np.asarray(Y, dtype=float)
    A = np.asarray(A, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    hi = np.where(hi > lo, hi, lo + 1.0)
    U = (Y - lo) / (hi - lo)
    r2 = {}
    folds = min(CV_FOLDS, len(U))
    if folds >= 2:
        pred = cross_val_predict(_estimator(), U, A, cv=KFold(folds, shuffle=True, random_state=seed))
        ss = ((A - A.mean(axis=0)) ** 2).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            vals = 1.0 - ((pred - A) ** 2).sum(axis=0) / ss
        r2 = {a: (round(float(v), 3) if np.isfinite(v) else None) for a, v in zip(aus, vals)}
    est = _estimator().fit(U, A)
    return ForwardModel(list(actuators), list(aus), lo, hi, est, r2)


def forward_from_data(data: AuData, seed: int = 0) -> ForwardModel:
    acts = [data.head.actuator(a) for a in data.actuators]
    return fit_forward(data.Y, data.A, data.actuators, data.aus, np.array([a.min for a in acts], float),
                       np.array([a.max for a in acts], float), seed=seed)
