"""`faceapp evaluate`: the paper's configurations, the baseline and ours, the PCA sweep, the table
beside the paper's figures, and the report files."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from synthetic_dataset import write_synthetic_dataset

from faceapp.learn import evaluation, report
from faceapp.cli import cmd_learn, main


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("ds") / "synthetic", n_random=100, fail_every=11)


@pytest.fixture(scope="module")
def evaluated(dataset, tmp_path_factory):
    """One evaluation through the code path of `faceapp evaluate` (the report written too)."""
    return cmd_learn.evaluate_with_progress(str(dataset), str(tmp_path_factory.mktemp("rep") / "report"), seed=0)


@pytest.fixture(scope="module")
def ev(evaluated):
    return evaluated[0]


def test_every_configuration_beats_the_baseline_on_every_actuator(ev):
    keys = [r.config.key for r in ev.results]
    assert keys == ["aus+lr", "aus+mlp", "landmarks+lr", "distances+lr", "mean", "distances+ridge", "ours"]
    base = ev.baseline.rmse
    assert 60 < base.mean() < 90  # predicting the mean of uniform 0-255 values: about 73.6
    for r in ev.results:
        if r.config.role != "baseline":
            assert (r.rmse < base).all(), r.config.key
            assert ev.beats_baseline(r.config.key)
    # Penalised least squares on all distances does better than the paper's PCA to 27 dimensions.
    assert ev.result("distances+ridge").mean < ev.result("distances+lr").mean
    assert ev.n_train + ev.n_test == 100 and ev.n_test == 20


def test_configurations_are_the_papers(ev):
    assert ev.result("landmarks+lr").n_features == 204
    assert ev.result("distances+lr").n_features == 2278
    assert ev.result("ours").n_features == 48 * 48  # the aligned grey face crop
    # AU10 is pure noise in the synthetic face and left out of the AU models, as in the paper.
    assert ev.result("aus+lr").excluded == ["AU10_r"] and ev.result("aus+lr").n_features == 16
    assert ev.result("aus+mlp").excluded == ["AU10_r"]
    assert set(ev.result("aus+mlp").best_params) == {
        "model__regressor__hidden_layer_sizes", "model__regressor__activation", "model__regressor__alpha",
        "model__regressor__learning_rate_init"}
    assert ev.sweep_dims == list(range(3, 41, 2))
    assert ev.sweep_rmse.shape == (19, 9)
    # The sweep's 27-dimension point is the distances + PCA27 + LR configuration.
    np.testing.assert_allclose(ev.sweep_rmse[ev.sweep_dims.index(27)], ev.result("distances+lr").rmse)
    # Three dimensions cannot describe nine actuators.
    assert ev.sweep_rmse[0].mean() > 1.5 * ev.sweep_rmse[-1].mean()


def test_evaluation_is_deterministic(dataset, ev):
    data = evaluation.load_training_data(dataset)
    again = evaluation.evaluate_data(data, seed=0, configurations=evaluation.CONFIGURATIONS[:1], sweep_dims=())
    np.testing.assert_array_equal(again.result("aus+lr").rmse, ev.result("aus+lr").rmse)
    other = evaluation.evaluate_data(data, seed=1, configurations=evaluation.CONFIGURATIONS[:1], sweep_dims=())
    assert not np.array_equal(other.result("aus+lr").rmse, ev.result("aus+lr").rmse)


def test_table_shows_the_papers_figures_beside_ours(ev):
    lines = report.table_lines(ev)
    text = "\n".join(lines)
    assert lines[0].startswith("Act.") and "AUs + MLP" in lines[0] and "ours (appearance)" in lines[0]
    row = next(line for line in lines if line.startswith("1 upper eyelid down"))
    assert "43.04" in row and "39.74" in row and "23.66" in row and "20.46" in row
    assert f"{ev.result('aus+lr').rmse[0]:.2f}" in row
    mean_row = lines[-1]
    for paper_mean in ("50.33", "47.62", "32.88", "26.79"):
        assert paper_mean in mean_row
    assert f"{ev.result('ours').mean:.2f}" in mean_row
    assert len(lines) == 3 + 9 + 2
    assert "11 jaw down" in text


def test_report_files(evaluated):
    ev, paths = evaluated
    with open(paths["csv"], newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["actuator"] for r in rows] == ev.actuators + ["mean"]
    assert float(rows[0]["aus+lr (paper)"]) == 43.04
    assert float(rows[-1]["ours"]) == pytest.approx(ev.result("ours").mean, abs=1e-4)
    doc = json.loads(paths["json"].read_text())
    assert doc["configurations"]["distances+lr"]["paper_mean_rmse"] == 26.79
    md = paths["md"].read_text()
    assert "| 1 upper eyelid down |" in md and "26.79" in md and "rmse.png" in md
    for key in ("png", "sweep_png"):
        assert paths[key].read_bytes()[:4] == b"\x89PNG"
    with open(paths["sweep_csv"], newline="") as fh:
        sweep = list(csv.reader(fh))
    assert sweep[0][:2] == ["dims", "mean"] and [int(r[0]) for r in sweep[1:]] == list(range(3, 41, 2))


def test_evaluate_cli_json_is_keyed_by_configuration_and_actuator(dataset, tmp_path, capsys):
    out = tmp_path / "report"
    assert main(["evaluate", str(dataset), "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert "evaluating" in captured.err  # progress goes to stderr, JSON alone to stdout
    cfgs = doc["configurations"]
    assert set(cfgs) == {"aus+lr", "aus+mlp", "landmarks+lr", "distances+lr", "mean", "distances+ridge", "ours"}
    names = ["upper_eyelid_down", "lower_eyelid_up", "eyebrow_up", "eyebrow_shrink", "mouth_corner_up",
             "mouth_corner_back", "lip_shrink", "lips_open", "jaw_down"]
    for key, c in cfgs.items():
        assert list(c["rmse"]) == names
    assert cfgs["aus+lr"]["paper_rmse"]["upper_eyelid_down"] == 43.04
    assert cfgs["ours"]["paper_rmse"] is None
    assert doc["ours_vs_distances_pca27"] == pytest.approx(cfgs["ours"]["mean_rmse"]
                                                           / cfgs["distances+lr"]["mean_rmse"], abs=1e-3)
    assert (out / "report.md").is_file()


def test_evaluate_prints_the_table_and_the_verdicts(evaluated, capsys):
    cmd_learn.evaluation_output(*evaluated)
    text = capsys.readouterr().out
    assert "\n".join(report.table_lines(evaluated[0])) in text
    assert "every configuration beats the mean baseline" in text
    assert "% of its mean RMSE" in text and "AU10" in text
    assert f"report: {evaluated[1]['md']}" in text


def test_evaluate_bad_input(dataset, tmp_path, capsys):
    assert main(["evaluate", str(tmp_path / "missing")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["evaluate", str(dataset), "--extractor", "dlib68"]) == 2
    assert "faceapp extract" in capsys.readouterr().err
    assert main(["evaluate", str(dataset), "--test-fraction", "0"]) == 2
    assert "test fraction must be between 0 and 1" in capsys.readouterr().err


def test_without_frames_the_papers_configurations_still_run(tmp_path):
    ds = write_synthetic_dataset(tmp_path / "noframes", n_random=40, frames=False)
    data, notes = evaluation.load_data(ds)
    assert "appearance" not in data and set(data) == {"aus", "landmarks", "distances"}
    assert len(notes) == 1 and "frame file" in notes[0] and "missing" in notes[0]
    cfgs = [c for c in evaluation.CONFIGURATIONS if c.key in ("aus+lr", "mean", "ours")]
    ev = evaluation.evaluate_data(data, configurations=cfgs, sweep_dims=())
    assert [r.config.key for r in ev.results] == ["aus+lr", "mean"]
    assert ev.notes == ["ours (appearance) left out: no appearance features"]
    assert ev.to_dict()["ours_vs_distances_pca27"] is None
    assert "ours (appearance) left out" in "\n".join(report.verdict_lines(ev))
