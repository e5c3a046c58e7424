"""What the camera view costs the GUI thread a frame: the picture alone, each overlay alone, and all
of them (issue 24: the face overlays as one hand-painted item).

A 640x480 view is fed random 640x480 pictures with 68 random landmarks, a face box and a head pose;
per frame the GUI thread's CPU time for ``CameraView.show_latest`` and the paint it causes
(``processEvents``), median over ``--frames`` frames, then the median of ``--repeat`` such rounds.
Printed, never asserted.

    QT_QPA_PLATFORM=offscreen python benchmarks/camera_view.py [--repeat 7] [--frames 40]
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args()
    from faceapp.gui.app import application, offscreen_without_display

    offscreen_without_display()
    app = application()
    from faceapp.data.observation import Observation
    from faceapp.gui.camera_view import OVERLAYS, CameraView
    from faceapp.gui.camera_worker import Shown

    view = CameraView()
    view.resize(640, 480)
    view.show()
    for _ in range(20):
        app.processEvents()
        time.sleep(0.01)
    rng = np.random.default_rng(0)
    pictures = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(4)]
    seq = 0

    def run(on: set[str]) -> float:
        nonlocal seq
        for k in OVERLAYS:
            view.set_overlay(k, k in on)
        rounds = []
        for _ in range(args.repeat):
            cpu = []
            for i in range(args.frames):
                seq += 1
                obs = Observation(success=True, confidence=1.0, landmarks_2d=rng.uniform(100, 300, (68, 2)),
                                  frame=seq, timestamp=0.0, face_box=(100.0, 100.0, 200.0, 200.0),
                                  pose_r=np.array([0.1, 0.2, 0.0]))
                t0 = time.thread_time()
                view.show_latest(Shown(rgb=pictures[i % 4], frame_seq=seq, observation=obs, obs_seq=seq))
                app.processEvents()
                cpu.append(time.thread_time() - t0)
            rounds.append(1000 * statistics.median(cpu))
        return statistics.median(rounds)

    print(f"platform {app.platformName()}, GUI-thread CPU ms a frame (median of {args.repeat} x {args.frames}):")
    print(f"  picture only          {run(set()):.3f}")
    for k in OVERLAYS:
        print(f"  picture + {k:<12} {run({k}):.3f}")
    print(f"  picture + all         {run(set(OVERLAYS)):.3f}")


if __name__ == "__main__":
    main()
