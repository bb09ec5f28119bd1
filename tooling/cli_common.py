"""What every verb of ``python build.py`` shares: the exit codes, the one way
to report an error, and the parser whose mistakes are one line.

Exit codes (:data:`EXIT_OK` ...): 0 success; 1 a failure (a criterion
failed, an FMU error stopped a run, a check failed, outputs could not be
written); 2 a user's mistake (a bad scenario or campaign file, an unknown
name, a missing FMU or compiler, a wrong option), reported as one line
without a traceback; 130 interrupted with Ctrl-C.  A verb returns one of
them; :func:`tooling.cli.main` turns the exceptions every verb may meet
(Ctrl-C, a build error, a closed pipe) into theirs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

DEFAULT_SCENARIO = "paper_square_wave"


def err(message: str, prefix: str | None = "error") -> None:
    """Report a problem: ``prefix: message`` on stderr (``prefix`` None: the
    message alone).  ``message`` is one line naming what is wrong; the caller
    returns the exit code."""
    print(message if prefix is None else f"{prefix}: {message}", file=sys.stderr)


def shown(path: Path) -> Path:
    """``path`` relative to the current folder when it is under it (for messages)."""
    try:
        return Path(path).resolve().relative_to(Path.cwd())
    except ValueError:
        return Path(path)


class Parser(argparse.ArgumentParser):
    """argparse's parser (subparsers are of the same class), but a mistake in the
    command is argparse's own line (``build.py run: error: argument --fmi: invalid
    choice: ...``) without the usage before it, and exit code 2."""

    def error(self, message: str):
        err(message, prefix=f"{self.prog}: error")
        raise SystemExit(EXIT_USAGE)
