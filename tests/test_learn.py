"""Training data from datasets, the split by hold, and the regressor plugins."""
from __future__ import annotations

import csv

import numpy as np
import pytest
from synthetic_dataset import random_hold_truth, write_synthetic_dataset

from faceapp.features import kinds as feat
from faceapp.learn import training as learning
from faceapp.util.errors import UserError
from faceapp.data.featurefile import read_features
from faceapp.plugins import registries


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("ds") / "synthetic", n_random=80, fail_every=7,
                                   frames=False)


def test_split_keeps_every_hold_on_one_side():
    # Per-frame rows: 60 holds of 7 frames each, in recording order.
    groups = np.repeat(np.arange(100, 160), 7)
    for seed in range(5):
        train, test = learning.split_by_hold(groups, test_fraction=0.25, seed=seed)
        assert len(train) + len(test) == len(groups)
        assert not set(train) & set(test)
        assert not set(groups[train]) & set(groups[test]), "a hold appears on both sides"
        assert len(set(groups[test])) == 15  # 25% of 60 holds, whole holds only
    a = learning.split_by_hold(groups, 0.25, seed=1)
    b = learning.split_by_hold(groups, 0.25, seed=1)
    c = learning.split_by_hold(groups, 0.25, seed=2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[1], c[1])


def test_split_refuses_bad_fraction_and_too_few_holds():
    with pytest.raises(UserError, match="test fraction"):
        learning.split_by_hold(np.arange(10), test_fraction=1.0)
    with pytest.raises(UserError, match="at least 2 holds"):
        learning.split_by_hold(np.zeros(5, dtype=int))


def test_training_data_is_random_holds_averaged(dataset):
    data = learning.load_training_data(dataset)
    truth = random_hold_truth(dataset)
    aus = data["aus"]
    # Only random holds, one sample each, targets are the commanded learned actuators.
    assert set(aus.holds.tolist()) <= set(truth)
    assert aus.actuators == aus.head.learned_names
    learned = [aus.head.index(n) for n in aus.actuators]
    for h, y in zip(aus.holds, aus.Y):
        np.testing.assert_array_equal(y, truth[int(h)][learned])
    # Features are the mean over the hold's frames that have a face.
    table = read_features(dataset / "features" / "sim.csv")
    with open(dataset / "samples.csv", newline="") as fh:
        steps = np.array([int(r["step"]) for r in csv.DictReader(fh)])
    frames = feat.build("distances", table)
    for i in (0, 5, len(data["distances"]) - 1):
        rows = np.flatnonzero(steps == data["distances"].holds[i])
        ok = np.isfinite(frames[rows]).all(axis=1)
        np.testing.assert_allclose(data["distances"].X[i], frames[rows][ok].mean(axis=0))
    assert data["distances"].X.shape[1] == 2278 and data["landmarks"].X.shape[1] == 204


def test_unknown_feature_kind_lists_the_registered_ones(dataset):
    with pytest.raises(UserError, match="unknown feature kind 'pixels'; known: appearance, aus, distances, landmarks"):
        learning.load_training_data(dataset, kinds=("pixels",))


def test_appearance_needs_the_frames(dataset):
    """The synthetic dataset here was written without frame files: the kind says what is missing."""
    with pytest.raises(UserError, match="frame file .* is missing; the appearance features need the dataset's frames"):
        learning.load_training_data(dataset, kinds=("appearance",))


def test_holds_without_a_face_are_dropped_and_counted(tmp_path):
    # Every frame fails: nothing to learn, and the message says why.
    ds = write_synthetic_dataset(tmp_path / "noface", n_random=12, fail_every=1, frames=False)
    with pytest.raises(UserError, match="have a detected face"):
        learning.load_training_data(ds, kinds=("aus",))
    # hold_frames=1 with every 3rd frame failing: some random holds have no face at all.
    ds = write_synthetic_dataset(tmp_path / "some", n_random=60, hold_frames=1, interp_steps=1, fail_every=3,
                                 frames=False)
    d = learning.load_training_data(ds, kinds=("aus",))["aus"]
    assert d.dropped_holds > 0
    assert len(d) + d.dropped_holds == 60
    assert np.isfinite(d.X).all()


def test_extractor_choice_and_missing_features(dataset, tmp_path):
    ds = learning.open_dataset(dataset)
    assert learning.choose_extractor(ds) == "sim"
    with pytest.raises(UserError, match="faceapp extract"):
        learning.choose_extractor(ds, "dlib68")
    bare = write_synthetic_dataset(tmp_path / "bare", n_random=12, frames=False)
    (bare / "features" / "sim.csv").unlink()
    with pytest.raises(UserError, match="no features yet"):
        learning.load_training_data(bare)


def test_incomplete_feature_file_is_refused(tmp_path):
    ds = write_synthetic_dataset(tmp_path / "cut", n_random=12, frames=False)
    f = ds / "features" / "sim.csv"
    lines = f.read_text().splitlines(keepends=True)
    f.write_text("".join(lines[:-10]))
    with pytest.raises(UserError, match="extraction is incomplete"):
        learning.load_training_data(ds)


def test_common_holds_line_kinds_up():
    from synthetic_dataset import alab_head

    head = alab_head()
    k = len(head.learned_names)
    a = learning.TrainingData(np.arange(5.0)[:, None], np.zeros((5, k)), np.array([1, 3, 5, 7, 9]),
                              head.learned_names, "aus", ["AU01_r"], "sim", head, "x")
    b = learning.TrainingData(np.arange(3.0)[:, None], np.zeros((3, k)), np.array([9, 3, 4]),
                              head.learned_names, "distances", ["d_0_1"], "sim", head, "x")
    out = learning.common_holds({"aus": a, "distances": b})
    assert out["aus"].holds.tolist() == [3, 9] == out["distances"].holds.tolist()
    assert out["aus"].X[:, 0].tolist() == [1.0, 4.0]
    assert out["distances"].X[:, 0].tolist() == [1.0, 0.0]


def test_regressor_plugins_are_registered():
    names = set(registries().regressors.names())
    assert {"linear", "ridge", "svr", "mlp", "gp", "mean"} <= names
    import faceapp_regressors

    grid = faceapp_regressors.MLP_GRID
    assert {k.rsplit("__", 1)[-1] for k in grid} == {"hidden_layer_sizes", "activation", "alpha",
                                                   "learning_rate_init"}


@pytest.mark.parametrize("model,pca", [("linear", None), ("ridge", None), ("svr", None), ("gp", None),
                                       ("linear", 8), ("gp", 8)])
def test_every_regressor_learns_the_synthetic_face(dataset, model, pca):
    d = learning.load_training_data(dataset, kinds=("aus",))["aus"]
    train, test = learning.split_by_hold(d.holds, 0.25, seed=0)
    fitted = learning.fit_model(model, d.X[train], d.Y[train], pca=pca, seed=0)
    rmse = learning.rmse_per_actuator(d.Y[test], learning.predict(fitted.estimator, d.X[test]))
    base = learning.fit_model("mean", d.X[train], d.Y[train])
    base_rmse = learning.rmse_per_actuator(d.Y[test], learning.predict(base.estimator, d.X[test]))
    assert rmse.shape == (len(d.actuators),)
    assert rmse.mean() < 0.6 * base_rmse.mean(), (model, rmse, base_rmse)
    # (the mlp grid search is exercised by the evaluation tests, on the paper's AU configuration)


def test_fit_model_checks_pca_and_model_names(dataset):
    d = learning.load_training_data(dataset, kinds=("aus",))["aus"]
    with pytest.raises(UserError, match="PCA dimensions must be between 1 and .*got 40"):
        learning.fit_model("linear", d.X, d.Y, pca=40)
    with pytest.raises(UserError, match="unknown regressor 'nope'"):
        learning.fit_model("nope", d.X, d.Y)


def test_rmse_per_actuator():
    y = np.array([[0.0, 10.0], [2.0, 10.0]])
    p = np.array([[1.0, 13.0], [1.0, 7.0]])
    np.testing.assert_allclose(learning.rmse_per_actuator(y, p), [1.0, 3.0])
