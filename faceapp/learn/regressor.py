"""Regressor kinds: factories of scikit-learn pipelines from features to actuator values.

``build(pca=None, seed=0)`` returns an unfitted estimator (normally a ``Pipeline`` of scaling,
optional PCA and the model) that predicts every learned actuator at once (multi-output).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class RegressorKind:
    """A registered regressor (what a ``faceapp_regressors`` hookimpl returns)."""

    name: str
    description: str
    build: Callable[..., Any]
    skops_types: tuple[str, ...] = ()
    """Fully qualified names of the types a fitted model of this kind holds beyond skops' defaults
    (scikit-learn estimators and numpy arrays), e.g. an optimiser's state or a kernel class.  A model
    file is loaded only if every type it names is a default or declared by a registered kind
    (:func:`faceapp.learn.modelfile.allowed_types`); list exactly what
    ``skops.io.get_untrusted_types`` reports for a saved model, and nothing that can run code
    (functions, ``eval``-like callables)."""
