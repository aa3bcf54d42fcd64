"""The ``sunstrip`` command line: a thin shell over scenes/, render/ and validation/.

Every expected failure (bad scene, bad dataset, bad option, a full disk) prints one line
on stderr and exits with status 2; Ctrl-C (SIGINT) exits with 130 and SIGTERM with 143,
each with one line saying what was kept (what was finished is). The rules are
:mod:`sunstrip.cli_shell`'s; the commands register on its ``app`` from
:mod:`sunstrip.cli_data` (render, expose, inspect, coupling, export),
:mod:`sunstrip.cli_reduce` (calibrate, reduce, error-model) and
:mod:`sunstrip.cli_studies` (reproduce, trade, optimize, mission).
"""

from __future__ import annotations

import sys

import sunstrip.cli_data
import sunstrip.cli_reduce
import sunstrip.cli_studies  # noqa: F401  (the commands register on the app)
from sunstrip.cli_shell import app, command_signals, interrupt_behind

__all__ = ["app", "command_signals", "interrupt_behind", "main"]


def main() -> None:  # pragma: no cover - entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
