"""``mmlab``'s entry point: parse, run the command, and turn every error into one readable line and an exit code."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from app.cli.errors import EXIT_FAILED, EXIT_USAGE, UserError
from app.cli.parser import build_parser
from experiments.store_errors import StoreError


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``mmlab`` command; every error reaches the user as one line.

    Parameters
    ----------
    argv : sequence of str or None
        The command line without the program name; None: ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit code: 0, :data:`~app.cli.errors.EXIT_FAILED` (a run or check that failed, a locked store),
        :data:`~app.cli.errors.EXIT_USAGE` (bad input, with a message naming the option) or 130 (interrupted).
    """
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except StoreError as exc:  # a run or sweep store locked by another connection, or full
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        print(f"error: {type(exc).__name__}: {exc} (run with --debug for details)", file=sys.stderr)
        return EXIT_FAILED
