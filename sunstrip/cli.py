"""The ``sunstrip`` command line: a thin shell over scenes/, render/ and validation/.

Every expected failure (bad scene, bad dataset, bad option, a full disk) prints one line
on stderr and exits with status 2; Ctrl-C (SIGINT) exits with 130 and SIGTERM with 143,
each with one line saying what was kept (what was finished is).
"""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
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
from rich.table import Table

from centroid.registry import NAMES
from scenes.presets import presets as preset_names
from sunstrip.plain_progress import PlainProgress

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
def _sigterm_as_interrupt():
    """While a command runs (in the main thread), SIGTERM raises :class:`Terminated`."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _os_message(exc: OSError) -> str:
    """One line for an operating-system error: the file, the reason."""
    from sunstrip.datasets.files import temp_target

    name = exc.filename or getattr(exc, "target", None)
    reason = exc.strerror or str(exc)
    if isinstance(name, str | Path):  # the file the user knows, not its hidden temporary
        name = temp_target(name)
    return f"{name}: {reason}" if name else f"{reason} (errno {exc.errno})"


def _guarded(fn):
    """Turn the known error types into one line and a non-zero exit, never a traceback
    (``--debug`` adds the cause)."""
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        from render.variant import VariantError
        from scenes.load import SceneError
        from sunstrip.datasets import DatasetError

        try:
            with _sigterm_as_interrupt():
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
            interrupt = _interrupt_behind(exc)
            if interrupt is None:
                raise  # a bug: its traceback is the report
            left = INTERRUPTED.get(fn.__name__, "nothing was committed")
            if isinstance(interrupt, Terminated):
                _fail(f"terminated (SIGTERM); {left}", 143, exc)
            _fail(f"interrupted; {left}", 130, exc)
    return wrapper


def _interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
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


def _progress(transient: bool = False) -> Progress:
    """A progress bar on stderr; a transient one leaves nothing behind (so that a job that
    fails once started prints its one line alone)."""
    return Progress(TextColumn("{task.description}", markup=False), BarColumn(),
                    MofNCompleteColumn(),
                    TimeElapsedColumn(), TimeRemainingColumn(), console=console,
                    transient=transient)


@app.command()
@_guarded
def render(
    config: Annotated[str, typer.Argument(help=SCENE_HELP)],
    out: Annotated[Path, typer.Option("--out", help="run directory to write")],
    spp: Annotated[int | None, typer.Option(
        help="Monte Carlo paths per frame / pixels: the stray light, and the image with "
             "render.integrator = stochastic (the default image has no samples); default: "
             "the scene's render.spp (feng1987: 512)")]
    = None,
    angles_deg: Annotated[str | None, typer.Option(
        "--angles-deg", help="stage sweep START:STOP:COUNT in degrees; default: the "
        "scene's [sweep] (feng1987: -1.2:1.2:901)")] = None,
    seed: Annotated[int | None, typer.Option(
        help="render seed; default: the scene's render.seed (feng1987: 0)")] = None,
    variant: Annotated[str | None, typer.Option(
        help="Mitsuba variant: llvm_ad_mono (default) or cuda_ad_mono")] = None,
    force: Annotated[bool, typer.Option(help="render again, replacing the dataset (of "
                                        "another config too) and what was made from it")]
    = False,
):
    """Render the scene's stage sweep to OUT/frames.exr and OUT/manifest.json."""
    from render.variant import use_variant
    from scenes.load import config_hash, load_scene, replace
    from sunstrip.datasets import rendered_hash
    from sunstrip.render_job import run_render

    scene = load_scene(config)
    updates: dict = {}
    if spp is not None:
        updates["render.spp"] = spp
    if seed is not None:
        updates["render.seed"] = seed
    if angles_deg is not None:
        start, stop, count = parse_angles(angles_deg)
        updates |= {"sweep.start_deg": start, "sweep.stop_deg": stop, "sweep.count": count}
    if updates:
        scene = replace(scene, updates, source="command line")
    use_variant(variant)
    if not force and rendered_hash(out) == config_hash(scene):
        console.print(f"{out}: already rendered with this configuration; nothing to do")
        return
    bar = _progress(transient=True)
    task = bar.add_task(f"render {scene.name}", total=scene.sweep.n_frames)

    def start(done: int, total: int) -> None:  # the bar shows once the directory is ours
        bar.update(task, completed=done)
        bar.start()

    try:
        manifest = run_render(scene, out, force=force, on_start=start,
                              progress=lambda n, total: bar.advance(task, n))
    finally:
        bar.live.stop()  # transient: no blank line before an error
    console.print(f"wrote {out / 'frames.exr'} ({manifest['n_frames']} frames x "
                  f"{manifest['n_pixels']} pixels, {manifest['wall_time_s']:.1f} s)")


@app.command()
@_guarded
def expose(
    run_dir: Annotated[Path, typer.Argument(help="a rendered run directory")],
    realizations: Annotated[int, typer.Option(help="noisy frames K per stage angle")] = 1,
    seed: Annotated[int, typer.Option(help="seed of the temporal noise")] = 0,
    detector: Annotated[Path | None, typer.Option(
        help="TOML file whose [detector] keys replace the scene's")] = None,
    workers: Annotated[int | None, typer.Option(help="processes (default: all CPUs)")] = None,
):
    """Turn RUN_DIR/frames.exr into CCD frames in DN: RUN_DIR/exposed.zarr."""
    from sunstrip.datasets import EXPOSED
    from sunstrip.datasets.exposure import store_bytes
    from sunstrip.expose_job import read_detector_table, run_expose

    if realizations < 1:
        raise UsageError(f"--realizations: {realizations} must be >= 1")
    if seed < 0:
        raise UsageError(f"--seed: {seed} must be >= 0")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers: {workers} must be >= 1")
    det = read_detector_table(detector) if detector else None
    bar = _progress(transient=True)
    task = bar.add_task("expose", total=None)

    def start(n_frames: int) -> None:
        bar.update(task, total=n_frames)
        bar.start()

    try:
        info = run_expose(run_dir, realizations=realizations, noise_seed=seed, detector=det,
                          detector_source=str(detector), workers=workers, on_start=start,
                          progress=lambda n: bar.advance(task, n))
    finally:
        bar.live.stop()  # transient: no blank line before an error
    size_mib = store_bytes(run_dir / EXPOSED) / 2**20
    console.print(f"wrote {run_dir / EXPOSED} ({info['n_frames']} frames x "
                  f"{realizations} realizations, {size_mib:.1f} MiB, "
                  f"{info['wall_time_s']:.2f} s, {info['strips_per_s']:.3g} strips/s)")


@app.command()
@_guarded
def inspect(
    run_dir: Annotated[Path, typer.Argument(help="a run directory")],
    ptc: Annotated[bool, typer.Option(
        "--ptc", help="draw the photon transfer curve of the dataset's detector")] = False,
    out: Annotated[Path | None, typer.Option(
        "--out", help="directory for the figures (implies --figures; default: the run "
                      "directory)")] = None,
    figures: Annotated[bool, typer.Option(
        "--figures", help="draw strips.png (and exposed.png once exposed)")] = False,
):
    """Summarise a run directory; with --figures draw strips.png and exposed.png."""
    from sunstrip.inspect_job import photon_transfer_check, summary

    title, rows, written = summary(run_dir, out, figures=figures or out is not None)
    table = Table(title=f"{run_dir}  ({title})", show_header=False)
    for k, v in rows:
        table.add_row(k, v)
    out_console.print(table)
    if written:
        out_console.print(f"wrote {', '.join(map(str, written))}")
    if not ptc:
        return
    check = photon_transfer_check(run_dir, out)
    if check.note:
        console.print(check.note)
    table = Table(title="photon transfer curve", show_header=True)
    for col in ("", "recovered", "configured", "difference"):
        table.add_column(col)
    for row in check.rows:
        table.add_row(*row)
    out_console.print(table)
    out_console.print(f"wrote {check.figure}")


def _spec(estimator: str, threshold_fraction: float | None, threshold: float | None):
    from centroid.registry import DEFAULT_THRESHOLD_FRACTION, EstimatorSpec

    if threshold is not None and threshold_fraction is not None:
        raise UsageError("--threshold and --threshold-fraction: give one of them")
    if threshold is not None and not threshold >= 0:  # NaN too
        raise UsageError(f"--threshold: {threshold:g} is not a threshold v_g in DN above "
                         "bias (>= 0)")
    try:
        return EstimatorSpec(name=estimator, threshold=threshold,
                             threshold_fraction=DEFAULT_THRESHOLD_FRACTION
                             if threshold_fraction is None else threshold_fraction)
    except ValueError as exc:
        raise UsageError(f"--{exc}".replace("--threshold_fraction", "--threshold-fraction",
                                            1)) from exc


def _channel(channel: str) -> str:
    if channel not in ("x", "y"):
        raise UsageError(f"--channel: {channel!r} is not x or y")
    return channel


def _field(field: str) -> str:
    from centroid.reduction import FIELDS

    if field not in FIELDS:
        raise UsageError(f"--field: {field!r} is not one of {', '.join(FIELDS)}")
    return field


ESTIMATOR_HELP = "one of: " + ", ".join(NAMES)
#: A trade study larger than this needs --yes.
LARGE_STUDY = 10_000


#: Options calibrate and reduce share.
ThresholdFractionOption = Annotated[float | None, typer.Option(
    "--threshold-fraction", help="threshold v_g as a fraction of the calibration sweep's "
    "median peak above bias, fixed (default 0.1)")]
ThresholdOption = Annotated[float | None, typer.Option(
    "--threshold", help="fixed threshold v_g (DN above bias)")]
ChannelOption = Annotated[str, typer.Option("--channel", help="x, or y of a two-axis dataset")]
FieldOption = Annotated[str, typer.Option(
    "--field", help="whole: every strip, truncated images included (a table per regime); "
    "untruncated: whole images only")]


@app.command()
@_guarded
def calibrate(
    run_dir: Annotated[Path, typer.Argument(help="a run directory (its sweep calibrates)")],
    out: Annotated[Path, typer.Option("--out", help="calibration JSON to write")],
    estimator: Annotated[str, typer.Option(help=ESTIMATOR_HELP)] = "centroid",
    threshold_fraction: ThresholdFractionOption = None,
    threshold: ThresholdOption = None,
    kind: Annotated[str, typer.Option(help="piecewise_linear or spline")] = "piecewise_linear",
    segment_arcmin: Annotated[float, typer.Option(
        help="segment length in stage angle (arcmin); half of it where truncated")] = 5.0,
    channel: ChannelOption = "x",
    field: FieldOption = "whole",
    test: Annotated[Path | None, typer.Option(
        help="an independent sweep (another run directory) to score the calibration on")]
    = None,
    force: Annotated[bool, typer.Option(
        help="score on a --test sweep of another design (or other strips) all the same")]
    = False,
):
    """Fit the position-to-angle calibration of RUN_DIR's sweep; write it as JSON."""
    from sunstrip.reduce_job import calibrate_to

    if kind not in ("piecewise_linear", "spline"):
        raise UsageError(f"--kind: {kind!r} is not piecewise_linear or spline")
    if not 0 < segment_arcmin < 1e4:
        raise UsageError(f"--segment-arcmin: {segment_arcmin} must be > 0 and finite")
    spec = _spec(estimator, threshold_fraction, threshold)
    cal, stats = calibrate_to(run_dir, out, spec, test=test, force=force, kind=kind,
                              segment_arcmin=segment_arcmin, channel=_channel(channel),
                              field=_field(field))
    regimes = cal["meta"]["regimes"]
    parts = ", ".join(f"{name} {info['segments']} x {info['segment_arcmin']:g}' "
                      f"({info['angles']} angles, {info['rms_residual_arcsec']:.3f}\" rms)"
                      for name, info in regimes.items())
    console.print(f"wrote {out}: {spec.name}, threshold "
                  f"{cal['reduction']['estimator']['threshold']:.4g} "
                  f"({cal['meta']['source']}); {kind} tables: {parts}")
    if stats is not None:
        console.print(f"out of sample, on {test}: {stats['valid']} of {stats['strips']} "
                      f"strips, error {stats['rms_error_arcsec']:.3f}\" rms, "
                      f"{stats['max_abs_error_arcsec']:.3f}\" max, random 3 sigma "
                      f"{stats['three_sigma_random_arcsec']:.3f}\"")


@app.command()
@_guarded
def reduce(
    run_dir: Annotated[Path, typer.Argument(help="a run directory")],
    out: Annotated[Path, typer.Option("--out", help="CSV of angles to write (and the "
                                      "Parquet file beside it)")],
    cal: Annotated[Path | None, typer.Option(
        help="calibration JSON (it fixes the estimator; default: the lens model)")] = None,
    estimator: Annotated[str | None, typer.Option(
        help=f"{ESTIMATOR_HELP} (without --cal; default centroid)")] = None,
    threshold_fraction: ThresholdFractionOption = None,
    threshold: ThresholdOption = None,
    channel: ChannelOption = "x",
    field: FieldOption = "whole",
    force: Annotated[bool, typer.Option(
        help="use a --cal of another design (or fitted to other strips) all the same")]
    = False,
):
    """Reduce every strip of RUN_DIR to an angle: OUT.csv and OUT.parquet (truth, measured,
    error, flag)."""
    from sunstrip.reduce_job import load_calibration, run_reduce

    _channel(channel)
    calibration = load_calibration(cal) if cal else None
    if calibration is not None:
        if estimator is not None or threshold_fraction is not None or threshold is not None:
            raise UsageError("--estimator/--threshold: the calibration fixes the reduction "
                             f"({calibration.reduction.spec.name}); leave them out with --cal")
        if calibration.meta.get("channel", "x") != channel:
            raise UsageError(f"--channel: {channel} but the calibration is of channel "
                             f"{calibration.meta.get('channel', 'x')}")
    spec = _spec(estimator or "centroid", threshold_fraction, threshold)
    stats = run_reduce(run_dir, spec, calibration, out, channel, field=_field(field),
                       cal_path=cal, force=force)
    random = stats["three_sigma_random_arcsec"]
    console.print(f"wrote {out} and .parquet: {stats['strips']} strips ({stats['source']}), "
                  f"{stats['estimator']}, {stats['valid']} valid ({stats['truncated']} "
                  f"truncated); error {stats['rms_error_arcsec']:.3f}\" rms, "
                  f"{stats['max_abs_error_arcsec']:.3f}\" max "
                  f"({stats['max_abs_error_untruncated_arcsec']:.3f}\" on whole images), "
                  "random 3 sigma " + (f"{random:.3f}\"" if random == random
                                       else "n/a (one realization)"),)
    if calibration is None:
        from sunstrip.reduce_job import UNCALIBRATED

        out_console.print(f"note: {UNCALIBRATED}", soft_wrap=True)


def _mounting(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
        if len(values) != 3 or not all(abs(v) < 1e4 for v in values):
            raise ValueError
    except ValueError as exc:
        raise UsageError(f"--mounting-deg: {text!r} is not three angles A1,A2,A3 in "
                         "degrees") from exc
    return values


@app.command("error-model")
@_guarded
def error_model(
    source: Annotated[Path, typer.Argument(help="an exposed run directory, a reproduce "
                                           "output directory, or a model JSON (--format 42)")],
    out: Annotated[Path, typer.Option("--out", help="model JSON (or 42 FSS block) to write")],
    cal: Annotated[list[Path] | None, typer.Option(
        help="calibration JSON, one per channel (a reproduce output: default its preset's "
        "fit)")] = None,
    fmt: Annotated[str, typer.Option("--format", help="json, or 42: NASA 42's fine sun "
                                     "sensor block (and OUT's .notes.txt)")] = "json",
    sigma_bin_deg: Annotated[float, typer.Option(help="width of the sigma bins")] = 0.2,
    quantisation_arcsec: Annotated[float, typer.Option(
        help="LSB of the output angle (0: not quantised)")] = 0.0,
    frame_period_ms: Annotated[float | None, typer.Option(
        help="one exposure per frame (default: the exposure time)")] = None,
    latency_frames: Annotated[int, typer.Option(help="frames from exposure to output")] = 1,
    filter_alpha: Annotated[float | None, typer.Option(
        help="the tracker's output filter gain (default 1: none)")] = None,
    mounting_deg: Annotated[str, typer.Option(help="body to sensor: A1,A2,A3 (deg), 42's "
                                              "convention")] = "0,0,0",
    mounting_seq: Annotated[int, typer.Option(help="Euler sequence of --mounting-deg")] = 123,
    cross_field_deg: Annotated[float | None, typer.Option(
        help="one axis: |cross angle| up to which the table holds (default: the half "
        "field)")] = None,
    realizations: Annotated[int | None, typer.Option(
        help="a reproduce output's realizations (default: its plan's)")] = None,
    dtsim: Annotated[float, typer.Option(
        help="--format 42: 42's simulation step (Inp_Sim.txt), s; the sample time is "
        "written as whole steps")] = 0.1,
    test: Annotated[Path | None, typer.Option(
        help="a dataset source's held-out sweep: the same scene and sensor at angles "
        "between the nodes, another noise seed (default: a split of the source)")] = None,
    force: Annotated[bool, typer.Option(
        help="write a model whose held-out score fails (it says so)")] = False,
    sensors: Annotated[int | None, typer.Option(
        help="a reproduce output: this many sensor realizations (the sensor Monte "
        "Carlo's; default the preset's one sensor)")] = None,
    temperatures_c: Annotated[str | None, typer.Option(
        help="a reproduce output: the temperature nodes, e.g. -20,0,20,40,60 (the "
        "default)")] = None,
    distances: Annotated[int | None, typer.Option(
        help="a reproduce output: solar distance nodes, perihelion to aphelion (13)")] = None,
    nodes: Annotated[int | None, typer.Option(
        help="a reproduce output: angles of each node sweep (601: 14.4\" apart)")] = None,
):
    """An error model of the sensor for attitude simulators (Basilisk, NASA 42),
    validated on strips held out of it."""
    from sunstrip.error_model_job import ModelOptions, run_error_model

    try:
        defaults = {} if filter_alpha is None else {"filter_alpha": filter_alpha}
        options = ModelOptions(**defaults, sigma_bin_deg=sigma_bin_deg,
                               quantisation_arcsec=quantisation_arcsec,
                               frame_period_ms=frame_period_ms, latency_frames=latency_frames,
                               mounting_euler_deg=_mounting(mounting_deg),
                               mounting_seq=mounting_seq, cross_half_field_deg=cross_field_deg,
                               realizations=realizations, sensors=sensors, force=force)
        grid = _gnc_grid(temperatures_c, distances, nodes)
    except ValueError as exc:
        raise UsageError(str(exc)) from exc
    model, notes = run_error_model(source, list(cal or []), out, fmt=fmt, options=options,
                                   dtsim_s=dtsim, test=test, grid=grid,
                                   step=lambda line: console.print(line, highlight=False))
    axes = ", ".join(
        f"{name}: field {a['field_deg'][0]:.3f}..{a['field_deg'][1]:.3f} deg, sigma "
        f"{a['noise_equivalent_angle_arcsec']:.3f}\"" for name, a in model["axes"].items())
    written = f"{out} and {out.with_suffix('.notes.txt')}" if fmt == "42" else str(out)
    g = model["grid"]
    console.print(f"wrote {written}: {model['provenance']['source']} "
                  f"{model['provenance']['scene']}, {axes}, {len(g['sensor_seeds'])} "
                  f"sensor(s), {len(g['temperature_c'])} temperature(s), "
                  f"{len(g['distance_au'])} solar distance(s)", highlight=False)
    if model.get("validation"):
        console.print(_held_out_line(model["validation"]), highlight=False)
    if notes:
        console.print("what 42 cannot represent:", highlight=False)
    for note in notes:
        console.print(f"- {note}", highlight=False, markup=False)


def _gnc_grid(temperatures_c: str | None, distances: int | None, nodes: int | None):
    """A reproduce source's grid from the options (None: all defaults)."""
    if temperatures_c is None and distances is None and nodes is None:
        return None
    from sunstrip.error_model_reproduce import GridSpec

    kw = {}
    if temperatures_c is not None:
        try:
            kw["temperatures_c"] = tuple(float(v) for v in temperatures_c.split(","))
        except ValueError as exc:
            raise ValueError(f"--temperatures-c: {temperatures_c!r} is not a list of "
                             "degrees C") from exc
        if not all(-100 <= t <= 150 for t in kw["temperatures_c"]):
            raise ValueError(f"--temperatures-c: {temperatures_c!r} is outside -100..150 C")
    if distances is not None:
        if not 1 <= distances <= 101:
            raise ValueError(f"--distances: {distances} is not 1..101")
        kw["distances"] = distances
    if nodes is not None:
        if not 5 <= nodes <= 100_000:
            raise ValueError(f"--nodes: {nodes} is not 5..100000")
        kw["nodes"] = nodes
    return GridSpec(**kw)


def _held_out_line(v: dict) -> str:
    """The held-out score, one line."""
    parts = []
    for name, a in v["axes"].items():
        if a["mean_z"] is None:
            parts.append(f"{name}: no strips")
            continue
        corr = "n/a" if a["bias_correlation"] is None else f"{a['bias_correlation']:.2f}"
        parts.append(f"{name}: mean z {a['mean_z']:+.2f}, std z {a['std_z']:.2f}, "
                     f"{100 * a['beyond_3_sigma']:.1f} % beyond 3 sigma, bias correlation "
                     f"{corr} ({a['strips']} strips)")
    verdict = "passed" if v["passed"] else "FAILED (written with --force)"
    return (f"held out ({v['source']}, nodes {3600 * v['node_spacing_deg']:.1f}\" = "
            f"{v['node_spacing_pixels']:.2f} px, {v['chosen']}): {'; '.join(parts)}: "
            f"{verdict}")


def _check_workers(workers: int, scheduler: str | None) -> None:
    """``--workers`` and ``--scheduler`` of the Dask-capable commands."""
    if workers < 1:
        raise UsageError(f"--workers: {workers} must be >= 1")
    if scheduler is not None and not scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise UsageError(f"--scheduler: {scheduler!r} is not tcp://HOST:PORT")


@app.command()
@_guarded
def reproduce(
    preset: Annotated[str, typer.Argument(help="scene preset or TOML file")] = "feng1987",
    out: Annotated[Path, typer.Option("--out", help="report directory")] = Path(
        "out/reproduce"),
    quick: Annotated[bool, typer.Option(help="the tests' smaller run: 301-angle sweeps, "
                                        "fewer samples and realizations, 8 sensors, 20 "
                                        "instruments, 16 points of the paper's unknowns, "
                                        "181-angle lab-to-flight sweeps and no band "
                                        "transfer; its numbers are noisier than the full "
                                        "run's")]
    = False,
    workers: Annotated[int, typer.Option(
        help="tolerance Monte Carlo: 1 runs it in this process; more: local Dask workers")]
    = 1,
    scheduler: Annotated[str | None, typer.Option(
        help="tolerance Monte Carlo on this Dask scheduler (tcp://HOST:PORT)")] = None,
):
    """The paper's experiment and the validation cases: OUT/report.md, .html, summary.json."""
    from scenes.load import load_scene
    from sunstrip.datasets import guard_output_dir
    from sunstrip.reproduce_job import run_reproduce

    _check_workers(workers, scheduler)
    load_scene(preset)  # a bad preset fails here, before the progress bar
    guard_output_dir(out, "reproduce")
    # a log (not a terminal) gets a line per step and one at least every 30 s
    with _progress() if console.is_terminal else PlainProgress(console) as bar:
        task = bar.add_task("reproduce", total=None)

        def progress(message: str, done: int, total: int) -> None:
            bar.update(task, description=message, completed=done, total=total)

        summary = run_reproduce(preset, out, quick=quick, workers=workers,
                                scheduler=scheduler, progress=progress)
        bar.update(task, description="reproduce: done")
    from report.narrative import tally_text

    # within, better than or missing the paper's figures; "fitted": chosen from them
    tally = tally_text(summary["table"])
    space = summary.get("unknowns")
    verdict = "" if not space else (
        f"over the paper's unknowns ({space['n_points']} points) its < 2\" holds in "
        f"{100 * space['rows']['max_error_arcsec']['holds_fraction']:.0f} %, median max "
        f"error {space['rows']['max_error_arcsec']['median']:.2f}\"; the preset point: ")
    console.print(f"wrote {out / 'report.md'}, report.html, summary.json: {tally}; "
                  f"{verdict}calibrated max error "
                  f"{summary['calibrated_max_error_arcsec']:.2f}\" over the field "
                  f"({summary['estimator']}), random 3 sigma "
                  f"{summary['calibrated_3sigma_arcsec']:.2f}\", subdivision (pixel / max "
                  f"error) {summary['subdivision_max_error']:.1f}",)


@app.command()
@_guarded
def coupling(
    run_dir: Annotated[Path, typer.Argument(help="a two-axis render (channels xy)")],
    out: Annotated[Path | None, typer.Option(
        "--out", help="directory for coupling.json and .png (default: the run directory)")]
    = None,
):
    """Cross-axis coupling of a two-axis render, before and after a 2-D calibration."""
    from sunstrip.inspect_job import CENTRAL_DEG, coupling_check

    worst, written = coupling_check(run_dir, out)
    table = Table(title="cross-axis coupling (worst over the grid, arcsec)")
    for col in ("", "x", "y", f"x, within {CENTRAL_DEG} deg", f"y, within {CENTRAL_DEG} deg"):
        table.add_column(col)
    for label, n in (("reading moves with the other angle", "shift"),
                     ("error after 1-D calibration", "error_1d"),
                     ("error after 2-D calibration", "error_2d")):
        table.add_row(label, *(f"{worst[f'{n}_{ax}_max{w}_arcsec']:.3f}"
                               for w in ("", f"_within_{CENTRAL_DEG}deg") for ax in ("x", "y")))
    out_console.print(table)
    out_console.print(f"wrote {', '.join(map(str, written))}")


@app.command()
@_guarded
def mission(
    scene: Annotated[Path, typer.Argument(help="a scene file with a [mission] section")],
    out: Annotated[Path, typer.Option("--out", help="directory for summary.json, the "
                                      "series, the report and its figures")],
    cal: Annotated[Path, typer.Option(help="the ground calibration (sunstrip calibrate, "
                                      "on exposed strips)")],
    force: Annotated[bool, typer.Option(
        help="use a --cal of another design all the same")] = False,
):
    """The sensor along its orbit: eclipses with the penumbra rendered, the calibrated
    error along the orbit, against the disc's visible fraction and over the field."""
    from sunstrip.mission_job import run_mission

    summary = run_mission(scene, out, cal, force=force,
                          say=lambda line: console.print(line, markup=False))
    w = summary["whole_sun"]
    out_console.print(f"whole Sun: {w['valid']}/{w['strips']} strips, error "
                      + (f"{w['mean_arcsec']:.3f}\" mean, {w['rms_arcsec']:.3f}\" rms"
                         if w["valid"] else "n/a"))


@app.command()
@_guarded
def export(
    run_dir: Annotated[Path, typer.Argument(help="an exposed run directory")],
    fmt: Annotated[str, typer.Option("--format", help="netcdf (CF-1.10, netCDF4), fits, or "
                                     "pyxel (a Pyxel detector YAML + photon frames)")],
    out: Annotated[Path, typer.Option("--out", help="file (a directory for pyxel) to write; "
                                      "it must not exist")],
    seed: Annotated[int, typer.Option(help="pyxel: the seed of its noise models")] = 0,
):
    """Export RUN_DIR's exposure on its stage grid (channel, cross, stage): docs/datasets.md."""
    from sunstrip.export.job import run_export

    done = run_export(run_dir, fmt, out, seed=seed)
    out_console.print(f"wrote {out} ({fmt}: dn {' x '.join(map(str, done['shape']))} "
                      f"(channel, cross, stage, realization, pixel); "
                      f"{len(done['files'])} {dict(fits='HDUs', pyxel='files').get(fmt, 'file')})")


@app.command()
@_guarded
def trade(
    study: Annotated[Path, typer.Argument(help="study TOML file (base scene, [vary], ...: "
                                          "the format is docs/trades.md)")],
    out: Annotated[Path, typer.Option("--out", help="study directory to write")],
    fidelity: Annotated[str, typer.Option(
        help="analytic (closed-form, ideal lens), render (Mitsuba) or both")] = "analytic",
    workers: Annotated[int, typer.Option(help="local Dask worker processes")] = 2,
    scheduler: Annotated[str | None, typer.Option(
        help="run on an existing Dask cluster, tcp://HOST:PORT")] = None,
    yes: Annotated[bool, typer.Option(
        "--yes", help=f"run a study of more than {LARGE_STUDY} points")] = False,
):
    """A trade study: every point's figures, OUT/results.csv (.parquet) and OUT/report.md."""
    import time

    from sunstrip.datasets import guard_output_dir
    from sunstrip.trade_job import ClusterError, run_trade
    from validation.trade_schema import plan_study

    choices = {"analytic": ("analytic",), "render": ("render",),
               "both": ("analytic", "render")}
    if fidelity not in choices:
        raise UsageError(f"--fidelity: {fidelity!r} is not analytic, render or both")
    _check_workers(workers, scheduler)
    plan = plan_study(study)  # a bad study fails here, with one line, before any work
    guard_output_dir(out, "trade")
    n_points = (len(plan.points) + 1) * len(choices[fidelity])
    if n_points > LARGE_STUDY and not yes:
        raise UsageError(f"{study}: {n_points} points (about {n_points / 5 / workers / 3600:.1g}"
                         f" h at 5 analytic points/s per worker); pass --yes to run it")
    with _progress() as bar:
        task = bar.add_task(f"trade {study.name}", total=None)
        clock = {"t0": time.perf_counter(), "done": 0, "todo": 0}

        def start(total: int, cached: int) -> None:
            bar.update(task, total=total, completed=cached)
            clock.update(t0=time.perf_counter(), todo=total - cached)

        def done(_hash: str, ok: bool) -> None:
            bar.advance(task)
            clock["done"] += 1
            if clock["done"] == min(clock["todo"], max(2 * workers, 5)) < clock["todo"]:
                rate = clock["done"] / (time.perf_counter() - clock["t0"])
                console.print(f"trade: {clock['todo']} points to compute, {rate:.3g} per "
                              f"second so far: about {clock['todo'] / rate:.0f} s in all",
                             )

        try:
            run = run_trade(study, out, fidelities=choices[fidelity], workers=workers,
                            scheduler=scheduler, on_start=start, on_done=done)
        except ClusterError as exc:
            raise UsageError(str(exc)) from exc
    for h, reason in run.failed:
        console.print(f"point {h[:12]} failed: {reason}")
    noted = [r for r in run.rows if r["note"]]
    console.print(f"wrote {out / 'results.csv'}, results.parquet, report.md: "
                  f"{len(run.rows)} rows, {len(run.computed)} computed, "
                  f"{len(run.cached)} cached, {len(run.failed)} failed, {len(noted)} with "
                  f"undefined figures (see the report), {run.wall_s:.1f} s",)
    if run.failed:
        raise typer.Exit(1)


@app.command()
@_guarded
def optimize(
    study: Annotated[Path, typer.Argument(help="design-search TOML file (parameters, "
                                          "objectives, constraints: docs/optimize.md)")],
    out: Annotated[Path, typer.Option("--out", help="search directory to write (a rerun "
                                      "resumes its study)")],
    workers: Annotated[int, typer.Option(help="local Dask worker processes")] = 2,
    scheduler: Annotated[str | None, typer.Option(
        help="run on an existing Dask cluster, tcp://HOST:PORT")] = None,
):
    """A design search on Optuna: analytic trials, the best rendered, OUT/report.md."""
    from sunstrip.optimize_job import run_optimize
    from sunstrip.trade_job import ClusterError
    from validation.optimize_schema import plan_optimize

    _check_workers(workers, scheduler)
    plan_optimize(study)  # a bad study fails here, with one line, before any work
    with _progress() as bar:
        task = bar.add_task(f"optimize {study.name}", total=None)

        def start(total: int, finished: int) -> None:
            bar.update(task, total=max(total, finished), completed=finished)

        try:
            run = run_optimize(study, out, workers=workers, scheduler=scheduler,
                               on_start=start, on_trial=lambda _n, _s: bar.advance(task))
        except ClusterError as exc:
            raise UsageError(str(exc)) from exc
    summary = run.summary
    best = summary["best"]
    console.print(f"wrote {out / 'report.md'}, trials.csv, trials.parquet: "
                  f"{summary['trials']} trials ({len(run.computed)} computed now, "
                  f"{summary['feasible_analytic']} feasible analytic), {summary['promoted']} "
                  f"rendered ({summary['feasible_render']} feasible); "
                  + (f"best design trial {best['trial']}: {out / 'best_design.toml'}"
                     if best else "no render-verified design meets the constraints")
                  + f", {run.wall_s:.1f} s")


def command_signals() -> None:
    """Ctrl-C raises KeyboardInterrupt again (Python's own handler), for the commands'
    handling; SIGTERM keeps the caller's handler outside a command and is taken while
    each command runs (:func:`_sigterm_as_interrupt`)."""
    signal.signal(signal.SIGINT, signal.default_int_handler)


def main() -> None:  # pragma: no cover - entry point
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
