"""The ``faceapp`` command line.

Each module in this package named ``cmd_*.py`` contributes subcommands through ``register(sub)``,
so adding a command means adding a module.  User errors (:class:`~faceapp.util.errors.UserError`) are
printed as one message and exit non-zero; there is never a traceback for bad input.
"""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from typing import Sequence

from faceapp import __version__
from faceapp.util.errors import OutputExistsError, UserError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="faceapp",
        description="Learn to drive an android robot head from face features, and mirror a face onto it.")
    parser.add_argument("--version", action="version", version=f"faceapp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("cmd_"):
            module = importlib.import_module(f"{__name__}.{info.name}")
            module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        code = args.func(args)
    except UserError as exc:
        hint = " (pass --force to replace it)" if isinstance(exc, OutputExistsError) else ""
        print(f"faceapp: error: {exc}{hint}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("faceapp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    return int(code or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
