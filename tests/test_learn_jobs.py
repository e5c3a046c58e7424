"""The learning jobs a command or a GUI action runs (:mod:`faceapp.learn.jobs`): train and save one
configuration, evaluate into a report folder, analyse into a folder; their progress and stop flag."""
from __future__ import annotations

import threading

import numpy as np
import pytest
from synthetic_dataset import write_synthetic_dataset

from faceapp.learn import evaluation, jobs
from faceapp.learn.modelfile import load_model
from faceapp.util.errors import UserError


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """40 random holds, no frames: quick to write and to learn from (no appearance features)."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("ds") / "tiny", n_random=40, frames=False)


def test_train_to_file_fits_scores_and_saves(dataset, tmp_path):
    out = tmp_path / "m.faceapp"
    path, meta = jobs.train_to_file(dataset, "aus", "linear", out)
    assert path == out
    assert meta["n_train"] + meta["n_test"] == 40 and meta["n_test"] == 8
    assert meta["excluded_features"] == ["AU10_r"]   # no actuator moves it: left out, as in the paper
    assert meta["test_mean_rmse"] < np.mean(list(meta["baseline_rmse"].values()))
    model = load_model(out)
    assert model.meta["test_rmse"] == meta["test_rmse"]
    # The same configuration scores the same as in an evaluation on the same split.
    data = evaluation.load_training_data(dataset, kinds=("aus",))
    cfg = next(c for c in evaluation.CONFIGURATIONS if c.key == "aus+lr")
    ev = evaluation.evaluate_data(data, configurations=[cfg], sweep_dims=())
    np.testing.assert_allclose(list(meta["test_rmse"].values()), ev.result("aus+lr").rmse, atol=1e-4)


def test_train_to_file_refuses_before_fitting(dataset, tmp_path, monkeypatch):
    from faceapp.learn import training

    def no_fit(*a, **k):
        raise AssertionError("fitted before refusing")

    monkeypatch.setattr(training, "train_model", no_fit)
    existing = tmp_path / "m.faceapp"
    existing.write_bytes(b"precious")
    with pytest.raises(UserError, match="already exists"):
        jobs.train_to_file(dataset, "aus", "linear", existing)
    assert existing.read_bytes() == b"precious"
    with pytest.raises(UserError, match="unknown regressor 'nope'"):
        jobs.train_to_file(dataset, "aus", "nope", tmp_path / "a.faceapp")
    with pytest.raises(UserError, match=r"PCA dimensions \(pca\) must be at least 1"):
        jobs.train_to_file(dataset, "distances", "linear", tmp_path / "b.faceapp", pca=0)
    stop = threading.Event()
    stop.set()
    assert jobs.train_to_file(dataset, "aus", "linear", tmp_path / "c.faceapp", stop=stop) is None
    assert not (tmp_path / "c.faceapp").exists()


def test_evaluate_to_folder_reports_progress_and_stops(dataset, tmp_path):
    stop = threading.Event()
    calls: list[tuple[int, int, str]] = []

    def progress(done: int, total: int, name: str) -> None:
        calls.append((done, total, name))
        stop.set()   # during the first fit: it finishes, the second never starts

    out = tmp_path / "report"
    assert jobs.evaluate_to_folder(dataset, out, on_progress=progress, stop=stop) is None
    assert calls == [(0, evaluation.n_steps(), "AUs + LR")]
    assert not out.exists()   # a stopped evaluation writes no report


def test_analyze_to_folder(dataset):
    res, paths = jobs.analyze_to_folder(dataset)
    assert paths["csv"] == dataset / "analysis" / "correlation.csv" and paths["png"].is_file()
    assert res.n_samples == 40
    with pytest.raises(UserError, match=r"uncorrelated_r must be in \(0, 1\]"):
        jobs.analyze_to_folder(dataset, uncorrelated_r=0.0)
