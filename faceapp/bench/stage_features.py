"""Feature stage: ``dlib68`` with tracking vs a full detection on every frame, on the same video of
the simulated head, side by side; and the feature vectors.

The video: the simulated head (640x480) moving smoothly through random poses of its learned
actuators, 30 fps, rendered once before timing so every extractor sees the same frames.  Rows:

- ``dlib68 with tracking``: the extractor as used for recordings and live mirroring (median ms per
  frame, everything included: grey conversion, landmarks, pose, 3D landmarks, AU estimates);
  ``baseline_ms`` is full detection on every frame, the plain way (dlib's HOG detector on the whole
  640x480 frame, then the predictor), and ``ratio`` baseline / tracking;
- ``dlib68 tracking=False``: our own full-frame search on every frame (it tries the frame at half
  size first, which suits faces over 160 px), with ``ratio`` to tracking: what tracking adds on top
  of downscaling;
- ``dlib68 accuracy``: detection rate and mean 2D error vs ground truth at random poses
  (:mod:`faceapp_dlib.accuracy`);
- ``distances`` / ``landmarks`` features of one frame, and of a 1000-frame table per frame.
"""
from __future__ import annotations

import statistics
import time

import numpy as np

from faceapp.bench import median_ms


def _video(n: int, seed: int = 0) -> list:
    from faceapp.plugins import registries

    reg = registries()
    head = reg.heads.get("simulated")
    tr = reg.transports.get("sim").open(head)
    cam = reg.frame_sources.get("sim").open("sim", head=head, transport=tr)
    rng = np.random.default_rng(seed)
    learned = [head.index(a.name) for a in head.learned]
    frames = []
    a = head.neutral.astype(float)
    try:
        while len(frames) < n:
            b = head.neutral.astype(float).copy()
            b[learned] = rng.uniform(head.mins[learned], head.maxs[learned])
            for k in range(1, 16):          # half a second from pose a to pose b
                tr.send(a + (b - a) * k / 15)
                frames.append(cam.read())   # one frame period passes on the sim clock
            a = b
    finally:
        cam.close()
        tr.close()
    return frames[:n]


def _ms(fn, frame) -> float:
    t0 = time.perf_counter()
    fn(frame)
    return (time.perf_counter() - t0) * 1000.0


def run(quick: bool = False) -> list[dict]:
    from faceapp.hardware.camera import Frame
    from faceapp.features.kinds import build
    from faceapp.data.featurefile import FeatureTable
    from faceapp_dlib.accuracy import measure
    from faceapp_dlib.extractor import Dlib68Extractor, models, to_gray

    rows: list[dict] = []
    frames = _video(60 if quick else 240)
    detector, predictor = models()

    def full_detector(f: Frame) -> None:
        g = to_gray(f.image)
        rects = detector(g, 0)
        if len(rects):
            predictor(g, rects[0])

    tracked = Dlib68Extractor()
    search = Dlib68Extractor(tracking=False)
    tracked.extract(frames[0])  # models loaded, caches warm
    tracked.reset()
    # Interleaved frame by frame, so a change in machine load hits all three alike.
    t_track, t_full, t_search = [], [], []
    every = 3 if quick else 4  # the plain detector is slow: time it on every few frames
    for i, f in enumerate(frames):
        t_track.append(_ms(tracked.extract, f))
        t_search.append(_ms(search.extract, f))
        if i % every == 0:
            t_full.append(_ms(full_detector, f))
    m_track, m_full, m_search = (statistics.median(t) for t in (t_track, t_full, t_search))
    rows.append({"stage": "features", "what": "dlib68 with tracking, 640x480 sim video",
                 "median_ms": m_track, "runs": len(frames), "baseline_ms": m_full, "baseline_runs": len(t_full),
                 "ratio": m_full / m_track,
                 "baseline": "HOG detector on the full frame + predictor, every frame",
                 "track_stats": dict(tracked.stats)})
    rows.append({"stage": "features", "what": "dlib68 tracking=False (half-size search every frame)",
                 "median_ms": m_search, "runs": len(frames), "ratio": m_search / m_track})

    acc = measure(poses=50 if quick else 200, seed=0)
    rows.append({"stage": "features", "what": f"dlib68 accuracy, {acc.poses} random sim poses",
                 "median_ms": acc.median_ms, "runs": acc.poses, "detection_rate": acc.detection_rate,
                 "mean_error_iod": acc.mean_error_iod, "p95_error_iod": acc.p95_error_iod})

    obs = tracked.extract(frames[-1])
    if not obs.success:
        raise RuntimeError("dlib68 lost the simulated face in the benchmark video")
    runs = 200 if quick else 2000
    for kind in ("distances", "landmarks"):
        ms, _ = median_ms(lambda: build(kind, obs), runs)
        rows.append({"stage": "features", "what": f"{kind} features, one frame", "median_ms": ms, "runs": runs})
    table = FeatureTable.from_observations([obs] * 1000)
    ms, _ = median_ms(lambda: build("distances", table), 5 if quick else 20)
    rows.append({"stage": "features", "what": "distances features, 1000-frame table (per frame)",
                 "median_ms": ms / 1000.0, "runs": 5 if quick else 20})
    return rows
