"""Bytes and encode time of the frame storage options, on the frames of a recorded dataset.

    python benchmarks/footprint.py DATASET [--frames 100]

Every option re-encodes the same frames (decoded from the dataset; record with ``--png`` for the
cleanest comparison, though quality-95 JPEGs rank the options the same), and is projected to the
paper's 500-pose protocol: 18,000 frames, of which 4,000 are interpolation frames.
"""
from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import cv2
import numpy as np

FRAMES, INTERP = 18000, 4000


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    files = sorted((args.dataset / "frames").glob("*.*"))
    step = max(1, len(files) // args.frames)
    imgs = [cv2.imread(str(f)) for f in files[::step][:args.frames]]
    Q = cv2.IMWRITE_JPEG_QUALITY
    options = [(f"JPEG q{q}", ".jpg", [Q, q]) for q in (95, 90, 85, 75, 65, 60, 55, 50)]
    options += [("JPEG q55 optimized Huffman", ".jpg", [Q, 55, cv2.IMWRITE_JPEG_OPTIMIZE, 1]),
                ("PNG zlib 1 (lossless)", ".png", [cv2.IMWRITE_PNG_COMPRESSION, 1])]
    preview = [cv2.resize(im, (im.shape[1] // 4, im.shape[0] // 4), interpolation=cv2.INTER_AREA) for im in imgs]
    print(f"{'option':30s} {'KB/frame':>9s} {'enc ms':>7s} {'dec ms':>7s} {'all frames MB':>14s} {'interp as preview MB':>21s}")
    for name, ext, params in options:
        sizes, enc, dec = [], [], []
        for im in imgs:
            t = time.perf_counter()
            buf = cv2.imencode(ext, im, params)[1]
            enc.append(time.perf_counter() - t)
            sizes.append(buf.size)
            t = time.perf_counter()
            cv2.imdecode(buf, cv2.IMREAD_COLOR)
            dec.append(time.perf_counter() - t)
        psize = statistics.mean(cv2.imencode(ext, p, params)[1].size for p in preview)
        kb = statistics.mean(sizes)
        print(f"{name:30s} {kb / 1000:9.1f} {1000 * statistics.median(enc):7.2f} {1000 * statistics.median(dec):7.2f} "
              f"{kb * FRAMES / 1e6:14.0f} {(kb * (FRAMES - INTERP) + psize * INTERP) / 1e6:21.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
