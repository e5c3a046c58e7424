"""The forward map of a head: actuator values -> AU intensities, learned on a dataset.

The paper learns the inverse (AUs -> actuator values), which is ill posed: many faces give the same
AU estimates and many AU patterns are no face the head can make.  The forward direction is well
posed (one actuator setting gives one face), smooth and small (9 inputs, a few hundred holds), so a
Gaussian process fits it: an RBF kernel with one length scale per actuator (ARD, on values scaled
to 0..1 by the head's limits) plus a white-noise term, hyperparameters by maximum marginal
likelihood, every AU standardised; one kernel for the upper-face AUs and one for the mouth and jaw
AUs (:func:`fit_forward` says why), only the AUs the head moves.  A few seconds.

Why not the quadratic response surface (degree-2 polynomial ridge) used before: the AU estimates
are clipped at 0 (dlib68's are changes against neutral, so most AUs sit at 0 over half the
actuator range) and a quadratic cannot bend that sharply.  It was fair on average (5-fold R²
0.82 over the 15 moved AUs of the 200-pose simulated dataset; this model 0.88, AU01 0.89 -> 0.95,
AU07 0.91 -> 0.97) but wrong where expressions live, at the edges of the range: it predicted AU04
+0.9 for ``eyebrow_up`` at its maximum alone (the rendered face: 0), and AU01 +0.1 for brows raised
and drawn together (rendered: +0.5), so the solver could not find sadness's AU1+4.
:func:`fit_forward` reports the cross-validated R² of each fitted AU.

:class:`AuData` is what the expression methods need from a dataset: the hold-averaged AU
intensities of its random holds and the commanded values, the AUs the head moves (the
correlation analysis of :mod:`faceapp.learn.correlation_stats`: an AU no actuator correlates
with is not reachable), and each AU's training range.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from faceapp.hardware.head import Head
from faceapp.learn.correlation_stats import Analysis, analyze_arrays, au_names_of
from faceapp.learn.training import load_training_data

CV_FOLDS = 5
LENGTH_SCALE = 0.5         # starting length scale, in units of an actuator's full range
LENGTH_BOUNDS = (1e-2, 1e2)
CONSTANT_BOUNDS = (1e-3, 1e3)
NOISE = 0.05               # starting noise variance (of standardised AUs)
NOISE_BOUNDS = (1e-5, 1.0)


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


def _estimator(n_inputs: int) -> Any:
    """A Gaussian process on inputs already scaled to 0..1 (see the module docstring).  The
    optimiser starts from one fixed point and has no random restarts, so the fit is deterministic."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    kernel = (ConstantKernel(1.0, CONSTANT_BOUNDS) * RBF(np.full(n_inputs, LENGTH_SCALE), LENGTH_BOUNDS)
              + WhiteKernel(NOISE, NOISE_BOUNDS))
    return GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=0, random_state=0)


UPPER_FACE = ("AU01", "AU02", "AU04", "AU05", "AU06", "AU07", "AU09", "AU45")
"""Brows, lids, cheeks and nose: one kernel; the mouth and jaw AUs another (see :func:`fit_forward`)."""


class _Parts:
    """Estimators of groups of AU columns; the columns of no group are predicted as their mean."""

    def __init__(self, parts: list[tuple[Any, list[int]]], mean: np.ndarray):
        self.parts, self.mean = parts, mean

    def predict(self, U: np.ndarray) -> np.ndarray:
        out = np.tile(self.mean, (len(U), 1))
        for est, cols in self.parts:
            out[:, cols] = np.asarray(est.predict(U), dtype=float).reshape(len(U), len(cols))
        return out


def fit_forward(Y: np.ndarray, A: np.ndarray, actuators: Sequence[str], aus: Sequence[str],
                lo: np.ndarray, hi: np.ndarray, seed: int = 0, fit_aus: Sequence[str] | None = None
                ) -> ForwardModel:
    """Fit ``Y -> A`` (see the module docstring); ``lo``/``hi`` are the actuators' limits.

    Only the ``fit_aus`` columns (default: all) are fitted, and only they get a cross-validated R²;
    the others are predicted as their mean.  Why: a kernel is shared by the AUs it fits, and AUs no
    actuator moves are pure noise that would pull its noise level up and its length scales out.
    For the same reason the upper-face AUs (:data:`UPPER_FACE`) and the others get a kernel each:
    with one kernel for all, the short length scales the mouth AUs need along the mouth actuators
    let the brow AUs follow noise along them too (the model then thought ``mouth_corner_back``
    raised AU04; on the rendered face it lowers dlib68's AU04 estimate a little).
    """
    from sklearn.exceptions import ConvergenceWarning

    Y = np.asarray(Y, dtype=float)
    A = np.asarray(A, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    hi = np.where(hi > lo, hi, lo + 1.0)
    U = (Y - lo) / (hi - lo)
    names = list(aus)
    chosen = [a for a in names if fit_aus is None or a in set(fit_aus)]
    groups = [[names.index(a) for a in chosen if a in UPPER_FACE],
              [names.index(a) for a in chosen if a not in UPPER_FACE]]
    parts, r2 = [], {}
    with warnings.catch_warnings():
        # a length scale at its bound (an actuator that does not matter) is an answer, not a problem
        warnings.simplefilter("ignore", ConvergenceWarning)
        for cols in (g for g in groups if g):
            est, part_r2 = _fit(U, A[:, cols], [names[c] for c in cols], seed)
            parts.append((est, cols))
            r2.update(part_r2)
    r2 = {a: r2[a] for a in names if a in r2}
    return ForwardModel(list(actuators), names, lo, hi, _Parts(parts, A.mean(axis=0)), r2)


def _fit(U: np.ndarray, A: np.ndarray, aus: Sequence[str], seed: int) -> tuple[Any, dict[str, float]]:
    from sklearn.model_selection import KFold, cross_val_predict

    r2: dict[str, float] = {}
    folds = min(CV_FOLDS, len(U))
    if folds >= 2:
        pred = cross_val_predict(_estimator(U.shape[1]), U, A, cv=KFold(folds, shuffle=True, random_state=seed))
        ss = ((A - A.mean(axis=0)) ** 2).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            vals = 1.0 - ((pred - A) ** 2).sum(axis=0) / ss
        r2 = {a: round(float(v), 3) for a, v in zip(aus, vals) if np.isfinite(v)}
    return _estimator(U.shape[1]).fit(U, A), r2


def forward_from_data(data: AuData, seed: int = 0) -> ForwardModel:
    """The forward model of the AUs the head moves (the others: their mean)."""
    acts = [data.head.actuator(a) for a in data.actuators]
    return fit_forward(data.Y, data.A, data.actuators, data.aus, np.array([a.min for a in acts], float),
                       np.array([a.max for a in acts], float), seed=seed, fit_aus=data.moved)
