"""``faceapp plugins``: what is loaded, from which package, which hooks each plugin implements, what
each contributes, and what failed."""
from __future__ import annotations

import argparse
from typing import Any

from faceapp.plugins import KINDS, Registries, disabled_plugins, plugin_hooks, plugin_package
from faceapp.cli.common import load, print_json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plugins", help="list every registered plugin, its hooks and what it contributes")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=run)


def plugin_rows(reg: Registries) -> list[dict[str, Any]]:
    """One row per registered plugin, in registration order, with the hooks it implements."""
    pm = reg.manager
    rows = []
    for name, plugin in pm.list_name_plugin():
        if plugin is None:      # a blocked name
            continue
        package, version = plugin_package(pm, name)
        rows.append({"name": name, "package": package, "version": version, "hooks": plugin_hooks(pm, name)})
    return rows


def contribution_rows(reg: Registries) -> list[dict[str, Any]]:
    rows = []
    for kind in KINDS:
        for e in reg.registry(kind).entries():
            rows.append({"name": e.name, "kind": reg.registry(kind).singular, "plugin": e.plugin,
                         "package": e.package, "version": e.version,
                         "description": getattr(e.item, "description", "") or getattr(e.item, "label", "")})
    return rows


def run(args: argparse.Namespace) -> int:
    reg = load(report=False)
    plugins = plugin_rows(reg)
    rows = contribution_rows(reg)
    failures = [{"name": f.name, "source": f.source, "error": f.error} for f in reg.failures]
    blocked = sorted(disabled_plugins())
    if args.json:
        print_json({"plugins": plugins, "contributions": rows, "failures": failures, "blocked": blocked})
        return 1 if failures else 0
    nwidth = max([len(p["name"]) for p in plugins] + [6])
    print(f"{'PLUGIN':<{nwidth}}  {'PACKAGE':<16}  HOOKS")
    for p in plugins:
        pkg = f"{p['package']} {p['version']}".strip()
        print(f"{p['name']:<{nwidth}}  {pkg:<16}  {', '.join(p['hooks']) or '-'}")
    print()
    width = max([len(r["name"]) for r in rows] + [4])
    kwidth = max([len(r["kind"]) for r in rows] + [4])
    pwidth = max([len(r["plugin"]) for r in rows] + [6])
    print(f"{'KIND':<{kwidth}}  {'NAME':<{width}}  {'PLUGIN':<{pwidth}}  {'PACKAGE':<16}  DESCRIPTION")
    for r in rows:
        pkg = f"{r['package']} {r['version']}".strip()
        print(f"{r['kind']:<{kwidth}}  {r['name']:<{width}}  {r['plugin']:<{pwidth}}  {pkg:<16}  "
              f"{r['description']}")
    for name in blocked:
        print(f"BLOCKED {name} (FACEAPP_DISABLE_PLUGINS)")
    for f in failures:
        print(f"FAILED  {f['name']} ({f['source']}): {f['error']}")
    return 1 if failures else 0
