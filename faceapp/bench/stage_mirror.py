"""Mirror stage: the per-frame cost of each stage of the mirror loop (:mod:`faceapp.live.mirror`).

Source ``sim-person:identity=1`` (rendered 640x480 frames of a second simulated person), extractor
``dlib68``, the simulated head as the robot on a virtual clock, default alignment (MinMax) and
smoothing (one-euro).  The model is fitted here in a second (ridge on the ``distances`` of 100
settled random poses of the simulated head's ground truth), so the stage needs no dataset; it is
fine for timing (a ridge on 2278 features costs the same whatever it learned) but its accuracy means
nothing: the accuracy measures are in the README ("Mirror a face").

One row per stage: median ms per frame (``p95_ms`` beside it) over the frames after calibration;
``total`` is everything from extraction to the send, and ``after_extract_share`` is the share of
the total spent after extraction.
"""
from __future__ import annotations

import numpy as np


def _tiny_model(reg, n: int):
    from faceapp.features import kinds
    from faceapp.learn.modelfile import Model
    from faceapp.learn.training import fit_model
    from faceapp.live.alignment import NeutralFace

    head = reg.heads.get("simulated")
    tr = reg.transports.get("sim").open(head)
    cam = reg.frame_sources.get("sim").open("sim:noise=0", head=head, transport=tr)
    rng = np.random.default_rng(0)
    learned = [head.index(a) for a in head.learned_names]
    X, Y = [], []
    try:
        tr.send_now(head.neutral)
        tr.clock.sleep(1.0)
        neutral = NeutralFace.from_observations([cam.read().truth])
        for _ in range(n):
            pose = head.neutral.copy()
            pose[learned] = rng.uniform(head.mins[learned], head.maxs[learned])
            tr.send_now(pose)
            tr.clock.sleep(0.6)
            X.append(kinds.build("distances", cam.read().truth)[0])
            Y.append(pose[learned])
    finally:
        cam.close()
        tr.close()
    X, Y = np.array(X), np.array(Y)
    est = fit_model("ridge", X, Y).estimator
    meta = {"head_name": head.name, "head": head.to_dict(), "actuators": head.learned_names,
            "feature_kind": "distances", "transfers": True, "extractor": "dlib68",
            "feature_names": kinds.feature_names("distances"), "n_features": int(X.shape[1]),
            "feature_ranges": {"min": X.min(axis=0).tolist(), "max": X.max(axis=0).tolist()},
            "neutral": neutral.to_dict()}
    return Model(est, meta, reg=reg), head


def run(quick: bool = False) -> list[dict]:
    from faceapp.live.mirror import MirrorLoop
    from faceapp.live.mirror_settings import MirrorSettings
    from faceapp.plugins import registries

    reg = registries()
    why = reg.extractors.get("dlib68").available()
    if why:
        return [{"stage": "mirror", "what": f"skipped: {why}", "median_ms": float("nan"), "runs": 0}]
    model, head = _tiny_model(reg, 60 if quick else 100)
    frames = 150 if quick else 450
    transport = reg.transports.get("sim").open(head)
    source = reg.frame_sources.get("sim-person").open("sim-person:identity=1,neutral=2", head=head,
                                                      transport=transport)
    extractor = reg.extractors.get("dlib68").create()
    settings = MirrorSettings(frames=frames, calibrate_frames=45)
    loop = MirrorLoop(model, head, transport, source, extractor, settings)
    times: dict[str, list[float]] = {}
    try:
        for row in loop.frames():
            if row.state == "calibrating":
                continue
            for k, v in row.times.items():
                if v is not None:
                    times.setdefault(k, []).append(v)
    finally:
        source.close()
        transport.close()
    out = []
    total = float(np.median(times.get("total", [np.nan])))
    extract = float(np.median(times.get("extract", [np.nan])))
    for stage in ("extract", "align", "predict", "smooth", "safety", "send", "total"):
        v = np.asarray(times.get(stage, [np.nan]))
        row = {"stage": "mirror", "what": f"{stage} (sim-person, dlib68, minmax, one-euro)",
               "median_ms": float(np.median(v)), "p95_ms": float(np.percentile(v, 95)), "runs": int(v.size)}
        if stage == "total":
            row["after_extract_share"] = round((total - extract) / total, 3) if total > 0 else float("nan")
        out.append(row)
    return out
