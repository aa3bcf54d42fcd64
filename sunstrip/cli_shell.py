"""The ``sunstrip`` command line's shell: the app, its consoles and the rules every command
keeps (the commands are in cli_data, cli_reduce and cli_studies; :mod:`sunstrip.cli`
assembles them).

Every expected failure (bad scene, bad dataset, bad option, a full disk) prints one line
on stderr and exits with status 2; Ctrl-C (SIGINT) exits with 130 and SIGTERM with 143,
each with one line saying what was kept (what was finished is).
"""

from __future__ import annotations

import contextlib
import functools
import signal
import threading
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from scenes.presets import presets as preset_names

try:  # typer >= 0.20 parses with its own copy of click
    from typer._click import exceptions as click_errors
except ImportError:  # pragma: no cover - an older typer, on click itself
    from click import exceptions as click_errors


def _clean(text: object) -> str:
    """One line, printable: whitespace runs collapsed, control characters (an ANSI escape
    read from a file, say) shown as escapes, never sent to the terminal."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1]
                   for c in " ".join(str(text).split()))


class _OneLineUsage(click_errors.ClickException):
    """A bad option value or a missing argument: one line, status 2, no usage box."""

    exit_code = 2

    def show(self, file=None) -> None:
        console.print(f"error: {_clean(self.message)}", soft_wrap=True)


def _usage_line(exc: click_errors.UsageError) -> str:
    """``--spp: 'abc': Input should be a valid integer (see sunstrip render --help)``."""
    param = getattr(exc, "param", None)
    if isinstance(exc, click_errors.BadParameter) and param is not None and \
            not isinstance(exc, click_errors.MissingParameter):
        name = "/".join(param.opts) if getattr(param, "param_type_name", "") == "option" \
            else param.human_readable_name
        cause = exc.__cause__
        try:  # typer converts with pydantic, which keeps the value it refused
            value = f" {cause.errors()[0]['input']!r}:"
        except (AttributeError, IndexError, KeyError, TypeError):
            value = ""
        text = f"{name}:{value} {exc.message}"
    else:
        text = exc.format_message()
    where = exc.ctx.command_path if exc.ctx is not None else "sunstrip"
    return f"{text} (see {where} --help)"


class _Commands(typer.core.TyperGroup):
    """The app's commands: typer's usage errors (a bad option value, a missing argument,
    an unknown command) are one line too."""

    def make_context(self, *args, **kwargs):
        try:
            return super().make_context(*args, **kwargs)
        except click_errors.NoArgsIsHelpError:
            raise
        except click_errors.UsageError as exc:
            raise _OneLineUsage(_usage_line(exc)) from exc

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except click_errors.NoArgsIsHelpError:
            raise
        except click_errors.UsageError as exc:
            raise _OneLineUsage(_usage_line(exc)) from exc


app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  cls=_Commands, help="Physically based simulator of linear-CCD sun sensors.")
# no markup and no emoji codes in anything printed: values are echoed as they are
console = Console(stderr=True, markup=False, emoji=False,)
out_console = Console(markup=False, emoji=False,)
#: Set by ``--debug``: an error prints its whole chain of causes and the traceback.
DEBUG = {"on": False}
#: What an interrupted command leaves, by command.
INTERRUPTED = {
    "render": "finished batches are kept; the same command resumes from them",
    "expose": "nothing was committed; the previous exposure, if any, is intact",
    "trade": "finished points are cached; the same command computes only the others",
    "optimize": "finished trials are in OUT/study.db; the same command resumes the study",
    "reproduce": "finished renders are cached; the same command reuses them",
}


#: The presets by name, and a scene file (which may start from one of them).
SCENE_HELP = (f"a preset ({', '.join(preset_names())}) or a scene TOML file (it may start "
              "from one: base = \"feng1987\" and the keys it changes)")


class UsageError(ValueError):
    """A bad command-line value; the message names the option."""


def _version(value: bool) -> None:
    if value:
        from sunstrip import __version__

        out_console.print(f"sunstrip {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(
    debug: Annotated[bool, typer.Option(
        "--debug", help="on an error, print the whole cause and traceback")] = False,
    version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="print the version")] = False,
) -> None:
    """Physically based simulator of linear-CCD sun sensors."""
    DEBUG["on"] = debug


def _fail(message: str, code: int = 2, exc: BaseException | None = None):
    if DEBUG["on"] and exc is not None:
        import traceback

        console.print("".join(traceback.format_exception(exc)).rstrip())
    console.print(f"error: {_clean(message)}", soft_wrap=True)
    raise typer.Exit(code)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread: a command ends as on Ctrl-C (status 143)."""


def _on_sigterm(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one does not cut the cleanup
    raise Terminated()


@contextlib.contextmanager
def sigterm_as_interrupt():
    """While a command runs (in the main thread), SIGTERM raises :class:`Terminated`."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def command_signals() -> None:
    """Ctrl-C raises KeyboardInterrupt again (Python's own handler), for the commands'
    handling; SIGTERM keeps the caller's handler outside a command and is taken while
    each command runs (:func:`sigterm_as_interrupt`)."""
    signal.signal(signal.SIGINT, signal.default_int_handler)


def _os_message(exc: OSError) -> str:
    """One line for an operating-system error: the file, the reason."""
    from sunstrip.datasets.files import temp_target

    name = exc.filename or getattr(exc, "target", None)
    reason = exc.strerror or str(exc)
    if isinstance(name, str | Path):  # the file the user knows, not its hidden temporary
        name = temp_target(name)
    return f"{name}: {reason}" if name else f"{reason} (errno {exc.errno})"


def guarded(fn):
    """Turn the known error types into one line and a non-zero exit, never a traceback
    (``--debug`` adds the cause)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from render.variant import VariantError
        from scenes.load import SceneError
        from sunstrip.datasets import DatasetError

        try:
            with sigterm_as_interrupt():
                return fn(*args, **kwargs)
        except (SceneError, DatasetError, VariantError, UsageError) as exc:
            _fail(str(exc), exc=exc)
        except KeyboardInterrupt as exc:
            left = INTERRUPTED.get(fn.__name__, "nothing was committed")
            if isinstance(exc, Terminated):
                _fail(f"terminated (SIGTERM); {left}", 143, exc)
            _fail(f"interrupted; {left}", 130, exc)
        except OSError as exc:
            _fail(_os_message(exc), exc=exc)
        except MemoryError as exc:
            _fail(f"out of memory ({exc or 'MemoryError'}); nothing was committed: ask for "
                  "less (fewer angles, pixels, realizations or bins)", exc=exc)
        except Exception as exc:
            interrupt = interrupt_behind(exc)
            if interrupt is None:
                raise  # a bug: its traceback is the report
            left = INTERRUPTED.get(fn.__name__, "nothing was committed")
            if isinstance(interrupt, Terminated):
                _fail(f"terminated (SIGTERM); {left}", 143, exc)
            _fail(f"interrupted; {left}", 130, exc)
    return wrapper


def interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C or SIGTERM an exception was raised while handling, if any: an
    extension's import (Dr.Jit's) turns an interrupt into an ImportError."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        if isinstance(exc, KeyboardInterrupt):
            return exc
        exc = exc.__cause__ or exc.__context__
    return None


def parse_angles(text: str) -> tuple[float, float, int]:
    """``START:STOP:COUNT`` in degrees, e.g. ``-1.2:1.2:901``."""
    parts = text.split(":")
    try:
        if len(parts) != 3:
            raise ValueError
        start, stop, count = float(parts[0]), float(parts[1]), int(parts[2])
    except ValueError as err:
        raise UsageError(f"--angles-deg: {text!r} is not START:STOP:COUNT "
                         "(degrees, degrees, integer)") from err
    return start, stop, count


def progress_bar(transient: bool = False) -> Progress:
    """A progress bar on stderr; a transient one leaves nothing behind (so that a job that
    fails once started prints its one line alone)."""
    return Progress(TextColumn("{task.description}", markup=False), BarColumn(),
                    MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                    transient=transient)


def check_workers(workers: int, scheduler: str | None) -> None:
    """``--workers`` and ``--scheduler`` of the Dask-capable commands."""
    if workers < 1:
        raise UsageError(f"--workers: {workers} must be >= 1")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise UsageError(f"--scheduler: {scheduler!r} is not tcp://HOST:PORT")
