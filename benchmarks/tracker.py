"""The face tracker on a real clip: detection rate and time per frame, dlib68 with BlazeFace against
dlib68 with HOG (today's), the ``landmarker`` extractor (MediaPipe's face mesh + blendshapes, which
gives no 68 points) and the detectors alone; medians over ``--runs`` interleaved runs.
``--sim N``: the same on N random poses of the simulated head instead (the protocol of
``python -m faceapp_dlib.accuracy``, seed 0), with the landmark error against the rendered truth.

Every frame of the clip shows the face (a person sees one in all 472 frames of the shared clip, the
hand over the mouth included), so the detection rate is over all frames.  Per frame it prints the
wall time and the CPU time of the extraction thread (``time.thread_time``: on a loaded machine the
wall time grows with the queue for a core, the CPU time much less).  The last column compares the
68 points with those of the HOG-seeded run, frame by frame (mean distance over the 68 points /
inter-ocular distance 36-45, median over the frames both found).  OpenCV runs single-threaded here,
as in faceapp's extraction workers (``--threads`` to change).

    python benchmarks/tracker.py [--video PATH | --sim 200] [--scale 1] [--runs 5] [--threads 1] [--no-detectors]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from faceapp.hardware.camera import Frame
from faceapp_dlib.accuracy import landmark_error, pose_frames
from faceapp_dlib.blazeface import BlazeFace
from faceapp.plugins import registries
from faceapp_dlib.extractor import models, to_gray

VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "video" / "pexels_woman_expressions.mp4"


def read_frames(path: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    if not frames:
        raise SystemExit(f"{path}: no frames could be read (not a video OpenCV can decode?)")
    return frames


def shrink(img: np.ndarray, scale: float) -> np.ndarray:
    """``img`` scaled by ``scale`` in the middle of a mid-grey frame of the same size."""
    h, w = img.shape[:2]
    small = cv2.resize(img, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    out = np.full_like(img, 110)
    y0, x0 = (h - small.shape[0]) // 2, (w - small.shape[1]) // 2
    out[y0:y0 + small.shape[0], x0:x0 + small.shape[1]] = small
    return out


def sim_frames(n: int, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``n`` frames of the simulated head at random poses (faceapp_dlib.accuracy's protocol) and
    their true 68 landmarks."""
    frames = list(pose_frames(n, seed))
    return [f.image for f in frames], [np.asarray(f.truth.landmarks_2d, dtype=float) for f in frames]


VARIANTS = {
    "dlib68 detector=hog (today's)": {"detector": "hog"},
    "dlib68 detector=blazeface (new default)": {"detector": "blazeface"},
    "dlib68 detector=blazeface verify_every=1 (BlazeFace on every frame)": {"detector": "blazeface",
                                                                             "verify_every": 1},
    "landmarker (blendshapes; no 68 points)": {"extractor": "landmarker"},
}


def make_extractor(options: dict):
    """The variant's extractor (``extractor``: its registered name, dlib68 by default)."""
    options = dict(options)
    return registries().extractors.get(options.pop("extractor", "dlib68")).create(**options)


def run_extractors(frames: list[np.ndarray], variants: dict[str, dict]) -> dict[str, tuple]:
    """Each dlib68 variant over the frames as a camera gives them (grey, as extraction decodes them),
    interleaved frame by frame in a rotating order, so that a change in the machine's load falls on
    all of them alike: per variant, its observations, wall ms and CPU ms per frame, and its stats."""
    exs = {name: make_extractor(options) for name, options in variants.items()}
    out = {name: ([], [], []) for name in variants}
    names = list(variants)
    for i, f in enumerate(frames):
        g = to_gray(f)
        for k in range(len(names)):
            name = names[(i + k) % len(names)]
            obs, wall, cpu = out[name]
            ex = exs[name]
            t0, c0 = time.perf_counter(), time.thread_time()
            o = ex.extract(Frame(g if ex.reads_grey else f, t=i / 24.0, index=i))
            cpu.append((time.thread_time() - c0) * 1000.0)
            wall.append((time.perf_counter() - t0) * 1000.0)
            obs.append(o)
    return {name: (*out[name], dict(exs[name].stats)) for name in variants}


def run_detector(frames: list[np.ndarray], name: str) -> tuple[int, list[float], list[float]]:
    """A detector alone on every full grey frame: frames with a face, wall and CPU ms."""
    grey = [to_gray(f) for f in frames]
    if name.startswith("blazeface"):
        det = BlazeFace(name.split("-")[1])
        call = det.detect
    else:
        hog, _ = models()
        up = int(name[-1])
        call = lambda g: hog(g, up)  # noqa: E731
    hits, wall, cpu = 0, [], []
    for g in grey:
        t0, c0 = time.perf_counter(), time.thread_time()
        found = call(g)
        cpu.append((time.thread_time() - c0) * 1000.0)
        wall.append((time.perf_counter() - t0) * 1000.0)
        hits += len(found) > 0
    return hits, wall, cpu


def agreement(obs: list, ref: list) -> float:
    errs = [landmark_error(a.landmarks_2d, b.landmarks_2d) for a, b in zip(obs, ref) if a.has_2d and b.has_2d]
    return float(np.median(errs)) if errs else float("nan")


def truth_error(obs: list, truth: list[np.ndarray]) -> float:
    """Mean over the frames with a face of the mean 68-point error / true inter-ocular distance (the
    figure ``python -m faceapp_dlib.accuracy`` calls mean_error_iod)."""
    errs = [landmark_error(o.landmarks_2d, t) for o, t in zip(obs, truth) if o.has_2d]
    return float(np.mean(errs)) if errs else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", type=Path, default=VIDEO)
    ap.add_argument("--sim", type=int, default=0, metavar="N",
                    help="N random poses of the simulated head instead of the video")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-detectors", action="store_true",
                    help="only the dlib68 variants, not the detectors alone (HOG upsample 1 is slow)")
    ap.add_argument("--scale", type=float, default=1.0,
                    help="shrink each frame by this factor and centre it on a grey frame of the same "
                         "size (a wide shot: smaller faces); 1 = the clip as it is")
    args = ap.parse_args(argv)
    truth = None
    if args.sim:
        frames, truth = sim_frames(args.sim)
        source = f"simulated head, {args.sim} random poses (seed 0)"
    elif not args.video.is_file():
        print(f"{args.video}: no such video file", file=sys.stderr)
        return 2
    else:
        frames = read_frames(args.video)
        source = args.video.name
    cv2.setNumThreads(args.threads)
    if args.scale != 1.0:
        frames = [shrink(f, args.scale) for f in frames]
    n = len(frames)
    print(f"{source} (scale {args.scale}): {n} frames {frames[0].shape[1]}x{frames[0].shape[0]}; {args.runs} runs, "
          f"OpenCV threads {args.threads}; load average {os.getloadavg()[0]:.2f} at start")
    rows: dict[str, dict[str, list]] = {}
    for run in range(args.runs):
        ref = None
        for name, (obs, wall, cpu, stats) in run_extractors(frames, VARIANTS).items():
            if ref is None:
                ref = obs
            r = rows.setdefault(name, {"rate": [], "wall": [], "cpu": [], "agree": [], "stats": [], "truth": []})
            r["rate"].append(sum(o.success for o in obs) / n)
            r["wall"].append(statistics.median(wall))
            r["cpu"].append(statistics.median(cpu))
            r["agree"].append(agreement(obs, ref))
            r["stats"].append(stats)
            if truth is not None:
                r["truth"].append(truth_error(obs, truth))
        for name in () if args.no_detectors else ("hog-up0", "hog-up1", "blazeface-short", "blazeface-full"):
            hits, wall, cpu = run_detector(frames, name)
            r = rows.setdefault(f"detector alone: {name}", {"rate": [], "wall": [], "cpu": [], "agree": [],
                                                            "stats": [], "truth": []})
            r["rate"].append(hits / n)
            r["wall"].append(statistics.median(wall))
            r["cpu"].append(statistics.median(cpu))
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    print("| what | face found | ms/frame wall | ms/frame CPU | 68 points vs HOG-seeded (/IOD) |"
          + (" error vs truth (/IOD) |" if truth is not None else ""))
    print("|---|---|---|---|---|" + ("---|" if truth is not None else ""))
    for name, r in rows.items():
        agree = f"{100 * statistics.median(r['agree']):.2f} %" if r["agree"] and np.isfinite(r["agree"]).all() else ""
        err = (f" {100 * statistics.median(r['truth']):.2f} % |" if r["truth"] and np.isfinite(r["truth"]).all()
               else " |") if truth is not None else ""
        print(f"| {name} | {100 * statistics.median(r['rate']):.1f} % | {statistics.median(r['wall']):.2f} | "
              f"{statistics.median(r['cpu']):.2f} | {agree} |{err}")
    for name, r in rows.items():
        if r["stats"]:
            print(f"{name}: stats of the last run {r['stats'][-1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
