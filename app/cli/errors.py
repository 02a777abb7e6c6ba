"""What the command line tells the shell: its exit codes and the error a user can fix."""

from __future__ import annotations

EXIT_FAILED = 1
"""Exit code of a command that ran and failed (a run that diverged, a failed check, a locked store)."""
EXIT_USAGE = 2
"""Exit code of bad input: a one-line message naming the option or field."""


class UserError(Exception):
    """A problem the user can fix (bad file, bad field); printed without a traceback."""
