"""Errors an operator can act on.

Anything raised as :class:`UserError` is printed by the CLI as one clear message (no traceback) and
turned into a non-zero exit code; the GUI shows it in the window.  Programming errors stay ordinary
exceptions so that they are not mistaken for bad input.
"""
from __future__ import annotations


class UserError(Exception):
    """Bad input or an unavailable resource, described so that the user can fix it."""

    exit_code = 2


class HeadFileError(UserError):
    """A head file could not be read or has invalid fields.

    ``problems`` holds one ``(field_path, message)`` pair per problem so that every mistake in a
    file is reported at once, not one per run.
    """

    def __init__(self, source: str, problems: list[tuple[str, str]]):
        self.source = source
        self.problems = list(problems)
        lines = [f"{source}: {len(self.problems)} problem(s)"]
        lines += [f"  {path}: {msg}" if path else f"  {msg}" for path, msg in self.problems]
        super().__init__("\n".join(lines))


class TransportError(UserError):
    """A port is missing, busy, not permitted, or stopped answering."""


class DuplicateNameError(UserError):
    """Two plugins contributed the same name to one registry."""
