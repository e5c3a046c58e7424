"""The Mirror page at camera rate (issue 24): frames/s shown, frames dropped and per-stage time of
the page driving the simulated head, beside ``faceapp bench --stage mirror`` measured in the same run.

The page runs as the operator runs it: a window (offscreen, or under Xvfb with
``QT_QPA_PLATFORM=xcb DISPLAY=:99``), the real clock, the model's head (the simulated one, whose
robot view renders the head's face), and a human source that renders too: ``sim-person:identity=1``
(640x480 at 30 frames/s) and, with ``--video FILE``, a video file replayed at its own speed.  The
model is the ``mirror`` stage's (ridge on the distances of 100 settled poses; dlib68 extracts).

Per run: the frames the human view drew per second (from the view's own log, over the mirroring
part), the robot view's, the loop's rows per second, frames dropped/skipped (the feed's counters) as
a share of the frames the source offered, the CPU of this process and of the extractor's and
camera's processes, and the median of each stage; last, the GUI thread's
CPU time to draw one row (fed by hand, so it does not depend on the other threads).  Medians over
``--repeat`` runs are printed last.  Figures are printed, never asserted.

    python benchmarks/mirror_page.py [--repeat 3] [--seconds 12] [--video FILE|person] [--no-stage]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

STAGES = ("extract", "align", "predict", "smooth", "safety", "send", "total")
PERSON = "sim-person:identity=1"


def tiny_model_file(folder: Path) -> Path:
    """The ``mirror`` bench stage's model, saved (dlib68 features of the simulated head)."""
    from faceapp.bench.stage_mirror import _tiny_model
    from faceapp.learn.modelfile import save_model
    from faceapp.plugins import registries

    model, _ = _tiny_model(registries(), 100)
    return save_model(folder / "bench.faceapp", model.estimator, model.meta)


def person_clip(path: Path, seconds: float, fps: int = 30) -> Path:
    """A video file of the simulated person (``sim-person:identity=1``, 640x480), so that the video
    run mirrors a face dlib finds; MJPG in an AVI, which every OpenCV build reads back."""
    import cv2

    from faceapp.plugins import registries

    reg = registries()
    head = reg.heads.get("simulated")
    tr = reg.transports.get("sim").open(head)
    src = reg.frame_sources.get("sim-person").open(PERSON, head=head, transport=tr)
    out = None
    try:
        for _ in range(int(seconds * fps)):
            rgb = np.asarray(src.read().image)
            if out is None:
                out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (rgb.shape[1], rgb.shape[0]))
            out.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    finally:
        if out is not None:
            out.release()
        src.close()
        tr.close()
    return path


def thread_cpu() -> dict[str, float]:
    """CPU seconds of each thread of this process so far, by thread name (Linux ``/proc``; threads
    of one name summed): where the time goes, GUI thread against the workers."""
    import threading

    names = {t.native_id: t.name.split("_")[0] for t in threading.enumerate()}
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for task in Path("/proc/self/task").iterdir():
        try:
            name = names.get(int(task.name)) or (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue     # the thread ended meanwhile
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def process_cpu(pid: int | None) -> float:
    """CPU seconds (user + system) of process ``pid`` so far (0 when there is none or it ended)."""
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def extractor_pid(page: Any) -> int | None:
    """The pid of the session's extractor process (dlib68 in its own process), else None."""
    session = page.live.session if page.live is not None else None
    proc = getattr(getattr(getattr(session, "loop", None), "extractor", None), "_proc", None)
    return getattr(proc, "pid", None)


def camera_pid(page: Any) -> int | None:
    """The pid of the session's camera process (the simulated person in its own process), else None."""
    session = page.live.session if page.live is not None else None
    source = getattr(getattr(getattr(session, "loop", None), "feed", None), "source", None)
    return getattr(source, "pid", None)


def warm_up(model: Path, in_process: bool) -> None:
    """What every process pays once before its first session (importing skops and scikit-learn,
    loading dlib's 100 MB predictor when dlib runs here): not part of the page's frame rate."""
    from faceapp.learn.modelfile import load_model
    from faceapp.plugins import registries

    reg = registries()
    load_model(model, reg=reg)
    if in_process:
        reg.extractors.get("dlib68").create()


def run_page(model: Path, source: str, seconds: float, calibrate: int = 30) -> dict[str, Any]:
    """One session on the page; returns its figures."""
    from PySide6.QtCore import QEventLoop, QTimer

    from faceapp.gui.app import application
    from faceapp.gui.mirror_page import MirrorPage
    from faceapp.plugins import registries

    app = application()
    page = MirrorPage(registries())
    page.resize(1400, 800)
    page.show()
    page.human_view.shown_log = []
    page.robot_view.shown_log = []
    page.form.set_model(str(model))
    page.form.set_source(source)
    page.form.set_values({"calibrate_frames": calibrate, "frames": 0})
    rows: list[tuple[float, str, dict[str, Any], float]] = []   # (wall time, state, stage times, frame time)
    seen = {"seq": 0}

    def sample() -> None:   # the rows the loop made (each once), off the page's own timer
        if page.live is None:
            return
        snap = page.live.snapshot(figures=False)     # the rolling medians would cost the GUI thread
        if snap.seq != seen["seq"] and snap.row is not None:
            seen["seq"] = snap.seq
            rows.append((time.monotonic(), snap.row.state, dict(snap.row.times), float(snap.row.timestamp)))

    poll = QTimer()
    poll.setInterval(5)
    poll.timeout.connect(sample)
    poll.start()
    t0 = time.monotonic()
    if page.start() is None:
        raise SystemExit(f"the page refused to start: {page.error}")
    ev = QEventLoop()
    started: dict[str, float] = {}

    def check() -> None:
        mirroring = [r for r in rows if r[1] != "calibrating"]
        if mirroring and "t" not in started:
            started["t"] = mirroring[0][0]
            first = page.live.snapshot(figures=False)
            started["dropped"], started["skipped"] = first.dropped, first.skipped
            started["human"] = len(page.human_view.shown_log)
            started["robot"] = len(page.robot_view.shown_log)
            started["cpu"] = thread_cpu()
            started["process"] = time.process_time()
            started["pid"] = extractor_pid(page)
            started["extract_cpu"] = process_cpu(started["pid"])
            started["camera_pid"] = camera_pid(page)
            started["camera_cpu"] = process_cpu(started["camera_pid"])
        if not page.running or ("t" in started and time.monotonic() - started["t"] >= seconds) \
                or time.monotonic() - t0 > seconds + 120:
            ev.quit()

    stopper = QTimer()
    stopper.setInterval(50)
    stopper.timeout.connect(check)
    stopper.start()
    ev.exec()
    stopper.stop()
    t_end = time.monotonic()
    cpu_end, process_end = thread_cpu(), time.process_time()
    extract_cpu = process_cpu(started.get("pid")) - started.get("extract_cpu", 0.0)
    camera_cpu = process_cpu(started.get("camera_pid")) - started.get("camera_cpu", 0.0)
    snap = page.live.snapshot() if page.live is not None else None
    page.stop()
    while page.running:
        app.processEvents()
        time.sleep(0.01)
    poll.stop()
    summary = page.summary or {}
    page.shutdown()
    page.close()
    page.deleteLater()
    app.processEvents()
    if "t" not in started or snap is None:
        return {"failed": f"the session never mirrored: {page.error or summary.get('ended')}"}
    span = t_end - started["t"]
    human = [t for t in page.human_view.shown_log if t >= started["t"]]
    robot = [t for t in page.robot_view.shown_log if t >= started["t"]]
    loop_rows = [r for r in rows if r[0] >= started["t"]]
    dropped = snap.dropped - started["dropped"]
    skipped = snap.skipped - started["skipped"]      # a file's frames whose time had passed (in dropped)
    offered = len(loop_rows) + dropped
    stages = {s: statistics.median([r[2][s] for r in loop_rows if r[2].get(s) is not None] or [float("nan")])
              for s in STAGES}
    return {"seconds": round(span, 2), "shown_fps": len(human) / span, "robot_fps": len(robot) / span,
            "loop_fps": len(loop_rows) / span, "dropped": dropped, "offered": offered,
            "skipped": skipped, "dropped_share": dropped / offered if offered else float("nan"),
            "skipped_total": summary.get("skipped_frames"), "behind_max_s": summary.get("behind_max_s"),
            "stage_ms": stages, "ended": summary.get("ended"),
            # the source's time against the wall's over the measured rows: 1.0 is "at its own speed"
            "speed": ((loop_rows[-1][3] - loop_rows[0][3]) / (loop_rows[-1][0] - loop_rows[0][0])
                      if len(loop_rows) > 1 and loop_rows[-1][0] > loop_rows[0][0] else float("nan")),
            "process_cpu_share": (process_end - started.get("process", process_end)) / span,
            "extract_process_cpu_share": extract_cpu / span,
            "camera_process_cpu_share": camera_cpu / span,
            # CPU per row (this process + the extractor's + the camera's): what a quiet machine must
            # give a frame
            "cpu_ms_per_row": 1000 * ((process_end - started.get("process", process_end)) + extract_cpu + camera_cpu)
            / max(len(loop_rows), 1),
            "thread_cpu_share": {k: round((v - started.get("cpu", {}).get(k, 0.0)) / span, 3)
                                 for k, v in sorted(cpu_end.items(), key=lambda kv: -kv[1])
                                 if v - started.get("cpu", {}).get(k, 0.0) > 0.01 * span}}


def gui_cost(repeat: int = 5, frames: int = 40) -> dict[str, float]:
    """CPU ms of the GUI thread to draw one row (human picture with 68 landmarks, the bars, the
    numbers when due), without and with a robot frame beside it: the page's ``_tick`` and the paint,
    fed by hand, so no other thread runs.  Median over ``repeat`` rounds of ``frames`` medians."""
    from faceapp.data.observation import Observation
    from faceapp.gui.app import application
    from faceapp.gui.camera_worker import Shown
    from faceapp.gui.mirror_page import MirrorPage
    from faceapp.gui.mirror_run import LiveState
    from faceapp.live.mirror import MirrorRow
    from faceapp.plugins import registries

    app = application()
    reg = registries()
    page = MirrorPage(reg)
    page.resize(1400, 800)
    page.show()
    page.timer.stop()
    head = reg.heads.get("simulated")
    page.bars.set_head(head, head.learned_names)
    page.live = LiveState()
    rng = np.random.default_rng(0)
    pictures = [rng.integers(0, 256, (480, 640, 3), dtype=np.uint8) for _ in range(4)]
    for _ in range(20):
        app.processEvents()
    out: dict[str, float] = {}
    seq = 0
    for robot in (False, True):
        rounds = []
        for _ in range(repeat):
            cpu = []
            for _ in range(frames):
                seq += 1
                obs = Observation(success=True, confidence=1.0, landmarks_2d=rng.uniform(100, 300, (68, 2)),
                                  frame=seq, timestamp=seq / 30)
                t0 = time.thread_time()
                page.live.put(MirrorRow(seq, seq / 30, True, "mirroring", {s: 1.0 for s in STAGES},
                                        rng.uniform(0, 255, len(head.actuators)), None, obs), pictures[seq % 4])
                if robot:
                    page.robot_view.show_latest(Shown(rgb=pictures[(seq + 1) % 4], frame_seq=seq, observation=None,
                                                      obs_seq=0))
                page._tick()
                app.processEvents()
                cpu.append(time.thread_time() - t0)
            rounds.append(1000 * statistics.median(cpu))
        out["with robot frame" if robot else "human only"] = statistics.median(rounds)
    page.close()
    page.deleteLater()
    app.processEvents()
    return out


def stage_mirror(quick: bool) -> dict[str, float]:
    from faceapp.bench import stage_mirror as sm

    return {r["what"].split(" ")[0]: r["median_ms"] for r in sm.run(quick=quick)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=12.0, help="seconds measured after calibration, per run")
    ap.add_argument("--video", help="also mirror this video file (replayed at its own speed); 'person': a clip "
                                    "of the simulated person written here, --seconds + 20 s long")
    ap.add_argument("--no-stage", action="store_true", help="skip `faceapp bench --stage mirror`")
    ap.add_argument("--model", help="a mirror model file to use (default: the stage's, fitted here)")
    ap.add_argument("--in-process", action="store_true",
                    help="run dlib68 in the page's own process (as before issue 24), not in its own")
    ap.add_argument("--compare", action="store_true",
                    help="each run twice: dlib68 in its own process, then in the page's process")
    ap.add_argument("--json", help="write every figure here")
    args = ap.parse_args()
    from faceapp.gui.app import offscreen_without_display

    offscreen_without_display()
    from faceapp.gui import mirror_run

    own = mirror_run.PROCESS_EXTRACTORS
    modes = [("", own), (" (dlib68 in the page process)", ())] if args.compare else \
        [("", ())] if args.in_process else [("", own)]
    platform = os.environ.get("QT_QPA_PLATFORM", "(default)")
    print(f"cores {len(os.sched_getaffinity(0))}, load {os.getloadavg()[0]:.2f}, platform {platform}, "
          f"dlib68 {'both ways' if args.compare else 'in the page process' if args.in_process else 'in its own process'}, "
          f"{args.repeat} run(s) of {args.seconds:g} s", flush=True)
    sources = [(name + label, spec, kinds) for label, kinds in modes
               for name, spec in [("sim-person", PERSON)] + ([("video", args.video)] if args.video else [])]
    figures: dict[str, list[dict[str, Any]]] = {name: [] for name, _, _ in sources}
    stage: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        model = Path(args.model) if args.model else tiny_model_file(Path(tmp))
        if args.video == "person":
            clip = person_clip(Path(tmp) / "person.avi", args.seconds + 20)
            sources = [(n, str(clip) if spec == "person" else spec, k) for n, spec, k in sources]
        warm_up(model, args.in_process or args.compare)
        for i in range(args.repeat):
            for name, spec, kinds in sources:
                mirror_run.PROCESS_EXTRACTORS = kinds
                f = run_page(model, spec, args.seconds)
                if "failed" in f:      # a clip that ended before the loop, starved, had calibrated
                    print(f"run {i + 1} {name}: {f['failed']} (load {os.getloadavg()[0]:.1f})", flush=True)
                    continue
                figures[name].append(f)
                print(f"run {i + 1} {name}: shown {f['shown_fps']:.1f} frames/s (robot view {f['robot_fps']:.1f}), "
                      f"loop {f['loop_fps']:.1f} rows/s, dropped {f['dropped']} (of which skipped {f['skipped']}) of {f['offered']} "
                      f"({100 * f['dropped_share']:.1f} %), speed {f['speed']:.2f}x, behind up to {f['behind_max_s']} s; stage ms "
                      + ", ".join(f"{s} {v:.2f}" for s, v in f["stage_ms"].items()), flush=True)
                print(f"      CPU (cores busy) extractor process {f['extract_process_cpu_share']:.2f}, "
                      f"camera process {f['camera_process_cpu_share']:.2f}, "
                      f"{f['cpu_ms_per_row']:.0f} ms CPU a row in all; this process {f['process_cpu_share']:.2f}: "
                      + ", ".join(f"{k} {v:.2f}" for k, v in f["thread_cpu_share"].items()), flush=True)
            if not args.no_stage:
                st = stage_mirror(quick=True)
                stage.append(st)
                print(f"run {i + 1} faceapp bench --stage mirror (quick): "
                      + ", ".join(f"{s} {v:.2f}" for s, v in st.items()), flush=True)
    gui = gui_cost()
    print("GUI thread, CPU ms to draw a row (median of 5 x 40): "
          + ", ".join(f"{k} {v:.1f}" for k, v in gui.items()), flush=True)
    print("medians:")
    for name, runs in figures.items():
        if not runs:
            print(f"  page, {name}: no run mirrored")
            continue
        med = {k: statistics.median([r[k] for r in runs]) for k in ("shown_fps", "robot_fps", "loop_fps",
                                                                     "dropped_share", "speed", "cpu_ms_per_row")}
        sm = {s: statistics.median([r["stage_ms"][s] for r in runs]) for s in STAGES}
        print(f"  page, {name}: shown {med['shown_fps']:.1f} frames/s, robot view {med['robot_fps']:.1f}, loop "
              f"{med['loop_fps']:.1f} rows/s, dropped {100 * med['dropped_share']:.1f} %, speed {med['speed']:.2f}x, "
              f"CPU {med['cpu_ms_per_row']:.0f} ms a row; stage ms "
              + ", ".join(f"{s} {v:.2f}" for s, v in sm.items()))
    if stage:
        print("  faceapp bench --stage mirror: " + ", ".join(
            f"{s} {statistics.median([r[s] for r in stage]):.2f}" for s in stage[0]))
    if args.json:
        Path(args.json).write_text(json.dumps({"page": figures, "stage": stage, "gui_cpu_ms": gui}, indent=1,
                                              default=float))
    sys.stdout.flush()


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
