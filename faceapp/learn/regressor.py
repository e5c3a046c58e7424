"""Regressor kinds: factories of scikit-learn pipelines from features to actuator values.

``build(pca=None, seed=0)`` returns an unfitted estimator (normally a ``Pipeline`` of scaling,
optional PCA and the model) that predicts every learned actuator at once (multi-output).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable


@dataclass(frozen=True)
class RegressorKind:
    name: str
    description: str
    build: Callable[..., Any]
