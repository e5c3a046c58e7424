"""``faceapp extract --jobs 1`` against ``--jobs N`` on the same dataset, side by side.

    python benchmarks/extract_jobs.py DATASET [--jobs 2] [--repeat 3] [--extractor dlib68]

Each run extracts into a scratch copy of the dataset (``dataset.json`` and ``samples.csv`` copied,
``frames/`` linked), the runs of both settings interleaved (1, N, 1, N, ...) so a change in the
machine's load hits both alike.  Prints the wall and CPU time of every run, the medians, their ratio,
the load average, and whether every run wrote the same bytes (SHA-256 of the file).  On a shared
machine the wall times depend on what else runs; the CPU times (the command and its workers) do
much less, and ``idle_ratio_estimate`` = (CPU with N jobs / N) / CPU with one job is what the ratio
would be with N idle cores.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def scratch_copy(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for name in ("dataset.json", "samples.csv"):
        shutil.copy2(src / name, dst / name)
    os.symlink((src / "frames").resolve(), dst / "frames")
    return dst


def one_run(src: Path, tmp: Path, jobs: int, extractor: str, k: int) -> tuple[float, float, str]:
    """Wall time, CPU time (the command and its worker processes, user + system) and the file's hash."""
    ds = scratch_copy(src, tmp / f"run{k}-jobs{jobs}")
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "faceapp", "extract", str(ds), "--extractor", extractor,
                    "--jobs", str(jobs), "--quiet"], check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    digest = hashlib.sha256((ds / "features" / f"{extractor}.csv").read_bytes()).hexdigest()
    shutil.rmtree(ds)
    return wall, cpu, digest


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--extractor", default="dlib68")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    load0 = os.getloadavg()
    walls: dict[int, list[float]] = {1: [], args.jobs: []}
    cpus: dict[int, list[float]] = {1: [], args.jobs: []}
    digests: set[str] = set()
    with tempfile.TemporaryDirectory(prefix="faceapp-bench-extract-") as tmp:
        for k in range(args.repeat):
            for jobs in (1, args.jobs):
                wall, cpu, digest = one_run(args.dataset, Path(tmp), jobs, args.extractor, k)
                walls[jobs].append(wall)
                cpus[jobs].append(cpu)
                digests.add(digest)
                print(f"run {k + 1}: --jobs {jobs}: {wall:.1f} s wall, {cpu:.1f} s CPU, load {os.getloadavg()[0]:.2f}, "
                      f"sha256 {digest[:16]}", file=sys.stderr, flush=True)
    med = {j: statistics.median(w) for j, w in walls.items()}
    cpu = {j: statistics.median(c) for j, c in cpus.items()}
    out = {"dataset": str(args.dataset), "extractor": args.extractor, "runs": walls, "cpu_runs": cpus,
           "median_s": med, "ratio": med[args.jobs] / med[1], "median_cpu_s": cpu,
           # on an idle machine with at least `jobs` cores the wall time would be about CPU / jobs
           "idle_ratio_estimate": (cpu[args.jobs] / args.jobs) / cpu[1], "identical": len(digests) == 1,
           "loadavg_before": load0, "loadavg_after": os.getloadavg(), "cores": os.cpu_count()}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"median --jobs 1: {med[1]:.1f} s, --jobs {args.jobs}: {med[args.jobs]:.1f} s, "
              f"ratio {out['ratio']:.2f} (CPU {cpu[1]:.1f} vs {cpu[args.jobs]:.1f} s); identical files: {out['identical']}; "
              f"load {load0[0]:.2f} -> {out['loadavg_after'][0]:.2f} on {out['cores']} cores")
    return 0 if out["identical"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
