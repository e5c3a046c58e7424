"""``faceapp heads``, ``faceapp head show NAME``, ``faceapp head validate FILE``."""
from __future__ import annotations

import argparse
from pathlib import Path

from faceapp.util.errors import HeadFileError
from faceapp.hardware.head import Head, load_head_file, mirror_notes
from faceapp.cli.common import load, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("heads", help="list the registered heads")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=run_list)

    h = sub.add_parser("head", help="show or validate one head")
    hsub = h.add_subparsers(dest="head_command", metavar="ACTION", required=True)
    s = hsub.add_parser("show", help="print a head's actuators and transport")
    s.add_argument("name")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=run_show)
    v = hsub.add_parser("validate", help="check a head file and list every problem by field path")
    v.add_argument("file")
    v.set_defaults(func=run_validate)


def run_list(args: argparse.Namespace) -> int:
    reg = load()
    rows = [{"name": e.name, "label": e.item.label, "actuators": len(e.item.actuators),
             "learned": len(e.item.learned), "transport": e.item.transport_kind, "source": e.item.source if Path(e.item.source).is_file() else e.package}
            for e in reg.heads.entries()]
    if args.json:
        print_json(rows)
        return 0
    for r in rows:
        print(f"{r['name']:<20} {r['actuators']:>2} actuators ({r['learned']} learned)  "
              f"transport {r['transport']:<8} {r['label']}  [{r['source']}]")
    return 0


def run_show(args: argparse.Namespace) -> int:
    head = load().heads.get(args.name)
    if args.json:
        out = head.to_dict()
        out["effective_safety"] = head.safety.to_dict(head.names) if head.safety else None
        print_json(out)
        return 0
    print(describe(head))
    return 0


def describe(head: Head) -> str:
    lines = [f"{head.name}: {head.label}"]
    if head.description:
        lines.append(f"  {head.description}")
    t = dict(head.transport)
    lines.append(f"  transport: {t.pop('kind', 'null')}  " +
                 "  ".join(f"{k}={v}" for k, v in t.items() if not isinstance(v, dict)))
    lines.append(f"  settle: {head.settle:g} s")
    if head.safety:
        s = head.safety
        lines.append(f"  safety: watchdog {s.watchdog_s:g} s, hold limit "
                     + (f"{s.hold_limit_s:g} s beyond {s.hold_band:.0%}" if s.hold_limit_s else "off")
                     + "".join(f"; prevent: while {r.when}, {' and '.join(map(str, r.limits))}" for r in s.prevent))
    speeds = head.safety.max_speed if head.safety else [float("inf")] * len(head)
    lines.append(f"  {'ch':>3}  {'name':<24} {'min':>6} {'max':>6} {'neutral':>7} {'speed/s':>7}  learn  label")
    for a, speed in zip(head.actuators, speeds):
        note = f"  (mirrors {a.mirror}{', inverted' if a.mirror_invert else ''})" if a.mirror else ""
        lines.append(f"  {a.channel:>3}  {a.name:<24} {a.min:>6g} {a.max:>6g} {a.neutral:>7g} {speed:>7g}  "
                     f"{'yes' if a.learn else 'no':<5}  {a.label}{note}")
    lines += [f"  note: {where}: {text}" for where, text in mirror_notes(head)]
    return "\n".join(lines)


def run_validate(args: argparse.Namespace) -> int:
    reg = load(report=False)
    try:
        head = load_head_file(args.file)
    except HeadFileError as exc:
        print(str(exc))
        return 1
    problems = []
    kind = head.transport_kind
    if kind not in reg.transports:
        problems.append(("transport.kind", f"unknown transport kind {kind!r}; known: "
                                           f"{', '.join(reg.transports.names()) or 'none'}"))
    else:
        problems += reg.transports.get(kind).validate(head.transport, head)
    if problems:
        print(str(HeadFileError(args.file, problems)))
        return 1
    print(f"{args.file}: ok ({head.name}, {len(head.actuators)} actuators, {len(head.learned)} learned, "
          f"transport {kind})")
    for where, text in mirror_notes(head):
        print(f"  note: {where}: {text}")
    return 0
