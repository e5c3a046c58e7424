"""Two ways to turn a FACS expression (a :class:`~faceapp.live.expressions.Blend`) into the values of
a head's learned actuators at full intensity.

``paper`` (Heisler & Becker-Asano 2024, after Auflem et al. 2022)
    The expression's AUs at their maximum in the training data, every other AU at its training
    minimum (the ranges stored in the model file), fed to an AUs -> actuators model (the paper's
    AUs+MLP, trained on the dataset, or a given model file of feature kind ``aus``); the prediction
    is clamped to the actuator limits.

``solve`` (ours)
    The forward map actuators -> AUs (:mod:`faceapp.learn.forward`, a Gaussian process) is solved
    for the AU pattern by bounded least squares (``scipy.optimize.least_squares``, trust-region
    reflective, within each actuator's [min, max]).  Only the AUs the head moves count (the
    correlation analysis).  Each AU is measured as its **level**, 0 at its training minimum and 1 at
    its maximum.  The expression's own AUs (goal level ``k``: 1 for a single expression, the summed
    weight in a blend) have the residual ``log((level + EPS) / (k + EPS))``, weighted
    :data:`TARGET_WEIGHT`; every other moved AU (held at its minimum) has ``level``, weighted
    :data:`OTHER_WEIGHT`; a pull toward neutral (:data:`PULL`, on values scaled to 0..1) keeps
    actuators that do not help at rest.  Deterministic: it starts from neutral and from the
    :data:`STARTS` training holds whose predicted AUs match the pattern best, and keeps the lowest
    cost.

    Why the logarithm (a plain ``level - k`` residual was used before): an expression is its AUs
    *together*.  When two of them pull the same actuators opposite ways (sadness's AU1 raises the
    brows, its AU4 lowers them; on this head AU1+4 is brows raised *and* drawn together, each AU
    only part-way), the faces the head can make bow inward between "all AU1" and "all AU4", and a
    squared linear shortfall is then smallest at a corner: AU4 at its maximum and AU1 absent, which
    is not sadness.  On the log scale an absent AU costs ``log(EPS / (1 + EPS))² ≈ 5.7`` and a
    half-reached one ``0.5``, so the solver prefers every AU part-way to one AU fully (a geometric
    mean rather than a sum); with reachable goals the optimum is the same (every residual 0).
    :data:`EPS` = 0.1 bounds the cost of an absent AU.

Both give a ``{actuator: value}`` mapping over the learned actuators; the AUs of the expression that
the head can move are ``reachable`` (the same for both, so their results compare).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from faceapp.learn.correlation_stats import au_names_of
from faceapp.learn.forward import AuData, ForwardModel, forward_from_data
from faceapp.learn.modelfile import Model, load_model
from faceapp.live.expressions import METHODS  # noqa: F401 - the names, where the methods are
from faceapp.live.expressions import Blend
from faceapp.util.errors import UserError

TARGET_WEIGHT = 1.0
OTHER_WEIGHT = 0.5
PULL = 0.02
STARTS = 3
EPS = 0.1


def reachable(blend: Blend, data: AuData) -> list[str]:
    """The expression's AUs that some actuator moves."""
    moved = set(data.moved)
    return [a for a in blend.target_aus if a in moved]


class SolveMethod:
    name = "solve"

    def __init__(self, data: AuData, forward: ForwardModel | None = None, pull: float = PULL):
        self.data = data
        self.forward = forward or forward_from_data(data)
        self.pull = float(pull)
        self.cols = [data.aus.index(a) for a in data.moved]
        self.lo = data.au_min[self.cols]
        self.span = np.maximum(data.au_max[self.cols] - self.lo, 1e-6)
        head = data.head
        self.u_neutral = self.forward.scale(np.array([head.actuator(a).neutral for a in data.actuators]))
        self.u_train = self.forward.scale(data.Y)
        self.describe = {"forward_model": "Gaussian process (ARD RBF + noise), actuators -> AUs",
                         "forward_cv_r2": self.forward.cv_r2, "pull": self.pull, "eps": EPS}

    def residuals(self, blend: Blend, au: np.ndarray) -> np.ndarray:
        """The AU residuals (see the module docstring) of predicted AUs ``au`` ``(n, moved)``."""
        moved = [self.data.aus[c] for c in self.cols]
        goal = blend.weights()
        k = np.array([goal.get(a, 0.0) for a in moved])
        target = k > 0
        level = (np.atleast_2d(au) - self.lo) / self.span
        log_level = np.log((np.maximum(level, 0.0) + EPS) / (k + EPS))
        return np.where(target, TARGET_WEIGHT * log_level, OTHER_WEIGHT * level)

    def full_values(self, blend: Blend) -> dict[str, float]:
        from scipy.optimize import least_squares

        pull = np.sqrt(self.pull)

        def residuals(u: np.ndarray) -> np.ndarray:
            au = self.forward.predict_scaled(u)[0][self.cols]
            return np.concatenate([self.residuals(blend, au)[0], pull * (u - self.u_neutral)])

        pred = self.forward.predict_scaled(self.u_train)[:, self.cols]
        fit = (self.residuals(blend, pred) ** 2).sum(axis=1)
        starts = [self.u_neutral] + [self.u_train[i] for i in np.argsort(fit, kind="stable")[:STARTS]]
        best = None
        for u0 in starts:
            r = least_squares(residuals, np.clip(u0, 0.0, 1.0), bounds=(0.0, 1.0), method="trf")
            if best is None or r.cost < best.cost - 1e-12:
                best = r
        values = self.forward.lo + best.x * (self.forward.hi - self.forward.lo)
        return {a: float(v) for a, v in zip(self.data.actuators, values)}


class PaperMethod:
    name = "paper"

    def __init__(self, model: Model, data: AuData):
        if model.feature_kind != "aus":
            raise UserError(f"the paper method needs a model trained on AUs (`faceapp train DIR --features "
                            f"aus --model mlp`); this one uses {model.feature_kind!r}")
        meta = model.meta
        self.model = model
        self.data = data
        self.aus = au_names_of(meta.get("feature_names") or [])
        ranges = meta.get("feature_ranges") or {}
        self.low = np.asarray(ranges.get("min"), dtype=float).reshape(-1)
        self.high = np.asarray(ranges.get("max"), dtype=float).reshape(-1)
        if self.low.size != len(self.aus) or self.high.size != len(self.aus):
            raise UserError("the AU model has no training ranges for its features; retrain it")
        self.describe = {"model": meta.get("model"), "test_mean_rmse": meta.get("test_mean_rmse"),
                         "excluded_aus": au_names_of(meta.get("excluded_features") or [])}

    def full_values(self, blend: Blend) -> dict[str, float]:
        x = blend.pattern(self.aus, self.low, self.high)
        y = self.model.predict(x)
        head = self.data.head
        return {a: head.actuator(a).clamp(float(v)) for a, v in zip(self.model.actuators, y)
                if a in head.names}


def train_au_model(dataset: str | Path, regressor: str = "mlp", extractor: str | None = None, seed: int = 0,
                   reg: Any = None) -> Model:
    """The paper's AUs -> actuators model, fitted on the dataset's training holds (not saved)."""
    from faceapp.learn.training import train_model

    estimator, meta = train_model(dataset, "aus", regressor, extractor=extractor, seed=seed, reg=reg)
    return Model(estimator, meta, reg=reg)


def make_method(method: str, data: AuData, model: str | Path | None = None, regressor: str = "mlp",
                seed: int = 0, reg: Any = None) -> PaperMethod | SolveMethod:
    """``paper`` (with ``model`` a model file, else an AU model trained now) or ``solve``."""
    if method == "solve":
        return SolveMethod(data)
    if method == "paper":
        m = load_model(model, reg=reg) if model else train_au_model(data.source, regressor, data.extractor,
                                                                    seed, reg)
        return PaperMethod(m, data)
    raise UserError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
