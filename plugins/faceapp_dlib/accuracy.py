"""How well ``dlib68`` sees the simulated head: detection rate and 2D landmark error vs ground truth.

The protocol of the acceptance check (issue 4): the simulated head is driven to ``n`` random poses
(seeded; the head's learned actuators uniformly random in their range, the others at neutral),
each sent through the ``sim`` transport, followed by the head's settle time slept on the
simulation's clock, a camera flush and one read.  ``dlib68`` (with tracking, as in a recording) sees
each frame; its 68 landmarks are compared with the frame's ground truth.  The error of a frame is
the mean distance over the 68 landmarks divided by the true inter-ocular distance (outer eye
corners 36 and 45).

Run it::

    python -m faceapp_dlib.accuracy [--poses 200] [--seed 0] [--json]
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from typing import Iterator

import numpy as np

from faceapp.features.facemodel import inter_ocular
from faceapp.hardware.camera import Frame
from faceapp.plugins import Registries, registries


@dataclass
class Accuracy:
    poses: int
    seed: int
    detected: int
    detection_rate: float          # fraction of frames with a face found
    mean_error_iod: float          # mean over detected frames of the per-frame mean landmark error / IOD
    median_error_iod: float
    p95_error_iod: float
    max_error_iod: float
    median_ms: float               # dlib68 time per frame (tracking on)
    stats: dict

    def lines(self) -> list[str]:
        return [
            f"dlib68 on {self.poses} random poses of the simulated head (seed {self.seed}):",
            f"  face found in {self.detected}/{self.poses} frames = {100 * self.detection_rate:.1f} %",
            f"  2D landmark error (mean of 68 points / inter-ocular distance 36-45): "
            f"mean {100 * self.mean_error_iod:.2f} %, median {100 * self.median_error_iod:.2f} %, "
            f"95th percentile {100 * self.p95_error_iod:.2f} %, max {100 * self.max_error_iod:.2f} %",
            f"  {self.median_ms:.2f} ms per frame (median, tracking on)",
        ]


def random_poses(head, n: int, seed: int) -> np.ndarray:
    """``(n, actuators)``: learned actuators uniform integers in [min, max], the others neutral."""
    rng = np.random.default_rng(seed)
    poses = np.tile(head.neutral.astype(float), (n, 1))
    for a in head.learned:
        i = head.index(a.name)
        poses[:, i] = rng.integers(int(np.ceil(a.min)), int(np.floor(a.max)) + 1, size=n)
    return poses


def landmark_error(landmarks: np.ndarray, reference: np.ndarray) -> float:
    """Mean distance of the 68 points from ``reference``'s, in ``reference``'s inter-ocular
    distances (36-45): the protocol's per-frame error."""
    ref = np.asarray(reference, dtype=float)
    return float(np.linalg.norm(np.asarray(landmarks, dtype=float) - ref, axis=1).mean() / inter_ocular(ref))


def pose_frames(poses: int = 200, seed: int = 0, reg: Registries | None = None) -> Iterator[Frame]:
    """The protocol's frames (see the module docstring): one settled frame per random pose, with its
    ground truth."""
    reg = reg or registries()
    head = reg.heads.get("simulated")
    transport = reg.transports.get("sim").open(head)
    camera = reg.frame_sources.get("sim").open("sim", head=head, transport=transport)
    try:
        for values in random_poses(head, poses, seed):
            transport.send_now(values)
            transport.clock.sleep(float(head.settle))
            camera.flush()
            yield camera.read()
    finally:
        camera.close()
        transport.close()


def measure(poses: int = 200, seed: int = 0, reg: Registries | None = None,
            extractor_options: dict | None = None) -> Accuracy:
    """Run the protocol of the module docstring and return both figures."""
    reg = reg or registries()
    ex = reg.extractors.get("dlib68").create(**(extractor_options or {}))
    errors, times = [], []
    detected = 0
    try:
        for frame in pose_frames(poses, seed, reg):
            t0 = time.perf_counter()
            obs = ex.extract(frame)
            times.append((time.perf_counter() - t0) * 1000.0)
            if not obs.success:
                continue
            detected += 1
            errors.append(landmark_error(obs.landmarks_2d, frame.truth.landmarks_2d))
    finally:
        ex.close()
    e = np.array(errors) if errors else np.array([np.nan])
    return Accuracy(poses=poses, seed=seed, detected=detected, detection_rate=detected / poses,
                    mean_error_iod=float(e.mean()), median_error_iod=float(np.median(e)),
                    p95_error_iod=float(np.percentile(e, 95)), max_error_iod=float(e.max()),
                    median_ms=float(statistics.median(times)), stats=dict(getattr(ex, "stats", {})))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m faceapp_dlib.accuracy", description=__doc__.split("\n\n")[0])
    p.add_argument("--poses", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    acc = measure(args.poses, args.seed)
    if args.json:
        json.dump(asdict(acc), sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print("\n".join(acc.lines()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
