"""FACS expressions, second part: why ``solve`` finds AU pairs that oppose on the head, the forward
model it solves, intensity on the ``solve`` path, and the dlib68 AU estimates the measure uses."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.data.observation import AU_NAMES
from faceapp.features.facemodel import MODEL_MM
from faceapp.hardware.head import head_resource
from faceapp.learn.correlation_stats import analyze_arrays
from faceapp.learn.forward import AuData, ForwardModel, fit_forward
from faceapp.live.expressions import load_table
from synthetic_dataset import write_synthetic_dataset

UP, SHRINK = "eyebrow_up", "eyebrow_shrink"


def brow_face(u: np.ndarray, acts: list[str]) -> np.ndarray:
    """AUs of a toy head whose brows behave like the simulated head's under dlib68: raising them
    (``eyebrow_up``) cancels the lowering of ``eyebrow_shrink`` (AU04 = 3 (shrink - up)+), and the
    inner brow rises only once the raise beats the shrink's pull down (AU01 = 7.5 (up - 0.6)+).
    AU1 and AU4 are both present only part-way: for ``up`` in (0.6, 1) with ``shrink`` at 1."""
    u = np.atleast_2d(u)
    up, shrink = u[:, acts.index(UP)], u[:, acts.index(SHRINK)]
    out = np.zeros((len(u), len(AU_NAMES)))
    out[:, AU_NAMES.index("AU01")] = 7.5 * np.maximum(0.0, up - 0.6)
    out[:, AU_NAMES.index("AU02")] = 3.0 * up
    out[:, AU_NAMES.index("AU04")] = 3.0 * np.maximum(0.0, shrink - up)
    out[:, AU_NAMES.index("AU12")] = 3.0 * u[:, acts.index("mouth_corner_up")]
    return out


class Known:
    """A forward map given as a function (the solver is under test here, not the fit)."""

    def __init__(self, acts: list[str]):
        self.acts = acts

    def predict(self, u: np.ndarray) -> np.ndarray:
        return brow_face(u, self.acts)


@pytest.fixture(scope="module")
def brow_data():
    head = head_resource("faceapp_head_alab", "head.toml")
    acts = list(head.learned_names)
    rng = np.random.default_rng(0)
    U = rng.uniform(0.0, 1.0, (200, len(acts)))
    lo = np.array([head.actuator(a).min for a in acts], float)
    hi = np.array([head.actuator(a).max for a in acts], float)
    A = brow_face(U, acts) + rng.normal(0.0, 0.01, (200, len(AU_NAMES)))
    data = AuData(lo + U * (hi - lo), A, acts, list(AU_NAMES), head, analyze_arrays(lo + U * (hi - lo), A, acts,
                                                                                    list(AU_NAMES)))
    return data, ForwardModel(acts, list(AU_NAMES), lo, hi, Known(acts), {})


def test_solve_finds_both_aus_of_an_opposed_pair(brow_data, monkeypatch):
    from faceapp.live import expression_methods as em

    data, fwd = brow_data
    sadness = load_table(include_user=False).resolve("sadness")
    solver = em.SolveMethod(data, forward=fwd)
    v = solver.full_values(sadness)
    got = fwd.predict(np.array([v[a] for a in data.actuators]))
    assert got[AU_NAMES.index("AU01")] > 0.3 and got[AU_NAMES.index("AU04")] > 0.3

    # The plain linear shortfall (the residual before) picks a corner: one of the two is absent.
    def linear(self, blend, au):
        level = (np.atleast_2d(au) - self.lo) / self.span
        k = np.array([blend.weights().get(self.data.aus[c], 0.0) for c in self.cols])
        return np.where(k > 0, level - k, em.OTHER_WEIGHT * level)

    monkeypatch.setattr(em.SolveMethod, "residuals", linear)
    v = em.SolveMethod(data, forward=fwd).full_values(sadness)
    got = fwd.predict(np.array([v[a] for a in data.actuators]))
    assert min(got[AU_NAMES.index("AU01")], got[AU_NAMES.index("AU04")]) < 0.1


def test_reachable_goals_are_met(brow_data):
    """With goals the head can meet, the log residual changes little: happy's AU12 goes to its max
    (within the pull toward neutral and the noise of the recorded maximum)."""
    from faceapp.live.expression_methods import SolveMethod

    data, fwd = brow_data
    solver = SolveMethod(data, forward=fwd)
    v = solver.full_values(load_table(include_user=False).resolve("happy"))
    assert v["mouth_corner_up"] == pytest.approx(data.head.actuator("mouth_corner_up").max, abs=10.0)
    assert v[UP] < 30 and v[SHRINK] < 30                     # brows not wanted: they stay near rest


def test_forward_model_bends_where_the_estimates_are_clipped(brow_data):
    """A clipped (hinge) AU is fitted closely where it is 0 and where it rises: the Gaussian process
    does (the quadratic it replaced is 0.48 off here); unfitted AUs are predicted as their mean."""
    data, _ = brow_data
    fwd = fit_forward(data.Y[:120], data.A[:120], data.actuators, list(AU_NAMES),
                      np.array([data.head.actuator(a).min for a in data.actuators], float),
                      np.array([data.head.actuator(a).max for a in data.actuators], float),
                      fit_aus=["AU01", "AU04"])
    assert set(fwd.cv_r2) == {"AU01", "AU04"} and min(fwd.cv_r2.values()) > 0.95
    probe = np.full((2, len(data.actuators)), 0.5)
    probe[:, data.actuators.index(SHRINK)] = 0.0
    probe[0, data.actuators.index(UP)], probe[1, data.actuators.index(UP)] = 0.3, 1.0
    pred = fwd.predict_scaled(probe)
    true = brow_face(probe, data.actuators)
    cols = [AU_NAMES.index("AU01"), AU_NAMES.index("AU04")]
    assert np.abs(pred[:, cols] - true[:, cols]).max() < 0.15
    au12 = AU_NAMES.index("AU12")
    assert pred[:, au12] == pytest.approx(data.A[:120, au12].mean())


def test_solve_intensity_endpoints_and_monotonic(tmp_path):
    from faceapp.live.emotions import compute_expressions

    ds = write_synthetic_dataset(tmp_path / "ds", n_random=40, hold_frames=2, frames=False)
    full = [compute_expressions(ds, ["surprise"], "solve", intensity=t) for t in (0.0, 0.5, 1.0)]
    runs, head = [r.results[0] for r in full], full[0].head
    assert [runs[0].values[a.name] for a in head.actuators] == pytest.approx(head.neutral)
    a, m, b = (np.array([r.values[x.name] for x in head.actuators]) for r in runs)
    assert np.abs(b - a).max() > 20
    assert (np.sign(m - a) == np.sign(b - m)).all() and m == pytest.approx((a + b) / 2)


# -- dlib68 AU estimates (faceapp_dlib.aus) ----------------------------------------------------------


def _aus(face: np.ndarray, neutral: np.ndarray) -> dict[str, float]:
    from faceapp_dlib.aus import intensities, measures

    return dict(zip(AU_NAMES, intensities(measures(face), measures(neutral))))


def _moved(shift: dict[int, tuple[float, float]]) -> np.ndarray:
    face = MODEL_MM.copy()
    for i, (dx, dy) in shift.items():
        face[i, 0] += dx
        face[i, 1] += dy
    return face


def test_au04_is_seen_when_raised_brows_are_drawn_together():
    """AU1+4 (sadness's brows): the brows rise 5 mm and their inner ends close in by 3 mm each.
    The closing is AU4 even though the brows did not drop (a signed sum cancelled it to 0)."""
    up = {i: (0.0, -5.0) for i in range(17, 27)}
    up[21] = (3.0, -5.0)
    up[22] = (-3.0, -5.0)
    au = _aus(_moved(up), MODEL_MM)
    assert au["AU01"] > 0.3 and au["AU04"] > 0.3
    raise_only = _aus(_moved({i: (0.0, -5.0) for i in range(17, 27)}), MODEL_MM)
    assert raise_only["AU01"] > 0.3 and raise_only["AU04"] == 0.0


def test_au09_follows_the_alae_not_the_nasion():
    """dlib's nasion (27) follows the brows; moving it alone is no nose wrinkle.  Alae lifted toward
    the nose bridge are."""
    assert _aus(_moved({27: (0.0, 3.0)}), MODEL_MM)["AU09"] == 0.0
    assert _aus(_moved({31: (0.0, -2.0), 35: (0.0, -2.0)}), MODEL_MM)["AU09"] > 1.0
