"""``faceapp send``: put one pose on a head."""
from __future__ import annotations

import argparse
import sys

from faceapp.hardware.poses import PoseLibrary
from faceapp.hardware.rig import open_transport
from faceapp.cli.common import add_head_options, clamp_report, head_from_args, load, parse_values, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("send", help="send one pose to a head")
    add_head_options(p, required=True)
    p.add_argument("--port", metavar="URL", help="serial device or pyserial URL (overrides the head file)")
    p.add_argument("--transport", metavar="KIND", help="transport kind (overrides the head file), e.g. null")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--pose", metavar="NAME", help="a named pose (`neutral` or one saved in the GUI)")
    g.add_argument("--values", metavar="V1,V2,...", help="one value per actuator, or name=value pairs")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    head = head_from_args(args)
    requested = PoseLibrary(head).get(args.pose) if args.pose else parse_values(args.values, head)
    with open_transport(head, port=args.port, kind=args.transport, reg=load()) as transport:
        sent = transport.send_now(requested)
        kind = transport.describe()
    notes = clamp_report(head, requested, sent)
    if args.json:
        print_json({"head": head.name, "transport": kind,
                    "values": {a.name: float(v) for a, v in zip(head.actuators, sent)}, "clamped": notes})
        return 0
    for n in notes:
        print(f"faceapp: note: {n}", file=sys.stderr)
    print(f"sent to {head.name} via {kind}: " + ", ".join(f"{v:g}" for v in sent))
    return 0
