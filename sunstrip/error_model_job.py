"""The ``error-model`` job: a source's calibrated errors to a validated sensor error model.

The sources (:mod:`sunstrip.error_model_sources`, :mod:`sunstrip.error_model_reproduce`)
give the errors on the model's grid and strips held out of it. Every bias variant of
:mod:`sunstrip.gnc.bias` is fitted, scored on one half of the held-out angles, the best
chosen, and scored again on the other half (angles that neither made nor chose it); a
model whose score fails :data:`sunstrip.gnc.holdout.CRITERIA` is refused with one line
naming its node spacing, unless ``--force``. Without held-out strips (a dataset without
``--test``) the model is scored on a split of its own nodes: every other node held out,
so the score is that of a model at twice the spacing (conservative); the model written
uses every node. A model file converts to 42's block (``--format 42``).
"""

from __future__ import annotations

import dataclasses
import datetime
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import sunstrip
from centroid.tracker import TrackerConfig
from sunstrip.datasets import (
    DatasetError,
    atomic_write_bytes,
    guard_outputs,
    output_locks,
)
from sunstrip.datasets.files import MAX_JSON_BYTES, json_text
from sunstrip.error_model_reproduce import GridSpec, reproduce_sweeps
from sunstrip.error_model_sources import Sweeps, dataset_sweeps
from sunstrip.gnc.bias import VARIANTS, BiasVariant, Unresolved
from sunstrip.gnc.build import make_axis, sigma_edges
from sunstrip.gnc.fortytwo import DTSIM_S, fss_block
from sunstrip.gnc.holdout import CRITERIA, HeldOut, score, shortfall
from sunstrip.gnc.model import FORMAT, FRAME_NOTE, ErrorModel, load_model, parse_model
from sunstrip.gnc.sensor import SunSensorModel, check_rotation, dcm_from_euler

FORMATS = ("json", "42")


@dataclass(frozen=True)
class ModelOptions:
    """What the data cannot say: the flight software's output and the mounting.

    Attributes
    ----------
    sigma_bin_deg : target width of the sigma bins
    quantisation_arcsec : LSB of the output angle (0: not quantised)
    frame_period_ms : one exposure per frame (default: the exposure time)
    latency_frames : frames between an exposure and its output
    filter_alpha : the tracker's output filter gain (default :class:`TrackerConfig`'s, 1:
        none)
    mounting_euler_deg, mounting_seq : body to sensor, 42's convention
    cross_half_field_deg : one axis: |angle_y| up to which the x table is assumed to hold
        (default: the x field's half width)
    realizations : a reproduce source's realizations (default: its plan's)
    sensors : a reproduce source's sensor realizations (None: the preset's sensor)
    force : write a model whose held-out score fails (saying so in it)
    """

    sigma_bin_deg: float = 0.2
    quantisation_arcsec: float = 0.0
    frame_period_ms: float | None = None
    latency_frames: int = 1
    filter_alpha: float = TrackerConfig.filter_alpha
    mounting_euler_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mounting_seq: int = 123
    cross_half_field_deg: float | None = None
    realizations: int | None = None
    sensors: int | None = None
    force: bool = False

    def __post_init__(self) -> None:
        checks = [("--sigma-bin-deg", self.sigma_bin_deg, 0 < self.sigma_bin_deg < 90),
                  ("--quantisation-arcsec", self.quantisation_arcsec,
                   0 <= self.quantisation_arcsec < 3600),
                  ("--latency-frames", self.latency_frames, 0 <= self.latency_frames <= 100),
                  ("--filter-alpha", self.filter_alpha, 0 < self.filter_alpha <= 1)]
        if self.frame_period_ms is not None:
            checks.append(("--frame-period-ms", self.frame_period_ms,
                           0 < self.frame_period_ms < 1e7))
        if self.cross_half_field_deg is not None:
            checks.append(("--cross-field-deg", self.cross_half_field_deg,
                           0 < self.cross_half_field_deg < 90))
        if self.realizations is not None:
            checks.append(("--realizations", self.realizations, 2 <= self.realizations <= 1000))
        if self.sensors is not None:
            checks.append(("--sensors", self.sensors, 1 <= self.sensors <= 1000))
        for name, value, ok in checks:
            if not (ok and np.isfinite(value)):
                raise ValueError(f"{name}: {value} is out of range")
        try:
            check_rotation(dcm_from_euler(self.mounting_euler_deg, self.mounting_seq))
        except ValueError as exc:
            raise ValueError(f"--mounting-seq: {exc}") from exc


def assemble(sw: Sweeps, options: ModelOptions, variant: BiasVariant = VARIANTS[0],
             validation: dict | None = None) -> ErrorModel:
    """The model of a source's sweeps (validated).

    Raises
    ------
    DatasetError
        An axis without valid nodes; :class:`~sunstrip.gnc.bias.Unresolved`: the nodes
        do not resolve ``variant``.
    """
    axes = {}
    for name in sw.err:
        try:
            axes[name] = make_axis(sw.err[name], sw.flags[name], sw.angle_x_deg,
                                   sw.angle_y_deg, axis=name, reference=sw.reference,
                                   sigma_bin_deg=options.sigma_bin_deg,
                                   quantisation_arcsec=options.quantisation_arcsec,
                                   variant=variant, pixels_per_tan=sw.pixels_per_tan)
        except Unresolved:
            raise
        except ValueError as exc:
            raise DatasetError(f"{sw.provenance['path']}: {exc}") from exc
    cross = None
    if len(axes) == 1:
        lo, hi = axes["x"]["field_deg"]
        half = options.cross_half_field_deg or min(-lo, hi)
        if half <= 0:
            raise DatasetError(f"{sw.provenance['path']}: the x field {lo:g}..{hi:g} deg "
                               "does not hold the boresight; give --cross-field-deg")
        cross = [-half, half]
    det = sw.scene.detector
    period = options.frame_period_ms or det.exposure_time_ms
    a = options.filter_alpha
    dcm = dcm_from_euler(options.mounting_euler_deg, options.mounting_seq)
    t_ref, d_ref = sw.reference
    model = {
        "format": FORMAT, "frame": FRAME_NOTE, "axes_measured": sorted(axes),
        "mounting": {"dcm_sensor_from_body": dcm.tolist(),
                     "euler_deg": [float(v) for v in options.mounting_euler_deg],
                     "euler_seq": options.mounting_seq},
        "cross_field_deg": cross,
        "grid": {"sensor_seeds": [int(v) for v in sw.sensor_seeds],
                 "temperature_c": sw.temperature_c.tolist(),
                 "distance_au": sw.distance_au.tolist(),
                 "angle_y_deg": sw.angle_y_deg.tolist(), "angle_x_deg": sw.angle_x_deg.tolist()},
        "reference_distance_au": float(sw.distance_au[d_ref]),
        "reference_temperature_c": float(sw.temperature_c[t_ref]), "axes": axes,
        "timing": {"exposure_time_ms": det.exposure_time_ms, "frame_period_ms": period,
                   "update_rate_hz": 1000.0 / period, "latency_frames": options.latency_frames,
                   "latency_s": options.latency_frames * period / 1000.0, "filter_alpha": a,
                   "filter_lag_frames": (1 - a) / a},
        "conditions": sw.conditions,
        "provenance": sw.provenance | {
            "sunstrip_version": sunstrip.__version__,
            "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")},
        "validation": validation,
        "notes": _notes(sw, options, cross)}
    return parse_model(model, "model")


def _notes(sw: Sweeps, options: ModelOptions, cross) -> list[str]:
    notes = [f"the random sigma is the scatter of {sw.provenance['realizations']} "
             "realizations per node, pooled over bins of the axis's angle and over the "
             "sensors",
             "the bias is the mean calibrated error of the valid realizations at a node: "
             "it holds the calibration's residual and that mean's own noise (sigma / "
             "sqrt(K)); between the nodes it is the bias model's (bias_model)"]
    if len(sw.sensor_seeds) > 1:
        notes.append(f"{len(sw.sensor_seeds)} sensors, each with its own PRNU and dark "
                     "pattern and its own calibration (the sensor Monte Carlo's seeds): "
                     "give sensor=k to measure, or draw one per run (draw_sensor)")
    if cross is not None:
        notes.append(f"one axis: the cross angle was not varied (0 deg); the x table is "
                     f"assumed to hold for |angle_y| <= {cross[1]:.4f} deg, its cross "
                     "coupling not included (a two-axis dataset measures it)")
    if options.frame_period_ms is None:
        notes.append("the frame period is the exposure time (readout not modelled)")
    if len(sw.distance_au) == 1:
        notes.append(f"one solar distance ({sw.distance_au[0]:.5g} AU) and one SNR "
                     f"({sw.conditions['peak_snr'][0]:.4g} at the peak pixel)")
    if len(sw.temperature_c) == 1:
        notes.append(f"one temperature ({sw.temperature_c[0]:g} C)")
    return notes


def node_spacing_deg(sw: Sweeps, axis: str) -> float:
    """The largest step between adjacent nodes of the axis's own angle."""
    own = sw.angle_x_deg if axis == "x" else sw.angle_y_deg
    if len(own) < 2:
        return 0.0
    return float(np.max(np.diff(own)))


def _split(sw: Sweeps) -> tuple[Sweeps, tuple[HeldOut, ...]]:
    """Every other x node held out: the even nodes make the model, the odd score it."""
    keep = np.arange(len(sw.angle_x_deg)) % 2 == 0
    train = dataclasses.replace(
        sw, angle_x_deg=sw.angle_x_deg[keep],
        err={k: v[..., keep, :] for k, v in sw.err.items()},
        flags={k: v[..., keep, :] for k, v in sw.flags.items()}, held=())
    held = HeldOut(sw.angle_x_deg[~keep], sw.angle_y_deg, sw.temperature_c,
                   sw.distance_au, {k: v[..., ~keep, :] for k, v in sw.err.items()},
                   "split: every other node of the source")
    return train, (held,)


def _variant_scores(train: Sweeps, options: ModelOptions, choose_on: list[HeldOut]):
    """Each variant's model on ``train`` scored on ``choose_on``: (variant, worst
    shortfall over the axes, per-axis scores or None where the nodes do not resolve it)."""
    rows = []
    for variant in VARIANTS:
        try:
            sm = SunSensorModel(assemble(train, options, variant))
        except Unresolved:
            rows.append((variant, float("inf"), None))
            continue
        axes = score(sm, choose_on)
        rows.append((variant, max(shortfall(a) for a in axes.values()), axes))
    return rows


def validate(sw: Sweeps, options: ModelOptions) -> tuple[BiasVariant, dict]:
    """Choose the bias variant on half the held-out angles, score it on the other half.

    Returns
    -------
    variant, validation : the chosen variant and the model's ``validation`` record

    Notes
    -----
    The choice is the variant of least shortfall (:func:`sunstrip.gnc.holdout.shortfall`)
    on the even held-out angles; within 2 % of the least, the simplest. The score written
    is the chosen variant's on the odd held-out angles, which neither made nor chose it.
    """
    if sw.held:
        train, held, source = sw, sw.held, "test"
    else:
        train, held = _split(sw)
        source = "split"
    check_nodes(sw, options)
    rows = _variant_scores(train, options, [h.select(0) for h in held])
    best = min(r[1] for r in rows)
    if not np.isfinite(best):
        chosen = VARIANTS[0]
    else:
        chosen = next(r[0] for r in rows if r[1] <= best * 1.02)
    sm = SunSensorModel(assemble(train, options, chosen))
    axes = score(sm, [h.select(1) for h in held])
    each = [{"label": h.label, "axes": score(sm, [h.select(1)])} for h in held]
    spacing = max(node_spacing_deg(train, a) for a in sw.err)
    passed = all(a["passed"] for a in axes.values())
    record = {
        "source": source, "path": None if source == "split" else
        "; ".join(h.label for h in held),
        "node_spacing_deg": spacing,
        "node_spacing_pixels": spacing * 3600 / sw.pixel_angle_arcsec,
        "criteria": dict(CRITERIA),
        "variants": [{"name": v.name, "shortfall": None if not np.isfinite(f) else float(f),
                      "axes": a} for v, f, a in rows],
        "chosen": chosen.name, "axes": axes, "held_out": each, "passed": passed,
        "forced": bool(options.force and not passed)}
    return chosen, record


def check_nodes(sw: Sweeps, options: ModelOptions) -> None:
    """Refuse, with one line, sweeps too short to make a model (2 stage angles) and to
    hold angles out of it (2 for each of choosing and scoring): a one-angle sweep; and
    sigma bins so narrow that they would fill the memory (``--sigma-bin-deg 1e-9``)."""
    train, held, source = (sw, sw.held, "test") if sw.held else (*_split(sw), "split")
    path = sw.provenance.get("path", "the source")
    for name in sw.err:
        own = sw.angle_x_deg if name == "x" else sw.angle_y_deg
        if len(own) >= 2:
            try:  # counts the bins before it makes them
                sigma_edges(own, np.zeros(len(own)), options.sigma_bin_deg)
            except ValueError as exc:
                raise DatasetError(f"{path}: {exc}") from exc
    short = [(h.label, len(h.angle_x_deg)) for h in held if len(h.angle_x_deg) < 2]
    if len(train.angle_x_deg) >= 2 and not short:
        return
    if source == "split":
        raise DatasetError(f"{path}: {len(sw.angle_x_deg)} stage angle(s); an error model "
                           "needs at least 4 (every other one is held out, to choose the "
                           "bias model and to score it)")
    if len(train.angle_x_deg) < 2:
        raise DatasetError(f"{path}: {len(train.angle_x_deg)} stage angle(s); an error "
                           "model needs at least 2")
    label, n = short[0]
    raise DatasetError(f"--test: {label}: {n} stage angle(s); the held-out sweep needs at "
                       "least 2 (one half chooses the bias model, the other scores it)")


#: A model's bytes per (sensor, temperature, distance, node) of its tables, about (the
#: bias and its flag; measured: 25).
MODEL_BYTES_PER_NODE = 28


def _check_model_size(spec: GridSpec) -> None:
    """Refuse, before any work, a reproduce grid whose model sunstrip could not read back
    (:data:`~sunstrip.datasets.files.MAX_JSON_BYTES`)."""
    sensors, temps = spec.sensors or 1, len(spec.temperatures_c)
    size = MODEL_BYTES_PER_NODE * sensors * temps * spec.distances * spec.nodes
    if size > MAX_JSON_BYTES:
        raise DatasetError(f"--sensors {sensors}, --temperatures-c ({temps}), --distances "
                           f"{spec.distances}, --nodes {spec.nodes}: a model of about "
                           f"{size / 2**20:.0f} MiB, more than sunstrip reads back "
                           f"({MAX_JSON_BYTES >> 20} MiB); give fewer")


def refusal(record: dict) -> str:
    """The one line of a failed held-out score."""
    name, worst = next((n, a) for n, a in record["axes"].items() if not a["passed"])
    spacing = record["node_spacing_deg"] * 3600
    c = CRITERIA
    if worst["mean_z"] is None:
        what = f"{worst['strips']} held-out strips"
    else:
        what = (f"mean z {worst['mean_z']:+.2f} (|.| <= {c['max_abs_mean_z']:g}), std z "
                f"{worst['std_z']:.2f} ({c['min_std_z']:g}..{c['max_std_z']:g}), "
                f"{100 * worst['beyond_3_sigma']:.1f} % beyond 3 sigma "
                f"(<= {100 * c['max_beyond_3_sigma']:g} %)")
    split = " (a split of the source: every other node)" if record["source"] == "split" \
        else ""
    return (f"the held-out score fails at {spacing:.1f}\" node spacing "
            f"({record['node_spacing_pixels']:.2f} pixel){split}: axis {name}, "
            f"{record['chosen']}: {what}; use finer nodes, or --force")


def model_outputs(out: Path, fmt: str) -> list[Path]:
    """Every file ``error-model`` writes: the model or 42's block, and the block's notes."""
    out = Path(out)
    return [out] + ([out.with_suffix(".notes.txt")] if fmt == "42" else [])


def refuse_own_inputs(src: Path, cal_paths: list[Path], outputs: list[Path],
                      test: Path | None = None) -> None:
    """Refuse, before any work, an output that is one of the inputs (the model converted,
    a calibration, the held-out sweep) or lies in a dataset other than the source, or is
    one of a dataset's own files (:func:`sunstrip.datasets.guard_outputs`).

    Raises
    ------
    DatasetError
        Naming ``--out`` and what it would replace.
    """
    src = Path(src)
    cache = (src / "cache").resolve()
    for path in outputs:   # a reproduce output's renders: said as such
        if src.is_dir() and cache in Path(path).resolve().parents:
            raise DatasetError(f"--out: {path} is inside the reproduce cache; write it "
                               "elsewhere")
    inputs = [(src, "the model it converts")] if src.is_file() else []
    inputs += [(p, f"a calibration it reads ({p})") for p in cal_paths]
    inputs += [(test, f"the held-out sweep it reads ({test})")] if test else []
    guard_outputs(outputs, datasets=[src] if src.is_dir() else [], inputs=inputs)


def run_error_model(src: Path, cal_paths: list[Path], out: Path, *, fmt: str = "json",
                    options: ModelOptions | None = None, dtsim_s: float = DTSIM_S,
                    test: Path | None = None, grid: GridSpec | None = None,
                    step=lambda _: None) -> tuple[dict, list[str]]:
    """Build the model of ``src``, validate it on held-out strips, and write it to
    ``out`` as JSON or as 42's FSS block (with ``out``'s ``.notes.txt`` beside it;
    ``dtsim_s`` 42's simulation step). Returns the model and the 42 notes.

    Parameters
    ----------
    test : a dataset source's held-out sweep (``--test``)
    grid : a reproduce source's grid (default :class:`GridSpec`'s)
    step : called with a line of progress
    """
    if fmt not in FORMATS:
        raise DatasetError(f"--format: {fmt!r} is not json or 42")
    if not (np.isfinite(dtsim_s) and dtsim_s > 0):
        raise DatasetError(f"--dtsim: {dtsim_s} is not a step in seconds > 0")
    refuse_own_inputs(src, cal_paths, model_outputs(out, fmt), test)
    options = options or ModelOptions()
    reproduce = src.is_dir() and (src / "summary.json").exists() \
        and not (src / "manifest.json").exists()
    for name, value in (("--realizations", options.realizations),
                        ("--sensors", options.sensors), ("--grid", grid)):
        if value is not None and not reproduce:
            raise DatasetError(f"{name}: only for a reproduce output ({src} is not one)")
    if test is not None and (reproduce or src.is_file()):
        raise DatasetError(f"--test: only for a dataset source (a reproduce output "
                           f"renders its own held-out sweeps; {src})")
    if src.is_file():
        if fmt != "42" or cal_paths:
            raise DatasetError(f"{src}: a model file; convert it with --format 42 alone")
        parsed = load_model(src)
    else:
        if reproduce:
            spec = dataclasses.replace(grid or GridSpec(), sensors=options.sensors,
                                       realizations=options.realizations)
            _check_model_size(spec)
            sw = reproduce_sweeps(src, cal_paths, spec, step)
        else:
            def check(ds):
                for path in model_outputs(out, fmt):
                    ds.check_output(path, "--out")
            sw = dataset_sweeps(src, cal_paths, test, check)
        check_nodes(sw, options)  # before the progress line: a refusal is one line
        step("error-model: fitting and scoring the bias variants")
        variant, record = validate(sw, options)
        if not record["passed"] and not options.force:
            raise DatasetError(refusal(record))
        parsed = assemble(sw, options, variant, record)
    model = parsed.to_dict()
    notes = []
    with output_locks(model_outputs(out, fmt), "error-model"):  # into its source: held
        if fmt == "json":
            text = json_text(model) + "\n"
            if len(text) > MAX_JSON_BYTES:  # what is written must read back
                raise DatasetError(f"--out: the model is {len(text) / 2**20:.0f} MiB, more "
                                   f"than sunstrip reads back ({MAX_JSON_BYTES >> 20} MiB); "
                                   "give fewer sensors, temperatures, distances or nodes")
            atomic_write_bytes(out, text.encode("ascii"))
        else:
            text, notes = fss_block(parsed, dtsim_s=dtsim_s)
            atomic_write_bytes(out, text.encode("ascii"))
            atomic_write_bytes(out.with_suffix(".notes.txt"),
                               ("".join(f"- {n}\n" for n in notes)).encode())
    return model, notes
