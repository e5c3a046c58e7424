"""The learning stage's jobs, start to finish: what one command (``faceapp train``, ``evaluate``,
``analyze``) or one GUI action runs.  Each reads a dataset, computes, and writes its files; the
adapters only parse or show.

Long jobs accept ``on_progress`` (called before each fit) and ``stop`` (a ``threading.Event``,
checked between fits and before anything is written): when ``stop`` is set the job returns ``None``
and writes nothing, so a GUI worker can cancel it without leaving half a report or model behind.
A fit already running is not interrupted (scikit-learn cannot be stopped midway).
"""
from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, Callable

from faceapp.learn import evaluation, report, training
from faceapp.learn.correlation import analyze_dataset, write_analysis
from faceapp.learn.correlation_stats import ENTANGLED_R, UNCORRELATED_R, Analysis
from faceapp.learn.evaluation import Evaluation
from faceapp.learn.modelfile import check_model_out, save_model
from faceapp.plugins import Registries, registries
from faceapp.util.errors import UserError

OnFit = Callable[[int, int, str], None]
"""``on_progress(done, total, name)``: ``done`` of ``total`` fits finished, ``name`` starts now."""


class _Stopped(Exception):
    """Raised inside a job when its ``stop`` event is set (never leaves this module)."""


def _check(stop: threading.Event | None) -> None:
    if stop is not None and stop.is_set():
        raise _Stopped


def analyze_to_folder(dataset: str | Path, out: str | Path | None = None, extractor: str | None = None,
                      uncorrelated_r: float = UNCORRELATED_R, entangled_r: float = ENTANGLED_R
                      ) -> tuple[Analysis, dict[str, Path]]:
    """The actuator x AU correlations of a dataset, written to ``out`` (default ``DATASET/analysis``):
    the analysis and its files by role (see :func:`faceapp.learn.correlation.write_analysis`)."""
    for name, value in (("uncorrelated_r", uncorrelated_r), ("entangled_r", entangled_r)):
        if not 0.0 < value <= 1.0:
            raise UserError(f"the threshold {name} must be in (0, 1], got {value}")
    res = analyze_dataset(dataset, extractor=extractor, uncorrelated_r=uncorrelated_r, entangled_r=entangled_r)
    folder = Path(out) if out is not None else Path(dataset) / "analysis"
    return res, write_analysis(res, folder)


def evaluate_to_folder(dataset: str | Path, out: str | Path | None = None, extractor: str | None = None,
                       seed: int = 0, test_fraction: float = 0.2, analysis_png: str | None = None,
                       on_progress: OnFit | None = None, stop: threading.Event | None = None,
                       reg: Any = None, jobs: int | None = None, scheduler: str | None = None
                       ) -> tuple[Evaluation, dict[str, Path]] | None:
    """Evaluate every configuration on a dataset and write the report to ``out`` (default
    ``DATASET/evaluation``): the evaluation and the report's files by role
    (:func:`faceapp.learn.report.write_report`); ``None`` when stopped.

    ``analysis_png`` names a correlation heatmap in the same folder for the report to show.
    ``on_progress`` gets :func:`faceapp.learn.evaluation.n_steps` as its total.  ``jobs``: processes
    for the fits (:func:`faceapp.learn.evaluation.evaluate_data`); ``scheduler``: the address of a
    Dask scheduler to run them on instead (:func:`faceapp.learn.parallel.cluster`)."""
    from faceapp.learn.parallel import cluster

    training.check_seed(seed)  # before any data is read
    total = evaluation.n_steps()
    fits = [0]

    def step(name: str) -> None:
        _check(stop)
        if on_progress is not None:
            on_progress(fits[0], total, name)
        fits[0] += 1

    try:
        _check(stop)
        with cluster(scheduler) as client:
            # on a cluster the fits always go through joblib, to every worker of the cluster
            ev = evaluation.evaluate_dataset(dataset, extractor, seed=seed, test_fraction=test_fraction, step=step,
                                             reg=reg, jobs=max(2, jobs or 0) if client is not None else jobs)
        _check(stop)
    except _Stopped:
        return None
    folder = Path(out) if out is not None else Path(dataset) / "evaluation"
    return ev, report.write_report(ev, folder, analysis_png=analysis_png)


def train_to_file(dataset: str | Path, features: str, model: str, out: str | Path, pca: int | None = None,
                  extractor: str | None = None, seed: int = 0, test_fraction: float = 0.2,
                  keep_all_aus: bool = False, overwrite: bool = False, reg: Registries | None = None,
                  stop: threading.Event | None = None) -> tuple[Path, dict[str, Any]] | None:
    """Train one configuration on a dataset's training holds, score it on the held-out holds and
    save it as a model file: ``(model file, its metadata)``; ``None`` when stopped (nothing written).

    Everything that can be refused is refused before the features are read and the model fitted:
    an unusable ``out`` (an existing file unless ``overwrite``), an unknown ``model``, a ``pca``
    below 1.  With ``features="aus"`` the AUs no actuator moves on the training holds are left out,
    as in the paper, unless ``keep_all_aus`` (see :func:`faceapp.learn.training.train_model`)."""
    path = check_model_out(out, overwrite=overwrite)
    training.check_seed(seed)
    reg = reg or registries()
    reg.regressors.get(model)  # unknown names fail here, listing the known ones
    if pca is not None and pca < 1:
        raise UserError(f"the number of PCA dimensions (pca) must be at least 1, got {pca}")
    try:
        _check(stop)
        estimator, meta = training.train_model(dataset, features, model, pca=pca, extractor=extractor, seed=seed,
                                               test_fraction=test_fraction, keep_all_aus=keep_all_aus, reg=reg)
        _check(stop)
    except _Stopped:
        return None
    save_model(path, estimator, meta, overwrite=overwrite)
    return path, meta
