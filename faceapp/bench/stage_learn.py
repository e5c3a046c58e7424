"""Learning: the model part of ``faceapp evaluate`` on 500 holds, each configuration's fit, the
appearance features of one frame (decode + align), one prediction (what live use pays per frame) and
a model file round trip.

The training data is synthetic but shaped like a 500-pose recording (17 AUs, 204 landmark
coordinates, 2278 distances, 2304 appearance pixels, 9 actuators) with a smooth non-linear
actuator -> face mapping, so the timings are those of a real dataset without recording one first.
Reading the features of a real dataset comes on top (about 2 s for the CSV, plus the appearance
of ~3,500 frames, see the per-frame row); ``faceapp evaluate`` prints its total time.
"""
from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from faceapp.bench import median_ms


def synthetic_training_data(n: int = 500, seed: int = 0) -> dict:
    """Hold-averaged training data of the three kinds for the simulated head's layout."""
    from faceapp.features import kinds as feat
    from faceapp.hardware.head import head_resource
    from faceapp.learn.training import TrainingData

    head = head_resource("faceapp_head_alab", "head.toml")
    names = head.learned_names
    rng = np.random.default_rng(seed)
    Y = np.round(rng.uniform(0, 255, (n, len(names))))
    u = np.tanh(1.5 * Y / 255.0) / np.tanh(1.5)
    base = rng.normal(0, 40, (68, 3))
    fields = rng.normal(0, 3, (len(names), 68, 3)) * (rng.random((len(names), 68, 1)) < 0.2)
    lm = base + np.einsum("nk,kjd->njd", u, fields) + rng.normal(0, 0.2, (n, 68, 3))
    aus = np.clip(u @ rng.normal(0, 1.5, (len(names), 17)) + rng.normal(0, 0.2, (n, 17)), 0, 5)
    pixels = np.tanh(u @ rng.normal(0, 1, (len(names), 48 * 48))) + rng.normal(0, 0.1, (n, 48 * 48))
    holds = np.arange(n) * 10 + 5
    X = {"aus": aus, "landmarks": (lm - lm.mean(axis=1, keepdims=True)).transpose(0, 2, 1).reshape(n, 204),
         "distances": feat.pairwise_distances(lm), "appearance": pixels}
    cols = {k: feat.feature_names(k) for k in feat.FEATURE_KINDS} | {"appearance": [f"px_{i}" for i in range(48 * 48)]}
    return {k: TrainingData(x, Y, holds, list(names), k, cols[k], "synthetic", head, "bench")
            for k, x in X.items()}


def _appearance_row(quick: bool) -> dict:
    """Decode a 640x480 JPEG at half size and cut the aligned appearance crop (per frame)."""
    import cv2

    from faceapp.features.appearance import APPEARANCE_ANCHORS, AppearanceSpec, appearance_vector

    rng = np.random.default_rng(1)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640, 3), dtype=np.uint8), (0, 0), 3)
    ok, jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 95])
    lm = np.c_[rng.uniform(250, 390, 68), rng.uniform(170, 330, 68)]
    spec = AppearanceSpec(48, APPEARANCE_ANCHORS, lm[list(APPEARANCE_ANCHORS)] / 640 * 48)

    def one() -> None:
        appearance_vector(cv2.imdecode(jpeg, cv2.IMREAD_REDUCED_GRAYSCALE_2), lm, spec)

    runs = 50 if quick else 300
    med, _ = median_ms(one, runs=runs)
    return {"stage": "learn", "what": "appearance of one JPEG frame (decode + align)", "median_ms": med,
            "runs": runs, "frames_500_poses": 3500, "estimate_500_poses_s": round(3.5 * med, 1)}


def run(quick: bool = False) -> list[dict]:
    from faceapp.learn import evaluation
    from faceapp.learn.training import fit_model
    from faceapp.learn.modelfile import load_model, save_model

    data = synthetic_training_data(500)
    rows: list[dict] = []
    last: list = []

    def evaluate() -> None:
        last.append(evaluation.evaluate_data(data, seed=0))

    from faceapp.util.cores import default_jobs

    jobs = max(2, default_jobs())
    par: list = []

    def evaluate_parallel() -> None:
        par.append(evaluation.evaluate_data(data, seed=0, jobs=jobs))

    runs = 1 if quick else 3
    evaluate_parallel()   # worker processes started (joblib keeps them for the next calls)
    seq_t, par_t = [], []
    for _ in range(runs):  # interleaved, so a change in the machine's load hits both alike
        seq_t.append(median_ms(evaluate, runs=1, warmup=0)[0])
        par_t.append(median_ms(evaluate_parallel, runs=1, warmup=0)[0])
    med, base = statistics.median(par_t), statistics.median(seq_t)
    ev = last[-1]
    same = all(np.allclose(a.rmse, b.rmse, rtol=1e-9, atol=0) for a, b in zip(ev.results, par[-1].results))
    rows.append({"stage": "learn", "what": f"evaluate 500 holds: {len(ev.results)} configs + PCA sweep, --jobs {jobs}",
                 "median_ms": med, "runs": runs, "baseline": "one process, grid search on 2 (before issue 16)",
                 "baseline_ms": base, "ratio": base / med, "same_results": same})
    for r in ev.results:
        rows.append({"stage": "learn", "what": f"fit {r.config.key} ({r.n_features} features)",
                     "median_ms": 1000.0 * r.fit_seconds, "runs": 1})

    rows.append(_appearance_row(quick))
    d = data["appearance"]
    fitted = fit_model("ridge", d.X[:400], d.Y[:400])
    x1 = d.X[450:451]
    med, _ = median_ms(lambda: fitted.estimator.predict(x1), runs=50 if quick else 200)
    rows.append({"stage": "learn", "what": "predict one frame: ours (ridge, 2304 pixels)", "median_ms": med,
                 "runs": 50 if quick else 200})
    dd = data["distances"]
    dist_fit = fit_model("ridge", dd.X[:400], dd.Y[:400])
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.faceapp"

        def roundtrip() -> None:
            save_model(path, dist_fit.estimator, {"head": dd.head.to_dict(), "actuators": dd.actuators,
                                                  "feature_kind": "distances", "n_features": int(dd.X.shape[1]),
                                                  "feature_names": dd.feature_names}, overwrite=True)
            load_model(path)

        med, _ = median_ms(roundtrip, runs=3 if quick else 10, warmup=1)
        rows.append({"stage": "learn", "what": "save + load model file (distances + ridge)", "median_ms": med,
                     "runs": 3 if quick else 10, "bytes": path.stat().st_size})
    return rows


if __name__ == "__main__":  # pragma: no cover
    t0 = time.perf_counter()
    for row in run(quick=True):
        print(row)
    print(f"{time.perf_counter() - t0:.1f} s")
