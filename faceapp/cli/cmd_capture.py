"""``faceapp capture``: put a pose on a head, wait for it to settle, save one camera frame.

With the simulated head this needs no hardware (its transport and camera share a virtual clock, so
the settle wait is instant); with a real head and a webcam it is the same command.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2

from faceapp.util.errors import UserError
from faceapp.util.files import atomic_write, check_out_file
from faceapp.hardware.poses import PoseLibrary
from faceapp.hardware.rig import default_camera, open_camera, open_transport
from faceapp.cli.common import add_head_options, clamp_report, head_from_args, load, parse_values, print_json

FORMATS = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("capture", help="send a pose, wait the settle time, save one camera frame")
    add_head_options(p, required=True)
    p.add_argument("--port", metavar="URL", help="serial device or pyserial URL (overrides the head file)")
    p.add_argument("--camera", metavar="SPEC",
                   help="camera: 'sim[:options]', a webcam index, a video file or an image folder "
                        "(default: the head's own camera, e.g. sim for the simulated head)")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--pose", metavar="NAME", help="a named pose (`neutral` or one saved in the GUI)")
    g.add_argument("--values", metavar="V1,V2,...", help="one value per actuator, or name=value pairs")
    p.add_argument("--settle", type=float, metavar="SECONDS",
                   help="wait this long before filming (default: the head file's settle time)")
    p.add_argument("--out", required=True, metavar="FILE.png", help="image file to write (.png or .jpg)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--json", action="store_true", help="print what was done as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    _check_out(out, args.force)
    head = head_from_args(args)
    requested = PoseLibrary(head).get(args.pose) if args.pose else parse_values(args.values, head)
    settle = head.settle if args.settle is None else args.settle
    if not settle >= 0:
        raise UserError(f"--settle must be a number of seconds >= 0, got {args.settle!r}")
    reg = load()
    spec = args.camera or default_camera(head)
    with open_transport(head, port=args.port, reg=reg) as transport:
        with open_camera(spec, head, transport, reg=reg) as camera:
            sent = transport.send_now(requested)
            transport.clock.sleep(settle)
            camera.flush()
            frame = camera.read()
            if frame is None:
                raise UserError(f"camera {spec!r} gave no frame (end of file or folder?)")
            camera_name = camera.describe()
        transport_name = transport.describe()
    _write(out, frame.image, args.force)
    notes = clamp_report(head, requested, sent)
    if args.json:
        print_json({"head": head.name, "transport": transport_name, "camera": camera_name,
                    "settle": settle, "out": str(out), "time": frame.t,
                    "size": [int(frame.image.shape[1]), int(frame.image.shape[0])],
                    "values": {a.name: float(v) for a, v in zip(head.actuators, sent)}, "clamped": notes})
        return 0
    for n in notes:
        print(f"faceapp: note: {n}", file=sys.stderr)
    print(f"captured {head.name} via {transport_name} with {camera_name} after {settle:g} s: {out}")
    return 0


def _check_out(out: Path, force: bool) -> None:
    """Refuse before anything moves: unknown format, existing file, missing or unwritable folder."""
    check_out_file(out, force, example="frame.png")
    if out.suffix.lower() not in FORMATS:
        raise UserError(f"--out {out}: unknown image format {out.suffix or '(none)'!r}; "
                        f"use one of {', '.join(sorted(FORMATS))}")


def _write(out: Path, image, force: bool) -> None:
    ext = out.suffix.lower()
    ok, data = cv2.imencode(".jpg" if ext == ".jpeg" else ext, image)
    if not ok:
        raise UserError(f"--out {out}: could not encode the frame as {ext}")
    try:
        with atomic_write(out, binary=True, overwrite=force) as fh:
            fh.write(data.tobytes())
    except FileExistsError:
        raise UserError(f"--out {out} appeared while capturing; not overwritten (pass --force)") from None
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
