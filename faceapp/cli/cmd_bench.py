"""``faceapp bench``: per-stage timings on this machine (medians over several runs)."""
from __future__ import annotations

import argparse
import importlib
import pkgutil

from faceapp import bench
from faceapp.util.errors import UserError
from faceapp.cli.common import print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="time each stage of the pipeline on this machine")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--stage", action="append", metavar="NAME",
                   help="only these stages (e.g. render, features); repeatable")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    stages = sorted(info.name[len("stage_"):] for info in pkgutil.iter_modules(bench.__path__)
                    if info.name.startswith("stage_"))
    unknown = sorted(set(args.stage or []) - set(stages))
    if unknown:
        raise UserError(f"unknown --stage {', '.join(unknown)}; stages: {', '.join(stages)}")
    rows = []
    for name in stages:
        if args.stage and name not in args.stage:
            continue
        module = importlib.import_module(f"{bench.__name__}.stage_{name}")
        for row in module.run(quick=args.quick):
            rows.append(row)
            if not args.json:
                extra = "  ".join(f"{k}={_fmt(v)}" for k, v in row.items()
                                  if k not in ("stage", "what", "median_ms"))
                print(f"{row['stage']:<10} {row['what']:<48} {row['median_ms']:9.3f} ms  {extra}", flush=True)
    if args.json:
        print_json(rows)
    return 0


def _fmt(v: object) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)
