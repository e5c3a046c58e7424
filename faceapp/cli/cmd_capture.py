"""``faceapp capture``: put a pose on a head, wait for it to settle, save one camera frame.

With the simulated head this needs no hardware (its transport and camera share a virtual clock, so
the settle wait is instant); with a real head and a webcam it is the same command.
"""
from __future__ import annotations

import argparse
import sys

from faceapp.hardware.capture import capture_frame, check_image_out, save_image
from faceapp.hardware.poses import PoseLibrary
from faceapp.cli.common import add_head_options, clamp_report, head_from_args, load, parse_values, print_json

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
    out = check_image_out(args.out, args.force)
    head = head_from_args(args)
    requested = PoseLibrary(head).get(args.pose) if args.pose else parse_values(args.values, head)
    cap = capture_frame(head, requested, camera=args.camera, port=args.port, settle=args.settle, reg=load())
    save_image(out, cap.frame.image, args.force)
    notes = clamp_report(head, requested, cap.sent)
    if args.json:
        print_json({"head": head.name, "transport": cap.transport, "camera": cap.camera,
                    "settle": cap.settle, "out": str(out), "time": cap.frame.t,
                    "size": [int(cap.frame.image.shape[1]), int(cap.frame.image.shape[0])],
                    "values": {a.name: float(v) for a, v in zip(head.actuators, cap.sent)}, "clamped": notes})
        return 0
    for n in notes:
        print(f"faceapp: note: {n}", file=sys.stderr)
    print(f"captured {head.name} via {cap.transport} with {cap.camera} after {cap.settle:g} s: {out}")
    return 0
