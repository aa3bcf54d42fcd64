"""The ``sunstrip`` program's entry point: signals before and after a command.

A command's own Ctrl-C and SIGTERM handling (:func:`sunstrip.cli_shell.guarded`: one line
saying what was kept, status 130 or 143) holds while its function runs. Before that, while
the interpreter imports the CLI and its libraries, an interrupt would print the import's
traceback (or, inside an extension's import, a broken-module error); after it, during the
interpreter's shutdown, a SIGTERM would end the process with -15 and a Ctrl-C with -2, and
libraries' finalizers (a Dask cluster's) print their own tracebacks. So: before, one line
and the signal's status; after, the command has said what it did, its files are closed
and renamed into place, and the process ends at once with the command's status
(``os._exit``: no finalizer runs after the command's own clean-up).
"""

from __future__ import annotations

import os
import signal
import sys

CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
STATE = {"phase": "starting"}


def _on_signal(signum, frame) -> None:
    if STATE["phase"] == "starting":
        os.write(2, b"error: interrupted while starting; nothing was done\n")
    os._exit(CODES.get(signum, 128 + signum))


def _status(exc: SystemExit) -> int:
    if exc.code is None or isinstance(exc.code, int):
        return exc.code or 0
    print(exc.code, file=sys.stderr)  # a message given as the exit code
    return 1


def main() -> None:  # pragma: no cover - exercised by tools/fault_campaign.py's children
    for signum in CODES:
        signal.signal(signum, _on_signal)
    # multiprocessing's resource tracker (a process of its own, Dask's workers') frees
    # what an interrupted cluster left, and would say so in a warning on our stderr
    os.environ["PYTHONWARNINGS"] = ",".join(filter(None, (
        os.environ.get("PYTHONWARNINGS"), "ignore::UserWarning:multiprocessing.resource_tracker")))
    from sunstrip.cli import app, command_signals

    STATE["phase"] = "running"
    command_signals()  # the command's own handling from here on
    code = 0
    try:
        app()
    except SystemExit as exc:
        code = _status(exc)
    except KeyboardInterrupt:  # between commands' handlers: nothing of a command's left
        code = 130
    finally:
        STATE["phase"] = "done"
        for signum in CODES:
            signal.signal(signum, _on_signal)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    main()
