"""Evaluating a dataset: the paper's configurations, the baseline and ours, fitted and scored on one
split by hold, and the PCA sweep.  The report (table, verdicts, files, plots) is
:mod:`faceapp.learn.report`; :func:`faceapp.learn.jobs.evaluate_to_folder` runs both.

Configurations (Heisler & Becker-Asano 2024, Table 2), all on one train/test split by hold:

=================  ==========  =======================================================================
key                features    model
=================  ==========  =======================================================================
``aus+lr``         aus         linear regression
``aus+mlp``        aus         MLP with grid search (Auflem et al. 2022; grid in ``faceapp_regressors``)
``landmarks+lr``   landmarks   PCA to 17 dimensions, linear regression
``distances+lr``   distances   PCA to 27 dimensions, linear regression
``mean``           -           predicts the training mean of each actuator (the floor)
``distances+ridge`` distances  all 2278 distances, ridge regression (penalty by leave-one-out CV on
                               the training set): our best model on landmarks, the kind of input that
                               can come from a human face when mirroring
``ours``           appearance  the face's grey-level appearance aligned by its landmarks
                               (:mod:`faceapp.learn.training`, "appearance"), ridge regression
=================  ==========  =======================================================================

Why appearance: on the simulated head the extractor's landmark error (dlib68) is about as large as
what the actuators do to the landmarks, so every landmark model levels off near the same RMSE
(linear, ridge, SVR, MLP, GP and stacked models were all tried); the pixels keep what the landmarks
lose.  The fit uses only training holds; the crop geometry comes from the neutral holds.

As in the paper, the AU configurations leave out the AUs that no actuator moves (AU10 on the
paper's head); here they are found on the *training* holds only
(:mod:`faceapp.learn.correlation_stats`), so the test set never influences training.  The PCA sweep
fits distances + LR for 3, 5, ..., 39 dimensions (the paper's "every second value from 3 to 40") and
plots test RMSE against dimensions.  Like the paper's choice of 27 this sweep looks at the test set,
so it is reported, not used to pick a model.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from faceapp import __version__
from faceapp.learn.correlation_stats import unmoved_au_columns
from faceapp.learn.paper import PAPER_ACTUATORS, PAPER_MEAN_BASELINE, PAPER_RMSE
from faceapp.learn.training import (APPEARANCE, PAPER_KINDS, TrainingData, build_model, choose_extractor,
                                    common_holds, fit_model, load_training_data, open_dataset, predict, read_feature_table,
                                    rmse_per_actuator, split_by_hold)
from faceapp.util.errors import UserError

SWEEP_DIMS: tuple[int, ...] = tuple(range(3, 41, 2))
"""PCA dimensions of the distances + LR sweep: 3, 5, ..., 39."""


@dataclass(frozen=True)
class Configuration:
    """One feature kind and model to fit, with what the table calls it."""

    key: str
    label: str
    features: str
    model: str
    pca: int | None = None
    role: str = "paper"          # paper | baseline | ours
    drop_uncorrelated_aus: bool = False
    description: str = ""


CONFIGURATIONS: tuple[Configuration, ...] = (
    Configuration("aus+lr", "AUs + LR", "aus", "linear", drop_uncorrelated_aus=True),
    Configuration("aus+mlp", "AUs + MLP", "aus", "mlp", drop_uncorrelated_aus=True),
    Configuration("landmarks+lr", "Landm. + PCA17 + LR", "landmarks", "linear", 17),
    Configuration("distances+lr", "Dist. + PCA27 + LR", "distances", "linear", 27),
    Configuration("mean", "mean", "aus", "mean", role="baseline",
                  description="baseline: the training mean of each actuator"),
    Configuration("distances+ridge", "Dist. + ridge", "distances", "ridge", role="ours",
                  description="all 2278 distances, ridge regression: our best landmark-only model"),
    Configuration("ours", "ours (appearance)", "appearance", "ridge", role="ours",
                  description="grey face appearance aligned by the landmarks, hold-averaged, ridge regression"),
)


@dataclass
class ConfigResult:
    """One configuration fitted on the training holds and scored on the test holds."""

    config: Configuration
    rmse: np.ndarray                 # (k,) per learned actuator
    fit_seconds: float
    n_features: int
    best_params: dict[str, Any] = field(default_factory=dict)
    excluded: list[str] = field(default_factory=list)

    @property
    def mean(self) -> float:
        return float(np.mean(self.rmse))


@dataclass
class Evaluation:
    """Every configuration's test RMSE on one split of one dataset, and the PCA sweep."""

    dataset: str
    head: str
    extractor: str
    actuators: list[str]
    labels: list[str]
    n_train: int
    n_test: int
    seed: int
    test_fraction: float
    dropped_holds: int
    results: list[ConfigResult]
    sweep_dims: list[int]
    sweep_rmse: np.ndarray           # (len(sweep_dims), k)
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)   # configurations left out, and why

    def result(self, key: str) -> ConfigResult:
        for r in self.results:
            if r.config.key == key:
                return r
        raise KeyError(key)

    def has(self, key: str) -> bool:
        """Whether a configuration was evaluated (one is left out when its features are missing)."""
        return any(r.config.key == key for r in self.results)

    def paper(self, key: str) -> list[float | None]:
        """The paper's figure for each of our actuators (None where the paper has none)."""
        table = PAPER_RMSE.get(key)
        if table is None:
            return [None] * len(self.actuators)
        return [table.get(PAPER_ACTUATORS.get(a, -1)) for a in self.actuators]

    def paper_mean(self, key: str) -> float | None:
        """The paper's mean RMSE of a configuration, when it has figures and they compare."""
        ps = [p for p in self.paper(key) if p is not None]
        return float(np.mean(ps)) if ps and self.paper_comparable else None

    @property
    def paper_comparable(self) -> bool:
        """Whether the learned actuators are the paper's nine (so the paper's means compare)."""
        return sorted(self.actuators) == sorted(PAPER_ACTUATORS)

    @property
    def baseline(self) -> ConfigResult:
        return self.result("mean")

    def beats_baseline(self, key: str) -> bool:
        """Whether a configuration has a lower RMSE than the baseline on every actuator."""
        return bool(np.all(self.result(key).rmse < self.baseline.rmse))

    @property
    def best(self) -> ConfigResult:
        return min((r for r in self.results if r.config.role != "baseline"), key=lambda r: r.mean)

    @property
    def ratio_ours_to_distances(self) -> float | None:
        if not (self.has("ours") and self.has("distances+lr")):
            return None
        return self.result("ours").mean / self.result("distances+lr").mean

    def to_dict(self) -> dict[str, Any]:
        configs = {}
        for r in self.results:
            paper = self.paper(r.config.key)
            has_paper = any(p is not None for p in paper)
            paper_mean = self.paper_mean(r.config.key)
            configs[r.config.key] = {
                "label": r.config.label, "role": r.config.role, "features": r.config.features,
                "model": r.config.model, "pca": r.config.pca, "n_features": r.n_features,
                "excluded_features": r.excluded, "best_params": jsonable(r.best_params),
                "fit_seconds": round(r.fit_seconds, 3),
                "rmse": {a: round(float(v), 4) for a, v in zip(self.actuators, r.rmse)},
                "mean_rmse": round(r.mean, 4),
                "beats_baseline_on_every_actuator": self.beats_baseline(r.config.key)
                if r.config.role != "baseline" else None,
                "paper_rmse": {a: p for a, p in zip(self.actuators, paper)} if has_paper else None,
                "paper_mean_rmse": None if paper_mean is None else round(paper_mean, 2),
            }
        return {
            "dataset": self.dataset, "head": self.head, "extractor": self.extractor,
            "app_version": __version__, "seed": self.seed, "test_fraction": self.test_fraction,
            "n_train_holds": self.n_train, "n_test_holds": self.n_test, "dropped_holds": self.dropped_holds,
            "actuators": self.actuators, "actuator_labels": self.labels,
            "configurations": configs,
            "best": self.best.config.key,
            "ours_vs_distances_pca27": None if self.ratio_ours_to_distances is None
            else round(self.ratio_ours_to_distances, 4),
            "notes": list(self.notes),
            "pca_sweep": {
                "features": "distances", "model": "linear", "dims": self.sweep_dims,
                "mean_rmse": [round(float(v), 4) for v in self.sweep_rmse.mean(axis=1)],
                "rmse": {a: [round(float(v), 4) for v in self.sweep_rmse[:, i]]
                         for i, a in enumerate(self.actuators)},
            },
            "paper_mean_baseline": PAPER_MEAN_BASELINE,
            "seconds": round(self.seconds, 2),
        }


def jsonable(obj: Any) -> Any:
    """Model settings as JSON values: NumPy scalars as numbers, anything else unknown as text."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (int, float, str, bool)) or obj is None:
        return obj
    return str(obj)


Step = Callable[[str], None]
"""Called with a fit's name just before it starts (for a progress line)."""


def fit_configuration(cfg: Configuration, data: TrainingData, train: np.ndarray, test: np.ndarray,
                      seed: int = 0, reg: Any = None, unmoved: Sequence[str] | None = None,
                      n_jobs: int | None = None) -> ConfigResult:
    """Fit one configuration on the ``train`` rows of ``data`` and score it on the ``test`` rows.

    A configuration that drops the AUs no actuator moves leaves out ``unmoved`` (found on the
    training rows here when not given, so the test set never decides what the model sees).
    The PCA size is capped at what the training rows and features allow; ``n_jobs`` replaces a
    grid search's own parallelism (:func:`faceapp.learn.training.fit_model`)."""
    excluded: list[str] = []
    if cfg.drop_uncorrelated_aus:
        if unmoved is None:
            unmoved = unmoved_au_columns(data.Y[train], data.X[train], data.actuators, data.feature_names)
        excluded = [n for n in data.feature_names if n in unmoved]
        data = data.without_features(excluded)
    X, Y = data.X, data.Y
    pca = cfg.pca if cfg.pca is None else min(cfg.pca, len(train), X.shape[1])
    fitted = fit_model(cfg.model, X[train], Y[train], pca=pca, seed=seed, reg=reg, n_jobs=n_jobs)
    rmse = rmse_per_actuator(Y[test], predict(fitted.estimator, X[test]))
    return ConfigResult(cfg, rmse, fitted.fit_seconds, int(X.shape[1]), fitted.best_params, excluded)


def _sweep_fit(X: np.ndarray, Y: np.ndarray, train: np.ndarray, test: np.ndarray, n: int, seed: int,
               reg: Any = None) -> np.ndarray:
    """One point of the PCA sweep: distances + PCA ``n`` + LR, test RMSE per actuator."""
    fitted = fit_model("linear", X[train], Y[train], pca=n, seed=seed, reg=reg)
    return rmse_per_actuator(Y[test], predict(fitted.estimator, X[test]))


def _searches(cfg: Configuration, reg: Any = None) -> bool:
    """Whether a configuration's model is a grid search (its candidate fits are the parallel work)."""
    return "n_jobs" in build_model(cfg.model, pca=cfg.pca, reg=reg).get_params(deep=False)


def evaluate_data(data: dict[str, TrainingData], seed: int = 0, test_fraction: float = 0.2,
                  configurations: Sequence[Configuration] = CONFIGURATIONS,
                  sweep_dims: Sequence[int] = SWEEP_DIMS, step: Step | None = None, reg: Any = None,
                  jobs: int | None = None) -> Evaluation:
    """Fit and score every configuration on one split by hold of already-loaded training data.

    ``jobs=None`` fits one after the other in this process, a grid search with its regressor's own
    ``n_jobs``; ``jobs=1`` the same with every grid search on one process too; ``jobs > 1`` runs the fits through joblib: first every configuration without a grid search and
    every point of the PCA sweep, ``jobs`` at a time (worker processes, or the Dask cluster when
    called inside :func:`faceapp.learn.parallel.cluster`); then each grid search with its candidate
    fits ``jobs`` at a time.  The results do not depend on ``jobs`` (every fit is seeded, BLAS runs
    on one thread).  Workers look regressors up in the installed plugins, so ``reg`` is used only
    with ``jobs`` ``None`` or 1, when ``step`` is called before each fit; otherwise it is called as
    each fit of the batch finishes, then before each grid search."""
    t0 = time.perf_counter()
    notes = [f"{c.label} left out: no {c.features} features" for c in configurations if c.features not in data]
    configurations = [c for c in configurations if c.features in data]
    if sweep_dims and "distances" not in data:
        notes.append("PCA sweep left out: no distances features")
        sweep_dims = ()
    if not configurations:
        raise ValueError("no configuration has its features in the training data")
    needed = sorted({c.features for c in configurations} | ({"distances"} if sweep_dims else set()))
    data = common_holds({k: data[k] for k in needed})
    first = data[needed[0]]
    train, test = split_by_hold(first.holds, test_fraction, seed)
    Y = first.Y
    limit = len(train)
    unmoved: list[str] | None = None
    for cfg in configurations:
        if cfg.drop_uncorrelated_aus:
            d = data[cfg.features]
            unmoved = unmoved_au_columns(Y[train], d.X[train], d.actuators, d.feature_names)
            break
    dims = [n for n in sweep_dims if n <= min(limit, data["distances"].X.shape[1])] if sweep_dims else []
    sweep = np.zeros((len(dims), Y.shape[1]))
    if jobs is None or jobs <= 1:
        results: list[ConfigResult] = []
        for cfg in configurations:
            if step:
                step(cfg.label)
            results.append(fit_configuration(cfg, data[cfg.features], train, test, seed=seed, reg=reg,
                                             unmoved=unmoved, n_jobs=None if jobs is None else 1))
        for i, n in enumerate(dims):
            if step:
                step(f"PCA sweep: distances + PCA{n} + LR")
            sweep[i] = _sweep_fit(data["distances"].X, Y, train, test, n, seed, reg=reg)
    else:
        results, sweep = _evaluate_parallel(configurations, dims, data, Y, train, test, seed, unmoved, jobs, step)
    head = first.head
    return Evaluation(
        dataset=first.source, head=head.name, extractor=first.extractor, actuators=list(first.actuators),
        labels=[head.actuator(a).label for a in first.actuators], n_train=len(train), n_test=len(test),
        seed=seed, test_fraction=test_fraction,
        dropped_holds=max(dd.dropped_holds for dd in data.values()), results=results,
        sweep_dims=list(dims), sweep_rmse=sweep, seconds=time.perf_counter() - t0, notes=notes)


def _evaluate_parallel(configurations: Sequence[Configuration], dims: Sequence[int], data: dict[str, TrainingData],
                       Y: np.ndarray, train: np.ndarray, test: np.ndarray, seed: int, unmoved: list[str] | None,
                       jobs: int, step: Step | None) -> tuple[list[ConfigResult], np.ndarray]:
    from joblib import Parallel, delayed

    from faceapp.learn.parallel import uses_cluster

    n_jobs = -1 if uses_cluster() else jobs
    search = [c for c in configurations if _searches(c)]
    batch = [c for c in configurations if c not in search]
    calls = [delayed(fit_configuration)(c, data[c.features], train, test, seed=seed, unmoved=unmoved, n_jobs=1)
             for c in batch]
    labels = [c.label for c in batch]
    X = data["distances"].X if dims else None
    calls += [delayed(_sweep_fit)(X, Y, train, test, n, seed) for n in dims]
    labels += [f"PCA sweep: distances + PCA{n} + LR" for n in dims]
    by_key: dict[str, ConfigResult] = {}
    sweep = np.zeros((len(dims), Y.shape[1]))
    out = Parallel(n_jobs=n_jobs, return_as="generator")(calls)
    for i, res in enumerate(out):
        if step:
            step(labels[i])
        if i < len(batch):
            by_key[batch[i].key] = res
        else:
            sweep[i - len(batch)] = res
    for c in search:
        if step:
            step(c.label)
        by_key[c.key] = fit_configuration(c, data[c.features], train, test, seed=seed, unmoved=unmoved,
                                          n_jobs=n_jobs)
    return [by_key[c.key] for c in configurations], sweep


def n_steps(configurations: Sequence[Configuration] = CONFIGURATIONS,
            sweep_dims: Sequence[int] = SWEEP_DIMS) -> int:
    """How many fits :func:`evaluate_data` reports through ``step`` (for a progress bar)."""
    return len(configurations) + len(sweep_dims)


def load_data(path: str | Path, extractor: str | None = None) -> tuple[dict[str, TrainingData], list[str]]:
    """Every feature kind of a dataset (the feature file is read once) and notes on what is missing.

    Without frames (say, a dataset of OpenFace CSVs only) the appearance features cannot be built:
    the paper's configurations are still evaluated and the note says why ours is not.
    """
    ds = open_dataset(path)
    extractor = choose_extractor(ds, extractor)
    table = read_feature_table(ds, extractor)
    data = load_training_data(path, kinds=PAPER_KINDS, extractor=extractor, ds=ds, table=table)
    notes = []
    try:
        data.update(load_training_data(path, kinds=(APPEARANCE,), extractor=extractor, ds=ds, table=table))
    except UserError as exc:
        notes.append(f"appearance features unavailable: {exc}")
    return data, notes


def evaluate_dataset(path: str | Path, extractor: str | None = None, seed: int = 0,
                     test_fraction: float = 0.2, step: Step | None = None, reg: Any = None,
                     jobs: int | None = None) -> Evaluation:
    """Load a dataset's features and evaluate every configuration (``seconds``: both together);
    ``jobs``: see :func:`evaluate_data`."""
    t0 = time.perf_counter()
    data, notes = load_data(path, extractor)
    ev = evaluate_data(data, seed=seed, test_fraction=test_fraction, step=step, reg=reg, jobs=jobs)
    ev.notes[:0] = notes
    ev.seconds = time.perf_counter() - t0
    return ev

