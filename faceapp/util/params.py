"""One declaration per parameter: type, default, unit, range and help, written once.

A stage that takes settings from the operator (the recording protocol, later the mirror loop)
declares each of them as a :class:`Param`.  Everything else is derived from that declaration, so the
command line, the checks and a GUI form cannot drift apart:

- :func:`add_arguments` makes the argparse options (``--random-frames N``, or a switch such as
  ``--sobol`` for a choice);
- :meth:`Param.check` / :func:`check_values` validate a value, with a message that names the
  parameter by its label and unit ("settle time must be >= 0 s, got -1"), never by a CLI flag, so
  the GUI can show the same message;
- :meth:`Param.coerce` turns text (a form field, a flag) into the declared type;
- ``vmin``, ``vmax``, ``choices``, ``unit``, ``label`` and ``help`` are what a form needs for a
  spin box or a combo box.

In the spirit of ScopeFoundry's ``settings.New(name, dtype, initial, unit, vmin, vmax)``, but free of
Qt and of any GUI framework.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from faceapp.util.errors import UserError

TYPES = (int, float, bool, str)
_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


@dataclass(frozen=True)
class Param:
    """One operator-facing parameter.

    ``label`` (default: ``name`` with spaces) is how messages and forms name it; ``flag`` (default:
    ``--`` + ``name`` with dashes) is its command-line option.  ``switch`` makes the option a flag
    without a value that sets the parameter to ``switch`` (``--sobol`` sets ``sampler`` to
    ``"sobol"``).  ``vmax_open`` excludes ``vmax`` itself (a share that must stay below 1).
    ``default_text`` describes a default that depends on context (the head's settle time) in the
    help; ``cli = False`` keeps a parameter off the command line (still checked, still in forms).
    """

    name: str
    type: type
    default: Any
    help: str = ""
    label: str = ""
    unit: str = ""
    vmin: float | None = None
    vmax: float | None = None
    vmax_open: bool = False
    choices: tuple[Any, ...] = ()
    flag: str = ""
    switch: Any = None
    metavar: str | None = None
    default_text: str | None = None
    cli: bool = True

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise TypeError(f"parameter {self.name!r}: type must be one of int, float, bool, str")
        if not self.label:
            object.__setattr__(self, "label", self.name.replace("_", " "))
        if not self.flag:
            object.__setattr__(self, "flag", "--" + self.name.replace("_", "-"))
        object.__setattr__(self, "choices", tuple(self.choices))
        self.check(self.default)  # a declaration whose default is out of its own range is a bug

    # -- values -----------------------------------------------------------------------------------
    def check(self, value: Any) -> Any:
        """Return ``value`` if it has the declared type and lies in range; else raise :class:`UserError`
        naming the parameter (label and unit)."""
        if self.type is int and not _is_int(value):
            raise self._error("an integer", value, exact=True)
        if self.type is float and not (_is_number(value) and math.isfinite(float(value))):
            raise self._error("a finite number", value, exact=True)
        if self.type is bool and not isinstance(value, (bool, np.bool_)):
            raise self._error("true or false", value, exact=True)
        if self.type is str and not isinstance(value, str):
            raise self._error("text", value, exact=True)
        if self.choices and value not in self.choices:
            raise self._error(f"one of {', '.join(map(str, self.choices))}", value)
        if self.vmin is not None and value < self.vmin:
            raise self._error(f">= {self._with_unit(self.vmin)}", value)
        if self.vmax is not None and (value >= self.vmax if self.vmax_open else value > self.vmax):
            raise self._error(f"{'<' if self.vmax_open else '<='} {self._with_unit(self.vmax)}", value)
        return value

    def coerce(self, value: Any) -> Any:
        """``value`` (text from a field or a flag, or a number) converted to the declared type;
        :class:`UserError` naming the parameter if it cannot be.  Does not check the range."""
        if isinstance(value, str) and self.type is not str:
            text = value.strip()
            try:
                if self.type is int:
                    return int(text)
                if self.type is float:
                    return float(text)
            except ValueError:
                raise self._error("an integer" if self.type is int else "a number", value) from None
            if text.lower() in _TRUE:
                return True
            if text.lower() in _FALSE:
                return False
            raise self._error("true or false", value)
        if self.type is int and isinstance(value, (float, np.floating)) and float(value).is_integer():
            return int(value)
        if self.type is int and _is_int(value):
            return int(value)
        if self.type is float and _is_number(value):
            return float(value)
        return value

    def parse(self, value: Any) -> Any:
        """Coerce, then check: what a form field or a command-line option goes through."""
        return self.check(self.coerce(value))

    def _with_unit(self, v: Any) -> str:
        return f"{_fmt(v)} {self.unit}" if self.unit else _fmt(v)

    def _error(self, want: str, value: Any, exact: bool = False) -> UserError:
        """``exact``: show the value as it is (a type error), not as the operator would type it."""
        shown = repr(value.item() if isinstance(value, np.generic) else value) if exact else _fmt(value)
        return UserError(f"{self.label} must be {want}, got {shown}")


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _fmt(v: Any) -> str:
    """A value as the operator typed it: ``-1`` rather than ``-1.0``, text quoted."""
    if isinstance(v, (float, np.floating)) and math.isfinite(v) and float(v).is_integer():
        return str(int(v))
    if isinstance(v, (np.integer, np.floating)):
        return repr(v.item())
    return repr(v)


# -- sets of parameters ---------------------------------------------------------------------------------

def by_name(params: Iterable[Param]) -> dict[str, Param]:
    return {p.name: p for p in params}


def defaults(params: Iterable[Param]) -> dict[str, Any]:
    """The declared default of every parameter, by name."""
    return {p.name: p.default for p in params}


def check_values(params: Iterable[Param], values: Mapping[str, Any]) -> dict[str, Any]:
    """Check every value in ``values`` against its declaration; an unknown name is a programming error."""
    known = by_name(params)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise KeyError(f"no such parameter: {', '.join(unknown)}")
    return {name: known[name].check(v) for name, v in values.items()}


# -- the command line -------------------------------------------------------------------------------------

def add_arguments(parser: argparse.ArgumentParser, params: Sequence[Param], defaults_none: bool = True) -> None:
    """Add one option per parameter (``cli = False`` ones are skipped), ``dest`` = the parameter's name.

    With ``defaults_none`` an option not given stays ``None``, so a caller can tell "given" from "not
    given" (a resumed recording refuses a given value that contradicts the stored one); otherwise it
    holds the declared default.  Values are coerced and range-checked while parsing, so argparse
    reports a bad value next to its flag."""
    for p in params:
        if not p.cli:
            continue
        default = None if defaults_none else p.default
        if p.switch is not None:
            parser.add_argument(p.flag, dest=p.name, action="store_const", const=p.switch, default=default,
                                help=_escape(p.help))
        elif p.type is bool:
            parser.add_argument(p.flag, dest=p.name, action=argparse.BooleanOptionalAction, default=default,
                                help=_escape(_help(p)))
        else:
            parser.add_argument(p.flag, dest=p.name, type=_argparse_type(p), default=default,
                                choices=p.choices or None, metavar=p.metavar or _metavar(p),
                                help=_escape(_help(p)))


def values_from_args(args: argparse.Namespace, params: Iterable[Param]) -> dict[str, Any]:
    """The parameters given on the command line (not ``None``), by name."""
    return {p.name: getattr(args, p.name) for p in params
            if p.cli and getattr(args, p.name, None) is not None}


def _help(p: Param) -> str:
    if p.default_text is not None:
        return f"{p.help} (default: {p.default_text})"
    return f"{p.help} (default {p.default if isinstance(p.default, str) else _fmt(p.default)})"


def _metavar(p: Param) -> str | None:
    if p.choices:
        return None  # argparse shows {a,b}
    return {int: "N", float: "X"}.get(p.type, "TEXT")


def _escape(text: str) -> str:
    return text.replace("%", "%%")  # argparse formats help with %


def _argparse_type(p: Param):
    def convert(text: str) -> Any:
        try:
            return p.parse(text)
        except UserError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    convert.__name__ = p.type.__name__  # argparse names the type in some of its messages
    return convert
