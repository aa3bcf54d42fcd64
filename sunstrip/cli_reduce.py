"""The commands that reduce a run directory: calibrate, reduce, and error-model (the
flown error model, its 42 block), with their shared options."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from centroid.registry import NAMES
from sunstrip.cli_shell import (
    UsageError,
    app,
    console,
    guarded,
    out_console,
)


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
@guarded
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
@guarded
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
@guarded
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
