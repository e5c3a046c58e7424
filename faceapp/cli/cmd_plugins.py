"""``faceapp plugins``: what is loaded, from which package, and what failed."""
from __future__ import annotations

import argparse

from faceapp.plugins import KINDS
from faceapp.cli.common import load, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plugins", help="list every registered plugin and what it contributes")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    reg = load(report=False)
    rows = []
    for kind in KINDS:
        for e in reg.registry(kind).entries():
            rows.append({"name": e.name, "kind": reg.registry(kind).singular, "plugin": e.plugin,
                         "package": e.package, "version": e.version,
                         "description": getattr(e.item, "description", "") or getattr(e.item, "label", "")})
    failures = [{"name": f.name, "source": f.source, "error": f.error} for f in reg.failures]
    if args.json:
        print_json({"contributions": rows, "failures": failures})
    else:
        width = max([len(r["name"]) for r in rows] + [4])
        kwidth = max([len(r["kind"]) for r in rows] + [4])
        pwidth = max([len(r["plugin"]) for r in rows] + [6])
        print(f"{'KIND':<{kwidth}}  {'NAME':<{width}}  {'PLUGIN':<{pwidth}}  {'PACKAGE':<16}  DESCRIPTION")
        for r in rows:
            pkg = f"{r['package']} {r['version']}".strip()
            print(f"{r['kind']:<{kwidth}}  {r['name']:<{width}}  {r['plugin']:<{pwidth}}  {pkg:<16}  "
                  f"{r['description']}")
        for f in failures:
            print(f"FAILED  {f['name']} ({f['source']}): {f['error']}")
    return 1 if failures else 0
