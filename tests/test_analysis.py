"""Actuator x AU correlations: the matrix, unmoved AUs, inseparable AU pairs, files and CLI."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from synthetic_dataset import write_synthetic_dataset

from faceapp.learn import correlation as analysis
from faceapp.learn import correlation_stats as stats
from faceapp.cli import main
from faceapp.data.observation import AU_NAMES


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("ds") / "synthetic", n_random=150, frames=False)


def test_pearson_matches_numpy(rng):
    a = rng.normal(size=(50, 3))
    b = np.c_[a[:, 0] * 2 + rng.normal(size=50) * 0.1, rng.normal(size=50), np.ones(50)]
    r = stats.pearson(a, b)
    for i in range(3):
        for j in range(2):
            assert r[i, j] == pytest.approx(np.corrcoef(a[:, i], b[:, j])[0, 1])
    assert np.isnan(r[:, 2]).all()  # a constant column has no correlation
    assert r[0, 0] > 0.99


def test_unmoved_and_entangled_columns():
    r = np.array([[0.9, 0.05, -0.3], [0.1, -0.15, 0.0]])
    assert stats.uncorrelated_columns(r, ["A", "B", "C"], 0.2) == ["B"]
    assert stats.uncorrelated_columns(np.array([[np.nan], [np.nan]]), ["K"], 0.2) == ["K"]
    raa = np.array([[1, 0.95, -0.75], [0.95, 1, 0.1], [-0.75, 0.1, 1]])
    assert stats.entangled_pairs(raa, ["A", "B", "C"], 0.7) == [("A", "B", 0.95), ("A", "C", -0.75)]


def test_threshold_rises_on_small_samples():
    assert stats.unmoved_threshold(500) == stats.UNCORRELATED_R
    assert stats.unmoved_threshold(30) > 0.4
    assert stats.unmoved_threshold(30, n_actuators=9) > stats.unmoved_threshold(30)
    # The chance threshold is what noise reaches with p = 0.01.
    rng = np.random.default_rng(3)
    rs = [abs(np.corrcoef(rng.normal(size=30), rng.normal(size=30))[0, 1]) for _ in range(4000)]
    assert np.mean(np.array(rs) > stats.chance_r(30)) == pytest.approx(0.01, abs=0.006)


def test_dataset_analysis_finds_what_the_synthetic_head_does(dataset):
    res = analysis.analyze_dataset(dataset)
    assert res.n_samples == 150 and res.aus == list(AU_NAMES)
    assert res.r.shape == (9, 17)
    # AU10 is pure noise in the synthetic face: no actuator moves it.
    assert res.uncorrelated == ["AU10"]
    # The jaw drives AU26 most; mouth corner up drives AU12.
    strongest = res.strongest()
    assert strongest["jaw_down"][0] == "AU26" and strongest["jaw_down"][1] > 0.8
    assert strongest["mouth_corner_up"][0] == "AU12"
    # AU06, AU09, AU12 all follow mouth corner up, so they move together (the paper's 6/7/9 case).
    pairs = {(a, b) for a, b, _ in res.entangled}
    assert ("AU09", "AU12") in pairs and ("AU01", "AU02") in pairs
    assert not any("AU10" in p for p in pairs)


def test_analyze_cli_writes_csv_png_json(dataset, tmp_path, capsys):
    out = tmp_path / "an"
    assert main(["analyze", str(dataset), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "AUs no actuator moves" in text and "AU10" in text
    with open(out / "correlation.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["actuator", *AU_NAMES]
    assert [r[0] for r in rows[1:]][0] == "upper_eyelid_down" and len(rows) == 10
    res = analysis.analyze_dataset(dataset)
    assert float(rows[9][16]) == pytest.approx(res.r[8, 15], abs=1e-4)  # jaw_down x AU26
    png = (out / "correlation.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    doc = json.loads((out / "analysis.json").read_text())
    assert doc["uncorrelated_aus"] == ["AU10"]
    assert set(doc["correlation"]) == set(res.actuators)


def test_analyze_cli_json_and_bad_input(dataset, tmp_path, capsys):
    assert main(["analyze", str(dataset), "--out", str(tmp_path / "a"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["uncorrelated_aus"] == ["AU10"] and doc["files"]["png"].endswith("correlation.png")
    assert main(["analyze", str(dataset), "--uncorrelated-r", "1.5"]) == 2
    assert "uncorrelated_r must be in (0, 1]" in capsys.readouterr().err
    assert main(["analyze", str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err
