"""FACS expressions: the table, blends, intensity, the two methods, the commands."""
from __future__ import annotations

import json

import numpy as np
import pytest

from faceapp.cli import main
from faceapp.live.expressions import at_intensity, load_table, user_table_path
from faceapp.util.errors import FileProblemsError, UserError
from synthetic_dataset import write_synthetic_dataset

PAPER = {"anger": ("AU04", "AU07", "AU23"), "disgust": ("AU09", "AU15"),
         "fear": ("AU01", "AU02", "AU04", "AU05", "AU07", "AU20", "AU26"), "happy": ("AU06", "AU12"),
         "sadness": ("AU01", "AU04", "AU15"), "surprise": ("AU01", "AU02", "AU05", "AU26")}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    return write_synthetic_dataset(tmp_path_factory.mktemp("emo") / "ds", n_random=60, hold_frames=2,
                                   frames=False)


@pytest.fixture(scope="module")
def au_data(dataset):
    from faceapp.learn.forward import load_au_data

    return load_au_data(dataset)


def test_builtin_table_is_the_papers():
    table = load_table()
    assert {n: load_table().get(n).aus for n in table.names()} == PAPER


def test_user_file_extends_and_overrides():
    path = user_table_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('[expressions.smirk]\naus = [12, 14]\n[expressions.happy]\nlabel = "Joy"\naus = [12]\n'
                    '[expressions.delight]\nblend = { happy = 0.5, surprise = 0.5 }\n')
    table = load_table()
    assert table.get("smirk").aus == ("AU12", "AU14")
    assert table.get("happy").aus == ("AU12",) and table.get("happy").label == "Joy"
    b = table.resolve("delight")
    assert b.weights() == {"AU12": 0.5, "AU01": 0.5, "AU02": 0.5, "AU05": 0.5, "AU26": 0.5}


def test_bad_user_file_lists_every_problem():
    path = user_table_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('[expressions.a]\naus = [3]\n[expressions.b]\nblend = { nope = 0.5 }\n[expressions.c]\n'
                    'label = "x"\n')
    with pytest.raises(FileProblemsError) as exc:
        load_table()
    paths = [p for p, _ in exc.value.problems]
    assert paths == ["expressions.a.aus", "expressions.c", "expressions.b.blend"]


def test_blend_weights_and_pattern():
    table = load_table()
    b = table.resolve("happy=0.6,surprise=0.4")
    assert b.target_aus == ["AU01", "AU02", "AU05", "AU06", "AU12", "AU26"]
    low, high = np.zeros(3), np.full(3, 5.0)
    assert b.pattern(["AU12", "AU01", "AU10"], low, high) == pytest.approx([3.0, 2.0, 0.0])
    for bad in ("happy=0.8,surprise=0.4", "happy=0", "nope=0.5", "happy=x"):
        with pytest.raises(UserError):
            table.resolve(bad)


def test_intensity_endpoints_and_monotonic():
    n, f = np.array([0.0, 128, 255]), np.array([200.0, 10, 255])
    assert at_intensity(n, f, 0) == pytest.approx(n)
    assert at_intensity(n, f, 1) == pytest.approx(f)
    steps = np.array([at_intensity(n, f, t) for t in np.linspace(0, 1, 11)])
    d = np.diff(steps, axis=0)
    assert (d[:, 0] > 0).all() and (d[:, 1] < 0).all() and (d[:, 2] == 0).all()
    with pytest.raises(UserError):
        at_intensity(n, f, 1.5)


def test_solve_raises_the_target_aus_and_skips_unmoved(au_data):
    from faceapp.live.expression_methods import SolveMethod, reachable

    solver = SolveMethod(au_data)
    head = au_data.head
    neutral = np.array([head.actuator(a).neutral for a in au_data.actuators])
    base = solver.forward.predict(neutral)
    table = load_table()
    assert "AU10" not in au_data.moved                      # pure noise in the synthetic face
    for name in ("happy", "surprise", "anger"):
        b = table.resolve(name)
        values = solver.full_values(b)
        v = np.array([values[a] for a in au_data.actuators])
        assert ((v >= head.mins[[head.index(a) for a in au_data.actuators]]) &
                (v <= head.maxs[[head.index(a) for a in au_data.actuators]])).all()
        got = solver.forward.predict(v)
        for au in reachable(b, au_data):
            i = au_data.aus.index(au)
            # rises, or is at its recorded maximum already (AU05 at neutral: the synthetic face's
            # upper lid rests fully open)
            assert got[i] > base[i] + 0.3 or got[i] > au_data.au_max[i] - 0.3, (name, au)


def test_paper_method_and_intensity_on_the_head(dataset):
    from faceapp.live.emotions import compute_expressions

    runs = {t: compute_expressions(dataset, ["happy", "surprise"], "paper", intensity=t, regressor="linear")
            for t in (0.0, 0.5, 1.0)}
    head = runs[0.0].head
    for r in runs[0.0].results:
        assert [r.values[a.name] for a in head.actuators] == pytest.approx(head.neutral)
    for i in range(2):
        a, m, b = (np.array(list(runs[t].results[i].values.values())) for t in (0.0, 0.5, 1.0))
        assert m == pytest.approx((a + b) / 2)
        assert np.abs(b - a).max() > 20                       # the full expression moves something


def test_paper_refuses_a_non_au_model(dataset, tmp_path):
    out = tmp_path / "lm.faceapp"
    assert main(["train", str(dataset), "--features", "landmarks", "--model", "linear", "--out", str(out)]) == 0
    assert main(["emotions", "--dataset", str(dataset), "--method", "paper", "--model", str(out),
                 "--no-render"]) == 2


def test_cli_json_and_pose_library(dataset, capsys):
    from faceapp.hardware.poses import PoseLibrary
    from faceapp.hardware.rig import resolve_head

    assert main(["emotions", "--dataset", str(dataset), "--no-render", "--json", "--save-poses", "facs_",
                 "--expression", "happy", "--expression", "happy=0.6,surprise=0.4"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["happy", "happy=0.6,surprise=0.4"]
    assert set(out["happy"]) >= {"values", "target_aus", "reachable_aus", "au_change"}
    assert out["happy"]["target_aus"] == ["AU06", "AU12"]
    lib = PoseLibrary(resolve_head("alab-android"))
    assert "facs_happy" in lib.names()
    assert lib.get("facs_happy")[lib.head.index("mouth_corner_up")] == \
        pytest.approx(out["happy"]["values"]["mouth_corner_up"], abs=1e-3)


def test_cli_emotion_sends_through_the_transport(dataset, capsys):
    assert main(["emotion", "surprise", "--dataset", str(dataset), "--head", "simulated", "--intensity", "0",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["values"]["jaw_down"] == 0 and out["values"]["nod"] == 128   # intensity 0: neutral
    assert main(["emotion", "surprise", "--dataset", str(dataset), "--head", "simulated", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["values"]["jaw_down"] > 50
    assert main(["emotion", "nope", "--dataset", str(dataset), "--head", "simulated"]) == 2


@pytest.mark.slow
def test_render_and_measure_on_the_simulated_head(dataset, tmp_path, capsys):
    """The synthetic dataset's actuator names are the simulated head's, so its values render there."""
    out = tmp_path / "emo"
    assert main(["emotions", "--dataset", str(dataset), "--head", "simulated", "--expression", "surprise",
                 "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)["surprise"]
    assert {p.name for p in out.iterdir()} == {"neutral.png", "surprise.png", "contact_sheet.png"}
    assert res["au_change"]["AU26"] > 0.5                    # the jaw drops on the rendered face
