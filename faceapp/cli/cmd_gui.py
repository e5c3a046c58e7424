"""``faceapp gui``: the operator window (Qt is imported only when the command runs)."""
from __future__ import annotations

import argparse

from faceapp.cli.common import add_head_options, load


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("gui", help="the operator window: sliders, pose library, live camera with landmarks")
    add_head_options(p)
    p.add_argument("--camera", metavar="SPEC",
                   help="camera to start with: sim, a webcam index (0), a video file or an image folder "
                        "(default: the last one used, else sim)")
    p.add_argument("--extractor", metavar="NAME", help="extractor to start with (e.g. sim, dlib68)")
    p.add_argument("--screenshot", metavar="FILE.png",
                   help="start the window (offscreen without a display), wait for the first camera frame "
                        "with landmarks, save a picture of the window to FILE.png and exit")
    p.add_argument("--timeout", type=float, default=60.0, metavar="S",
                   help="with --screenshot: give up after S seconds (default 60)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from faceapp.gui.app import run as run_gui

    return run_gui(load(), head_name=args.head, head_file=args.head_file, screenshot=args.screenshot,
                   timeout=args.timeout, camera=args.camera, extractor=args.extractor)
