"""Command line: ``ads40tri simulate | import | check | adjust | export | evaluate | report | demo | sweep``.

Thin shims over :mod:`ads40tri.api`. ``--json`` prints one JSON object to
stdout; human messages go to stderr. Errors in the input print one line
``ads40tri: error: ...`` and exit with code 2. ``docs/command-line.md``
describes every command and option.

Importing this module stays cheap: the stages (:mod:`ads40tri.api` and what
it pulls in: GTSAM, scipy, pyproj, matplotlib) are imported by the command
that runs them, not here.
"""

from __future__ import annotations

import json
import sys

from ads40tri.cli.commands import say
from ads40tri.cli.parser import build_parser, command_of
from ads40tri.errors import Ads40Error


def _fail(message: str) -> int:
    """Print ``ads40tri: error: message`` as one line to stderr; the exit code 2."""
    print(f"ads40tri: error: {' '.join(message.splitlines())}", file=sys.stderr, flush=True)
    return 2


def _show_note(message: Warning | str, category: type[Warning], filename: str, lineno: int,
               file: object = None, line: str | None = None) -> None:
    """The package's warnings as one line on stderr (``ads40tri: note: ...``), without Python's source line."""
    say(f"ads40tri: note: {message}")


def main(argv: list[str] | None = None) -> int:
    import warnings

    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(command_of(argv))  # (the other commands' arguments are not built)
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_note
            result = args.func(args)
    except Ads40Error as exc:
        return _fail(str(exc))
    except OSError as exc:  # e.g. a results folder that cannot be written
        where = f"{exc.filename}: " if exc.filename else ""
        return _fail(f"{where}{exc.strerror or exc}")
    code = result.pop("exit_code", 0) if isinstance(result, dict) else 0
    if args.json:
        from ads40tri.report.results import strict_json

        print(json.dumps(strict_json(result), default=str, allow_nan=False))
    return code


__all__ = ["build_parser", "main"]
