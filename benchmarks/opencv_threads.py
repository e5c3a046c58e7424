"""OpenCV's thread pool on the simulated head's render: 1 thread against OpenCV's default, CPU and
wall time per frame, interleaved in one process (medians over ``--repeat`` rounds).

On a machine whose cores are all busy with our own processes (the demo's recording beside its
extraction worker, ``extract --jobs N``), the CPU figure is the one that counts: a second OpenCV
thread only shortens a frame's wall time when a core is idle.

    python benchmarks/opencv_threads.py [--repeat 8] [--frames 60]
"""
from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from faceapp_head_sim.params import CHANNELS
from faceapp_head_sim.render import Renderer


def poses(n: int, seed: int = 1) -> list[np.ndarray]:
    """Every third pose neutral, the others random facial channels (neck still), as in a recording."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ch = np.zeros(len(CHANNELS))
        if i % 3:
            ch[:] = rng.uniform(-0.2, 1.0, len(CHANNELS)) * (rng.random(len(CHANNELS)) < 0.5)
            ch[-3:] = 0.0
        out.append(ch)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=8)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    default = cv2.getNumThreads()
    chs = poses(args.frames)
    renderer = Renderer(seed=0)
    wall: dict[int, list[float]] = {1: [], default: []}
    cpu: dict[int, list[float]] = {1: [], default: []}
    for _ in range(args.repeat):
        for n in wall:
            cv2.setNumThreads(n)
            w0, c0 = time.perf_counter(), time.process_time()
            for i, ch in enumerate(chs):
                renderer.render(ch, t=i / 30, frame_index=i)
            wall[n].append((time.perf_counter() - w0) / len(chs) * 1e3)
            cpu[n].append((time.process_time() - c0) / len(chs) * 1e3)
    cv2.setNumThreads(default)
    print(f"cores {len(os.sched_getaffinity(0))}, load {os.getloadavg()[0]:.2f}, {args.repeat} rounds of "
          f"{args.frames} frames")
    for n in wall:
        print(f"opencv threads {n}: wall {np.median(wall[n]):.2f} ms/frame, cpu {np.median(cpu[n]):.2f} ms/frame")


if __name__ == "__main__":
    main()
