"""Rendering the simulated head: time per 640x480 frame and memory over many frames.

Rows:

- ``camera read, facial`` : ``SimCamera.read()`` (physics, warp, eyes, mouth, sensor noise, ground
  truth) at random settings of the 11 facial actuators, neck at neutral (what a recording does);
- ``camera read, all 14``  : the same with the neck turning, nodding and tilting too (the whole
  frame is warped);
- ``render only``          : ``Renderer.render`` for fixed channel values (no physics, no truth object);
- ``memory``               : RSS and traced Python allocations before and after 10,000 reads (1,000
  with ``--quick``); the median is the per-frame time over that run.

Poses change every frame (a new command per read), so nothing is served from a cache.
The target (issue 3) is a median of at most 5 ms per frame on a 2-core machine.
"""
from __future__ import annotations

import gc
import resource
import tracemalloc

import numpy as np

from faceapp.bench import median_ms

STAGE = "render"


def _rig():
    from faceapp.plugins import registries

    reg = registries()
    if "simulated" not in reg.heads or "sim" not in reg.transports:
        return None
    from faceapp_head_sim.camera import SimCamera
    from faceapp_head_sim.transport import open_sim

    head = reg.heads.get("simulated")
    transport = open_sim(head, seed=0)
    return head, transport, SimCamera(transport.world)


def _rss_mb() -> float:
    try:
        with open("/proc/self/statm") as fh:
            pages = int(fh.read().split()[1])
        return pages * resource.getpagesize() / 2 ** 20
    except OSError:  # not Linux: peak RSS is the best we have
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def run(quick: bool = False) -> list[dict]:
    rig = _rig()
    if rig is None:
        return [{"stage": STAGE, "what": "simulated head not installed", "median_ms": float("nan"), "runs": 0}]
    head, transport, camera = rig
    rng = np.random.default_rng(0)
    facial = np.array([a.group != "neck" for a in head.actuators])
    runs = 60 if quick else 400

    def reader(neck: bool):
        def step():
            pose = head.neutral.copy()
            mask = np.ones(len(pose), bool) if neck else facial
            pose[mask] = rng.uniform(head.mins[mask], head.maxs[mask])
            transport.send(pose)
            camera.read()
        return step

    rows = []
    for what, neck in (("camera read, facial (neck neutral)", False), ("camera read, all 14 actuators", True)):
        med, times = median_ms(reader(neck), runs=runs, warmup=5)
        rows.append({"stage": STAGE, "what": what, "median_ms": med, "runs": runs,
                     "p90_ms": float(np.percentile(times, 90)), "min_ms": float(min(times))})

    from faceapp_head_sim.params import CHANNELS

    ch = rng.uniform(0, 1, len(CHANNELS))
    med, times = median_ms(lambda: camera.renderer.render(ch, 0.0, 0), runs=runs, warmup=5)
    rows.append({"stage": STAGE, "what": "render only, all channels", "median_ms": med, "runs": runs,
                 "min_ms": float(min(times))})

    frames = 1000 if quick else 10000
    step = reader(False)
    for _ in range(20):
        step()
    gc.collect()
    tracemalloc.start()
    rss0 = _rss_mb()
    traced0 = tracemalloc.get_traced_memory()[0]
    med, _ = median_ms(step, runs=frames, warmup=0)
    gc.collect()
    traced1, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss1 = _rss_mb()
    rows.append({"stage": STAGE, "what": f"memory over {frames} frames", "median_ms": med,
                 "runs": frames, "rss_before_mb": round(rss0, 1), "rss_after_mb": round(rss1, 1),
                 "traced_growth_kb": round((traced1 - traced0) / 1024, 1),
                 "traced_peak_kb": round(peak / 1024, 1)})
    camera.close()
    transport.close()
    return rows
