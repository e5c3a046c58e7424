"""``faceapp record``: film a head through the paper's random-motion protocol into a dataset folder.

The first Ctrl-C (or SIGTERM) stops after the frames in flight and leaves a consistent dataset
marked ``aborted``; ``--resume`` continues it exactly where it stopped.  A second Ctrl-C stops at once
(the dataset stays consistent: whole rows only).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from faceapp.data.dataset import META_FILE, read_meta
from faceapp.util.errors import UserError
from faceapp.hardware.head import Head, head_from_dict
from faceapp.util.progress import Progress, format_duration
from faceapp.data.recorder import Recording, RecordSettings, check_new_folder
from faceapp.hardware.rig import default_camera, open_camera, open_transport
from faceapp.data.schedule import ScheduleParams
from faceapp.cli.common import add_head_options, head_from_args, load, print_json

# Protocol options: argparse default None so that --resume can tell "given" from "not given";
# the defaults are ScheduleParams' own.
PROTOCOL_OPTIONS = {
    "random_frames": ("--random-frames", int, "random poses (default 500)"),
    "neutral_ratio": ("--neutral-ratio", float, "share of static holds that are neutral (default 0.75)"),
    "interp_steps": ("--interp-steps", int, "interpolation frames between neutral and random, each way "
                                            "(default 4)"),
    "hold_frames": ("--hold-frames", int, "frames filmed of every static hold (default 7)"),
    "seed": ("--seed", int, "seed of the random poses (default 0)"),
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record a random-motion dataset (commanded values + frames)",
                       description="Drive a head through random poses with neutral poses and interpolation "
                                   "between them, film every step and store commanded values next to each "
                                   "frame (see DESIGN.md, Data on disk).")
    add_head_options(p, required=True)  # for a new dataset; --resume takes the stored head
    p.add_argument("--out", metavar="DIR", required=True, help="dataset folder (new or empty; or --resume)")
    for dest, (flag, typ, help_) in PROTOCOL_OPTIONS.items():
        p.add_argument(flag, dest=dest, type=typ, default=None, metavar="N" if typ is int else "X", help=help_)
    p.add_argument("--settle", type=float, default=None, metavar="S",
                   help="seconds to wait after each command before filming (default: the head's settle, 0.25)")
    p.add_argument("--sobol", action="store_true", default=None,
                   help="draw random poses from a scrambled Sobol sequence (even coverage) instead of uniform")
    p.add_argument("--png", action="store_true", default=None, help="store lossless PNG frames instead of JPEG")
    p.add_argument("--jpeg-quality", type=int, default=None, metavar="Q", help="JPEG quality (default 95)")
    p.add_argument("--camera", metavar="SPEC",
                   help="sim, a webcam index (0), a video file or an image folder (default: the head's camera)")
    p.add_argument("--port", metavar="URL", help="serial device or pyserial URL (overrides the head file)")
    p.add_argument("--transport", metavar="KIND", help="transport kind instead of the head file's (e.g. null)")
    p.add_argument("--resume", action="store_true", help="continue an interrupted recording in --out")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.set_defaults(func=run)


def _settings_from_args(args: argparse.Namespace, head: Head) -> RecordSettings:
    given = {k: getattr(args, k) for k in PROTOCOL_OPTIONS if getattr(args, k) is not None}
    sched = ScheduleParams(**given, sampler="sobol" if args.sobol else "uniform")
    quality = {} if args.jpeg_quality is None else {"jpeg_quality": args.jpeg_quality}
    return RecordSettings(schedule=sched, settle=head.settle if args.settle is None else args.settle,
                          image_format="png" if args.png else "jpg", **quality).check()


def _check_resume_options(args: argparse.Namespace, settings: RecordSettings) -> None:
    """On --resume the stored protocol wins; a contradicting option is an error, not a silent change."""
    stored = settings.schedule.to_dict()
    conflicts = []
    for dest, (flag, *_rest) in PROTOCOL_OPTIONS.items():
        given = getattr(args, dest)
        if given is not None and given != stored[dest]:
            conflicts.append(f"{flag} {given} (recorded with {stored[dest]})")
    if args.settle is not None and args.settle != settings.settle:
        conflicts.append(f"--settle {args.settle} (recorded with {settings.settle})")
    if args.sobol and stored["sampler"] != "sobol":
        conflicts.append(f"--sobol (recorded with sampler {stored['sampler']})")
    if args.png and settings.image_format != "png":
        conflicts.append(f"--png (recorded as {settings.image_format})")
    if conflicts:
        raise UserError("--resume continues with the dataset's own protocol; these options contradict it: "
                        + "; ".join(conflicts) + ". Drop them, or record a new dataset")


def _stored_head(meta: dict[str, Any], out: Path) -> Head:
    """The registered head of the stored head's name (compared with the stored one on resume), else the stored."""
    stored = head_from_dict(meta["head"], source=str(out / META_FILE))
    reg = load()
    return reg.heads.get(stored.name) if stored.name in reg.heads else stored


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    log = sys.stderr
    if args.resume:
        given = head_from_args(args) if (args.head or args.head_file) else None  # its errors come first
        meta = read_meta(out)
        head = _stored_head(meta, out) if given is None else given
        _check_resume_options(args, RecordSettings.from_meta(meta))  # before anything is repaired
        rec = Recording.resume(out, head)
        settings = rec.settings
        camera_spec = args.camera or rec.meta.get("camera", {}).get("spec") or default_camera(head)
    else:
        head = head_from_args(args)
        check_new_folder(out)  # refuse before any device is opened
        settings = _settings_from_args(args, head)
        camera_spec = args.camera or default_camera(head)
        rec = None
    try:
        return _open_and_record(args, out, head, rec, settings, camera_spec, log)
    finally:
        if rec is not None:
            rec.close()


def _open_and_record(args: argparse.Namespace, out: Path, head: Head, rec: Recording | None,
                     settings: RecordSettings, camera_spec: str, log: Any) -> int:
    reg = load()
    with open_transport(head, port=args.port, kind=args.transport, reg=reg) as transport:
        with open_camera(camera_spec, head=head, transport=transport, reg=reg) as camera:
            _check_camera_films_transport(camera, transport)
            if rec is not None:
                _warn_changed_rig(rec.meta, camera_spec, camera, transport, log)
            if rec is None:
                rec = Recording.create(out, head, settings, camera={"spec": camera_spec, "kind": camera.kind,
                                                                     "description": camera.describe(),
                                                                     "fps": camera.fps},
                                       transport={"kind": transport.kind, "description": transport.describe()})
            try:
                return _record(args, rec, transport, camera, log)
            finally:
                rec.close()


def _check_camera_films_transport(camera: Any, transport: Any) -> None:
    """Refuse a camera that films a simulated world the transport does not drive.

    A simulated camera exposes the world it renders as ``camera.world``; the sim transport exposes the
    world it commands as ``transport.world``.  Given any other transport (e.g. ``null``), the sim camera
    makes a world of its own that stays at neutral, so every frame would show the neutral face while
    samples.csv lists random poses.  Real cameras have no ``world`` and are never refused."""
    world = getattr(camera, "world", None)
    if world is not None and world is not getattr(transport, "world", None):
        raise UserError(f"camera {camera.describe()} films the simulated head only when it is driven by the "
                        f"`sim` transport, but the transport is {transport.kind!r}: every frame would show "
                        "the neutral face. Drop --transport (or use --transport sim), or use a real camera")


def _warn_changed_rig(meta: dict[str, Any], camera_spec: str, camera: Any, transport: Any, log: Any) -> None:
    """On --resume a different camera or transport is allowed (a replugged webcam) but said aloud; the
    session entries in dataset.json record what each session used."""
    cam, tr = meta.get("camera") or {}, meta.get("transport") or {}
    if cam.get("spec") is not None and str(cam["spec"]) != camera_spec:
        print(f"faceapp: warning: resuming with camera {camera_spec!r} ({camera.describe()}); the dataset was "
              f"recorded with camera {cam['spec']!r} ({cam.get('description', '?')})", file=log)
    if tr.get("kind") is not None and tr["kind"] != transport.kind:
        print(f"faceapp: warning: resuming with transport {transport.kind!r} ({transport.describe()}); the "
              f"dataset was recorded with transport {tr['kind']!r} ({tr.get('description', '?')})", file=log)


def _record(args: argparse.Namespace, rec: Recording, transport: Any, camera: Any, log: Any) -> int:
    counts = rec.schedule.counts()
    est = rec.estimate_seconds(camera.fps)
    virtual = bool(getattr(transport.clock, "virtual", False))
    fps = f"{camera.fps:g} fps" if camera.fps else "camera rate unknown"
    what = "resuming" if rec.rows_done else "recording"
    print(f"faceapp: {what} {rec.head.name} into {rec.path}: {rec.total - rec.rows_done} of {rec.total} frames "
          f"to go ({counts['steps_by_kind']['neutral']} neutral + {counts['steps_by_kind']['random']} random "
          f"holds x {rec.settings.schedule.hold_frames}, {counts['frames_by_kind']['interp']} interpolation "
          f"frames; {counts['steps']} steps)", file=log)
    print(f"faceapp: estimated {format_duration(est)} on the head (settle {rec.settings.settle:g} s per step "
          f"+ frames at {fps})" + ("; the simulator's clock is virtual, so it takes less wall time" if virtual
                                   else ""), file=log, flush=True)

    stop = threading.Event()
    progress = Progress(rec.total, stream=log, label="recording", start=rec.rows_done,
                        enabled=not args.quiet)
    old = _install_stop_handlers(stop, log)
    try:
        result = rec.run(transport, camera, stop=stop, on_progress=lambda done, total: progress.set(done))
    finally:
        progress.close()
        _restore_handlers(old)
    if args.json:
        print_json({**result.to_dict(), "counts": rec.meta.get("counts"), "estimated_head_seconds": est})
    if result.status == "complete":
        print(f"faceapp: complete: {result.rows} frames in {rec.path} ({result.bytes / 1e6:.1f} MB, "
              f"{format_duration(result.wall_seconds)} wall, {format_duration(result.head_seconds)} on the head)",
              file=log)
        return 0
    print(f"faceapp: stopped: {result.rows} of {result.total} frames kept, dataset marked aborted; continue with "
          f"`faceapp record --out {rec.path} --resume`", file=log)
    return 130


def _install_stop_handlers(stop: threading.Event, log: Any) -> dict[int, Any]:
    """First Ctrl-C / SIGTERM: finish the frames in flight and stop; second Ctrl-C: stop at once."""
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum: int, _frame: Any) -> None:
        if stop.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        stop.set()
        print("\nfaceapp: stopping after the frames in flight (Ctrl-C again to stop at once)", file=log)

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        old[sig] = signal.signal(sig, handler)
    return old


def _restore_handlers(old: dict[int, Any]) -> None:
    for sig, h in old.items():
        signal.signal(sig, h)
