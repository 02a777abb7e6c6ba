"""``mmlab``: the command line. Every error reaches the user as one readable line.

The parser is :mod:`app.cli.parser`; the commands live by group in :mod:`app.cli.model_commands`,
:mod:`app.cli.tuning_commands`, :mod:`app.cli.serve_command`, :mod:`app.cli.lab_protocol_command` and
:mod:`app.cli.study_commands`; :func:`main` (in :mod:`app.cli.entry`) runs one.
"""

from app.cli.entry import main
from app.cli.errors import EXIT_FAILED, EXIT_USAGE, UserError
from app.cli.parser import build_parser, package_version

__all__ = ["EXIT_FAILED", "EXIT_USAGE", "UserError", "build_parser", "main", "package_version"]
