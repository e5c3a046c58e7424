"""Recording: where the wall time and the bytes of a dataset go.

Rows, per frame unless said otherwise:

- ``render``: the simulated camera's ``read`` (after send, settle, flush), on the recording thread;
- ``encode``: JPEG at the default quality (55) with quality 95 (the default before issue 16) as the
  baseline, an interpolation frame's quarter-size preview, the same face without sensor noise (how
  much of a frame's size is noise), and lossless PNG;
- ``truth row``: formatting the ground-truth row of ``features/sim.csv``;
- ``write``: the encoded bytes to a new file;
- ``pipeline without render``: the recorder fed one pre-rendered frame over and over, so it shows
  what the recorder itself costs on the recording thread once encoding and writing overlap;
- ``record``: a real recording on the simulated head (virtual clock), projected to the default
  500-pose protocol (18,000 frames), with the bytes split into frames / features / samples.csv.

``sequential_ms`` = render + encode + truth + write one after the other; the recorder overlaps all
but render, so its per-frame time should sit near the render time, not near that sum.  Because the
machine may be shared, the ``record`` row also gives CPU time: all threads (``cpu_ms_per_frame``)
and the recording thread alone (``main_thread_cpu_ms_per_frame``, the critical path);
``projected_500_poses_idle_s`` = max(recording thread, all threads / 2 cores) x 18,000.
Without the simulated head only encode and write are measured (on a synthetic image).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from faceapp.bench import median_ms

STAGE = "record"
FRAMES_500 = 18000


def _sim_rig(spec: str = "sim"):
    """(head, transport, camera) of the simulated head, or None when it is not installed."""
    from faceapp.util.errors import UserError
    from faceapp.plugins import registries
    from faceapp.hardware.rig import open_camera, open_transport

    reg = registries()
    if "simulated" not in reg.heads:
        return None
    head = reg.heads.get("simulated")
    try:
        transport = open_transport(head, reg=reg)
        camera = open_camera(spec, head=head, transport=transport, reg=reg)
    except UserError:
        return None
    return head, transport, camera


def _synthetic_frame() -> np.ndarray:
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:480, 0:640]
    base = 128 + 60 * np.sin(x / 40.0) * np.cos(y / 55.0)
    img = np.stack([base, base * 0.8 + 20, base * 0.6 + 40], axis=-1) + rng.normal(0, 2, (480, 640, 3))
    return np.clip(img, 0, 255).astype(np.uint8)


class _Replay:
    """A camera that hands out one frame forever: isolates the recorder's own cost."""

    kind = "replay"
    fps = 30.0

    def __init__(self, frame, clock):
        self.frame, self.clock = frame, clock

    def read(self):
        return self.frame

    def flush(self):
        pass

    def describe(self):
        return "replay"


def _shoot(transport, camera, head):
    """One frame of the same fixed random pose, whatever the camera's settings."""
    transport.send_now(np.random.default_rng(1).uniform(head.mins, head.maxs))
    transport.clock.sleep(head.settle)
    camera.flush()
    return camera.read()


def _folder_split(out: Path) -> dict[str, int]:
    sizes = {"frames": 0, "features": 0, "samples": 0}
    for root, _d, files in os.walk(out):
        for f in files:
            p = Path(root) / f
            key = "frames" if p.parent.name == "frames" else "features" if p.parent.name == "features" else \
                "samples" if f == "samples.csv" else None
            if key:
                sizes[key] += p.stat().st_size
    return sizes


def run(quick: bool = False) -> list[dict]:
    from faceapp.util.clock import VirtualClock
    from faceapp.data.record import Recording, RecordSettings, encode_image, truth_line
    from faceapp.data.schedule import ScheduleParams
    from faceapp.hardware.transport import NullTransport

    runs = 10 if quick else 40
    rows: list[dict] = []
    rig = _sim_rig()
    render_ms = truth_ms = None
    frame = None
    if rig is not None:
        head, transport, camera = rig
        rng = np.random.default_rng(0)

        def render():
            transport.send_now(rng.uniform(head.mins, head.maxs))
            transport.clock.sleep(head.settle)
            camera.flush()
            return camera.read()

        render_ms, _ = median_ms(render, runs)
        frame = _shoot(transport, camera, head)
        image = frame.image
        rows.append({"stage": STAGE, "what": "render (sim camera read, random pose)", "median_ms": render_ms,
                     "runs": runs, "shape": "x".join(map(str, image.shape))})
        camera.close()
        transport.close()
    else:
        image = _synthetic_frame()
        rows.append({"stage": STAGE, "what": "render: simulated head not installed, skipped",
                     "median_ms": float("nan"), "runs": 0})

    tmp = Path(tempfile.mkdtemp(prefix="faceapp-bench-record-"))
    try:
        jpg = RecordSettings(image_format="jpg")
        q95 = RecordSettings(image_format="jpg", jpeg_quality=95)
        enc_ms, _ = median_ms(lambda: encode_image(image, jpg), runs)
        base_ms, _ = median_ms(lambda: encode_image(image, q95), runs)
        jpg_bytes = len(encode_image(image, jpg))
        base_bytes = len(encode_image(image, q95))
        rows.append({"stage": STAGE, "what": f"encode JPEG q{jpg.jpeg_quality} {image.shape[1]}x{image.shape[0]}",
                     "median_ms": enc_ms, "runs": runs, "bytes": jpg_bytes, "baseline": "JPEG q95",
                     "baseline_ms": base_ms, "baseline_bytes": base_bytes, "bytes_ratio": jpg_bytes / base_bytes,
                     "projected_500_poses_MB": jpg_bytes * FRAMES_500 / 1e6})
        ms, _ = median_ms(lambda: encode_image(image, jpg, preview=True), runs)
        rows.append({"stage": STAGE, "what": "encode an interpolation frame's preview (1/4 size)", "median_ms": ms,
                     "runs": runs, "bytes": len(encode_image(image, jpg, preview=True))})
        quiet = _sim_rig("sim:noise=0")
        if quiet is not None:
            qh, qt, qc = quiet
            qimg = _shoot(qt, qc, qh).image
            ms, _ = median_ms(lambda: encode_image(qimg, jpg), runs)
            nb = len(encode_image(qimg, jpg))
            rows.append({"stage": STAGE, "what": f"encode JPEG q{jpg.jpeg_quality}, same camera without sensor noise",
                         "median_ms": ms, "runs": runs, "bytes": nb,
                         "noise_share_of_jpeg_bytes": 1 - nb / jpg_bytes})
            qc.close()
            qt.close()
        png = RecordSettings(image_format="png")
        ms, _ = median_ms(lambda: encode_image(image, png), max(5, runs // 4))
        nb = len(encode_image(image, png))
        rows.append({"stage": STAGE, "what": "encode PNG (zlib level 1, --png)", "median_ms": ms,
                     "runs": max(5, runs // 4), "bytes": nb, "projected_500_poses_MB": nb * FRAMES_500 / 1e6})
        if frame is not None and frame.truth is not None:
            truth_ms, _ = median_ms(lambda: truth_line(frame.truth, 1, 0.0), runs)
            nb = len(truth_line(frame.truth, 1, 0.0))
            rows.append({"stage": STAGE, "what": "format ground-truth row (features/sim.csv)", "median_ms": truth_ms,
                         "runs": runs, "bytes": nb})
        counter = iter(range(10**9))
        data = encode_image(image, jpg)

        def write() -> None:
            with open(tmp / f"{next(counter):06d}.jpg", "wb") as fh:
                fh.write(data)

        write_ms, _ = median_ms(write, runs)
        rows.append({"stage": STAGE, "what": "write one JPEG frame file", "median_ms": write_ms, "runs": runs})

        if rig is not None:
            head = rig[0]
            # the recorder alone: one pre-rendered frame, null transport, no settle
            t = NullTransport(head, clock=VirtualClock())
            params = ScheduleParams(random_frames=5 if quick else 15)
            rec = Recording.create(tmp / "replay", head, RecordSettings(params, settle=0.0), camera={"spec": "replay"})
            t0 = time.perf_counter()
            res = rec.run(t, _Replay(frame, t.clock))
            pipe_ms = (time.perf_counter() - t0) / res.rows * 1000.0
            rows.append({"stage": STAGE, "what": f"pipeline without render ({res.rows} frames, 2 writer threads)",
                         "median_ms": pipe_ms, "runs": 1})

            n_random = 10 if quick else 30
            head, transport, camera = _sim_rig()
            out = tmp / "dataset"
            rec = Recording.create(out, head, RecordSettings(ScheduleParams(random_frames=n_random)),
                                   camera={"spec": "sim"})
            c0, m0, t0 = time.process_time(), time.thread_time(), time.perf_counter()
            res = rec.run(transport, camera)
            wall, cpu, main = time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - m0
            camera.close()
            transport.close()
            per_frame = wall / res.rows * 1000.0
            split = _folder_split(out)
            total = sum(split.values())
            sequential = render_ms + enc_ms + write_ms + (truth_ms or 0.0)
            rows.append({"stage": STAGE, "what": f"record {n_random} poses on sim ({res.rows} frames), per frame",
                         "median_ms": per_frame, "runs": 1, "sequential_ms": sequential,
                         "overlap_gain": sequential / per_frame, "cpu_ms_per_frame": cpu / res.rows * 1000.0,
                         "main_thread_cpu_ms_per_frame": main / res.rows * 1000.0,
                         "projected_500_poses_s": per_frame * FRAMES_500 / 1000.0,
                         # on an idle 2-core machine: the recording thread's CPU time or half of all CPU time
                         "projected_500_poses_idle_s": max(main, cpu / 2) / res.rows * FRAMES_500,
                         "projected_500_poses_MB": total / res.rows * FRAMES_500 / 1e6,
                         "bytes_frames": split["frames"] / total, "bytes_features": split["features"] / total,
                         "bytes_samples": split["samples"] / total, "head_clock_s": res.head_seconds})
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return rows
