"""Errors an operator can act on.

Anything raised as :class:`UserError` is printed by the CLI as one clear message (no traceback) and
turned into a non-zero exit code; the GUI shows it in the window.  Programming errors stay ordinary
exceptions so that they are not mistaken for bad input.
"""
from __future__ import annotations

from dataclasses import dataclass


class UserError(Exception):
    """Bad input or an unavailable resource, described so that the user can fix it."""

    exit_code = 2


class FileProblemsError(UserError):
    """A file (a head file, a dataset's ``dataset.json``, a model's manifest) could not be read or
    has invalid fields.

    ``problems`` holds one ``(field_path, message)`` pair per problem so that every mistake in a
    file is reported at once, not one per run.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        self.source = source
        self.problems = list(problems)
        lines = [f"{source}: {len(self.problems)} problem(s)"]
        lines += [f"  {path}: {msg}" if path else f"  {msg}" for path, msg in self.problems]
        super().__init__("\n".join(lines))


class HeadFileError(FileProblemsError):
    """A head file could not be read or has invalid fields (see :class:`FileProblemsError`)."""


class TransportError(UserError):
    """A port is missing, busy, not permitted, or stopped answering."""


class OutputExistsError(UserError):
    """An output file exists and replacing it was not allowed; front ends say how to allow it
    (the CLI: ``--force``), so the core's message names no flag."""


class DuplicateNameError(UserError):
    """Two plugins contributed the same name to one registry."""


@dataclass(frozen=True)
class PluginFailure:
    """A plugin, or one thing a plugin tried to contribute (a user head file), that could not be
    loaded, and why.  Collected in :attr:`faceapp.plugins.Registries.failures` and shown to the
    operator (``faceapp plugins``, a warning on stderr, a dialog in the GUI) instead of being dropped.

    It lives here, beside the errors, rather than in :mod:`faceapp.plugins`, so that hook
    implementations and :mod:`faceapp.hookspecs` can name it without importing the plugin manager.
    """

    name: str
    """What failed: a plugin's entry-point name, or a file name."""
    source: str
    """Where it came from: the distribution and version, or the file's path."""
    error: str
    """One line the operator can act on."""
    detail: str = ""
    """The traceback, when there is one (shown on request)."""
