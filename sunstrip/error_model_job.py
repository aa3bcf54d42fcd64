"""The ``error-model`` job: a dataset's calibrated errors to a sensor error model.

Sources:

* an exposed run directory and its calibration(s) (``--cal``, one per channel): every
  strip is reduced as ``sunstrip reduce --cal`` does (:func:`reduce_strips`);
* a ``sunstrip reproduce`` output directory: its cached renders of the calibration and
  test sweeps (and of the test sweep at perihelion and aphelion, when there) are exposed
  in memory the way reproduce does (the scene's detector, noise seeds 1 for the
  calibration, 2 for the tests, the plan's realizations), the calibration is fitted with
  reproduce's preset estimator (or read from ``--cal``), and each test sweep is reduced
  with it: the sigma and bias get the solar distance as a third axis;
* a model file, to write it in another format (``--format 42``).
"""

from __future__ import annotations

import datetime
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import sunstrip
from centroid.reduction import StageCalibration
from centroid.tracker import TrackerConfig
from detector.model import conversion, electrons_per_irradiance, peak_snr
from detector.noise import expose_frames
from scenes.load import detector_hash
from sunstrip.datasets import Dataset, DatasetError, atomic_write_bytes, atomic_write_json
from sunstrip.datasets import read_json as read_json_file
from sunstrip.datasets.models import ccd_channels
from sunstrip.gnc.build import make_axis
from sunstrip.gnc.fortytwo import DTSIM_S, fss_block
from sunstrip.gnc.model import FORMAT, FRAME_NOTE, load_model, parse_model
from sunstrip.gnc.sensor import check_rotation, dcm_from_euler
from sunstrip.reduce_job import Strips, load_calibration, open_strips, reduce_strips
from sunstrip.reproduce_plan import FULL, QUICK
from validation.experiment import (
    build_reduction,
    calibrate_sweep,
    peaks_above,
    reference_from_frames,
)

FORMATS = ("json", "42")
#: The reproduce labels of the test sweeps, by solar distance.
TEST_LABELS = ("test", "test-perihelion", "test-aphelion")
#: Noise seeds of reproduce's in-memory exposure: the calibration sweep, the tests.
CAL_SEED, TEST_SEED = 1, 2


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
        for name, value, ok in checks:
            if not (ok and np.isfinite(value)):
                raise ValueError(f"{name}: {value} is out of range")
        try:
            check_rotation(dcm_from_euler(self.mounting_euler_deg, self.mounting_seq))
        except ValueError as exc:
            raise ValueError(f"--mounting-seq: {exc}") from exc


@dataclass(frozen=True)
class Sweeps:
    """A source's errors on the model's grid.

    Attributes
    ----------
    angle_x_deg, angle_y_deg, distance_au : the grid (increasing)
    err, flags : axis -> (D, ny, nx, K) calibrated errors (arcsec, NaN: no angle), flags
    scene : the reference sweep's scene, with the detector that exposed it
    conditions : per distance: peak_snr, semidiameter_arcsec
    provenance : the model's provenance less the version and the time
    """

    angle_x_deg: np.ndarray
    angle_y_deg: np.ndarray
    distance_au: np.ndarray
    err: dict[str, np.ndarray]
    flags: dict[str, np.ndarray]
    scene: object
    conditions: dict[str, list[float]]
    provenance: dict


def _calibration_record(cal: StageCalibration, path: Path | None) -> dict:
    return {"channel": cal.meta.get("channel", "x"), "estimator": cal.reduction.spec.name,
            "field": cal.field, "config_hash": cal.meta.get("config_hash"),
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest() if path else None}


def _peak_snr(scene, frames: np.ndarray) -> float:
    det = scene.detector
    e = electrons_per_irradiance(det, scene.ccd, scene.sun.wavelength_nm) * float(
        np.nanmax(frames))
    return float(peak_snr(det, e))


def _on_grid(stage_deg, cross_deg, values: np.ndarray, two_axis: bool):
    """(n, K) per-frame values to (ny, nx, K) on the sorted grid (and its nodes)."""
    ux = np.unique(stage_deg)
    uy = np.unique(cross_deg) if two_axis else np.array([0.0])
    ix = np.searchsorted(ux, stage_deg)
    iy = np.searchsorted(uy, cross_deg) if two_axis else np.zeros(len(ix), np.int64)
    if len(ux) * len(uy) != len(stage_deg) or len(set(zip(iy, ix, strict=True))) != len(ix):
        raise DatasetError("the sweep is not a full grid of distinct angles")
    out = np.empty((len(uy), len(ux), values.shape[1]), values.dtype)
    out[iy, ix] = values
    return out, ux, uy


def _match_calibrations(cal_paths: list[Path], channels: list[str]) -> dict:
    cals = {}
    for path in cal_paths:
        cal = load_calibration(path)
        ch = cal.meta.get("channel", "x")
        if ch in cals:
            raise DatasetError(f"--cal: two calibrations of channel {ch} ({path})")
        cals[ch] = (cal, Path(path))
    missing = [c for c in channels if c not in cals]
    if missing:
        raise DatasetError(f"--cal: no calibration of channel {', '.join(missing)} (give "
                           "one --cal per channel: calibrate DIR --channel x|y)")
    extra = sorted(set(cals) - set(channels))
    if extra:
        raise DatasetError(f"--cal: a calibration of channel {extra[0]}, which the "
                           "dataset does not have")
    return cals


def dataset_sweeps(src: Path, cal_paths: list[Path], out: Path) -> Sweeps:
    """An exposed run directory's errors through its calibrations."""
    with Dataset.open(src, job="error-model") as ds:
        for path in (out, out.with_suffix(".notes.txt")):
            ds.check_output(path, "--out")
        exposure = ds.exposure()
        if exposure is None or exposure.record.realizations < 2:
            raise DatasetError(f"{src}: needs an exposure of 2 or more realizations (the "
                               f"random sigma is their scatter): sunstrip expose {src} "
                               "--realizations 4")
        m, rec = ds.manifest, exposure.record
        channels = ccd_channels(m.resolved_scene)
        cals = _match_calibrations(cal_paths, channels)
        two = len(channels) == 2
        err, flags = {}, {}
        for ch in channels:
            strips = open_strips(ds, ch)
            cal = cals[ch][0]
            exp, _, flag = reduce_strips(strips, cal, cal.reduction.spec, cal.field)
            err[ch], ux, uy = _on_grid(m.stage_angle_deg, m.cross_angle_deg,
                                       exp.calibrated_arcsec, two)
            flags[ch] = _on_grid(m.stage_angle_deg, m.cross_angle_deg, flag, two)[0]
        scene = strips.scene
        snr = _peak_snr(scene, np.stack(list(ds.frames().values())))
    return Sweeps(ux, uy, np.array([scene.sun.au]),
                  {k: v[None] for k, v in err.items()}, {k: v[None] for k, v in flags.items()},
                  scene, {"peak_snr": [snr], "semidiameter_arcsec":
                          [scene.source_semidiameter_arcsec]},
                  {"source": "dataset", "path": str(src), "scene": scene.name,
                   "config_hash": m.config_hash, "detector_hash": rec.detector_hash,
                   "realizations": rec.realizations, "noise_seed": rec.noise_seed,
                   "calibrations": [_calibration_record(*cals[c]) for c in channels]})


def _cache_run(cache: Path, label: str, required: bool) -> Path | None:
    """The one ``<label>-<hash12>`` directory under ``cache`` (None if optional and absent)."""
    pattern = re.compile(rf"^{re.escape(label)}-[0-9a-f]{{12}}$")
    found = sorted(p for p in cache.iterdir() if p.is_dir() and pattern.match(p.name)) \
        if cache.is_dir() else []
    if len(found) > 1:
        raise DatasetError(f"{cache}: {len(found)} renders labelled {label!r} (of several "
                           "configurations); reproduce into a fresh directory")
    if not found and required:
        raise DatasetError(f"{cache}: no {label!r} render (is this a reproduce output?)")
    return found[0] if found else None


def _memory_strips(path: Path, scene, frames: np.ndarray, dn: np.ndarray, fl: np.ndarray,
                   truth_rad: np.ndarray, config_hash: str) -> Strips:
    """An exposure held in memory, as :func:`reduce_strips` reads one."""
    return Strips(path, config_hash, scene, frames, len(frames), dn.shape[1], len(frames),
                  lambda f0, f1: (dn[f0:f1], fl[f0:f1]), truth_rad, "exposed",
                  scene.detector.bias_dn)


def reproduce_sweeps(src: Path, cal_paths: list[Path], realizations: int | None) -> Sweeps:
    """A reproduce output's test sweeps (by solar distance), exposed and reduced in memory."""
    from sunstrip.reproduce_job import PRESET_SPEC

    summary = read_json_file(src / "summary.json")
    plans = {QUICK.name: QUICK, FULL.name: FULL}
    plan = summary.get("plan") if isinstance(summary, dict) else None
    if plan not in plans:
        raise DatasetError(f"{src / 'summary.json'}: plan: {plan!r} is not quick or full")
    k = realizations or plans[plan].sweep_realizations
    cache = src / "cache"
    runs = [(label, _cache_run(cache, label, label == "test")) for label in TEST_LABELS]
    with Dataset.open(_cache_run(cache, "calibration", True), job="error-model") as ds:
        scene, cal_x = ds.manifest.resolved_scene, ds.frames()["irradiance"]
        cal_rad, cal_hash = np.deg2rad(ds.manifest.stage_angle_deg), ds.manifest.config_hash
    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    if cal_paths:
        cal, cal_file = _match_calibrations(cal_paths, ["x"])["x"]
    else:
        cal_dn, cal_fl = expose_frames(cal_x, conv, noise_seed=CAL_SEED, realizations=k)
        bias = scene.detector.bias_dn
        red = build_reduction(PRESET_SPEC, peaks_above(cal_dn[:, 0], bias), scene,
                              bias_dn=bias, reference=reference_from_frames(cal_x))
        cal = calibrate_sweep(red, cal_dn, cal_fl, cal_rad, scene.ccd.n_pixels, meta={
            "channel": "x", "config_hash": cal_hash,
            "semidiameter_arcsec": scene.source_semidiameter_arcsec})
        cal_file = None
    rows = []
    for label, path in runs:
        if path is None:
            continue
        with Dataset.open(path, job="error-model") as ds:
            sc, frames, m = ds.manifest.resolved_scene, ds.frames()["irradiance"], ds.manifest
        conv = conversion(sc.operating_detector, sc.ccd, sc.sun.wavelength_nm)
        dn, fl = expose_frames(frames, conv, noise_seed=TEST_SEED, realizations=k)
        strips = _memory_strips(path, sc, frames, dn, fl, np.deg2rad(m.stage_angle_deg),
                                m.config_hash)
        exp, _, flag = reduce_strips(strips, cal, cal.reduction.spec, cal.field)
        err, ux, uy = _on_grid(m.stage_angle_deg, m.cross_angle_deg, exp.calibrated_arcsec,
                               False)
        rows.append((sc.sun.au, label, sc, err, _on_grid(
            m.stage_angle_deg, m.cross_angle_deg, flag, False)[0], _peak_snr(sc, frames),
            m.config_hash))
    rows.sort(key=lambda r: r[0])
    if any(not np.array_equal(r[3].shape, rows[0][3].shape) for r in rows):
        raise DatasetError(f"{cache}: the test sweeps have different angles")
    ref = next(r for r in rows if r[1] == "test")
    return Sweeps(ux, uy, np.array([r[0] for r in rows]),
                  {"x": np.stack([r[3] for r in rows])}, {"x": np.stack([r[4] for r in rows])},
                  ref[2], {"peak_snr": [r[5] for r in rows],
                           "semidiameter_arcsec": [r[2].source_semidiameter_arcsec for r in rows]},
                  {"source": "reproduce", "path": str(src), "scene": ref[2].name,
                   "config_hash": ref[6], "detector_hash": detector_hash(ref[2]),
                   "realizations": k, "noise_seed": TEST_SEED,
                   "calibrations": [_calibration_record(cal, cal_file)]})


def assemble(sw: Sweeps, options: ModelOptions) -> dict:
    """The model's JSON dict from a source's sweeps (validated)."""
    reference = int(np.argmin(np.abs(sw.distance_au - sw.scene.sun.au)))
    axes = {}
    for name in sw.err:
        try:
            axes[name] = make_axis(sw.err[name], sw.flags[name], sw.angle_x_deg,
                                   sw.angle_y_deg, axis=name, reference=reference,
                                   sigma_bin_deg=options.sigma_bin_deg,
                                   quantisation_arcsec=options.quantisation_arcsec)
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
    model = {
        "format": FORMAT, "frame": FRAME_NOTE, "axes_measured": sorted(axes),
        "mounting": {"dcm_sensor_from_body": dcm.tolist(),
                     "euler_deg": [float(v) for v in options.mounting_euler_deg],
                     "euler_seq": options.mounting_seq},
        "cross_field_deg": cross,
        "grid": {"angle_x_deg": sw.angle_x_deg.tolist(), "angle_y_deg": sw.angle_y_deg.tolist(),
                 "distance_au": sw.distance_au.tolist()},
        "reference_distance_au": float(sw.distance_au[reference]), "axes": axes,
        "timing": {"exposure_time_ms": det.exposure_time_ms, "frame_period_ms": period,
                   "update_rate_hz": 1000.0 / period, "latency_frames": options.latency_frames,
                   "latency_s": options.latency_frames * period / 1000.0, "filter_alpha": a,
                   "filter_lag_frames": (1 - a) / a},
        "conditions": sw.conditions,
        "provenance": sw.provenance | {
            "sunstrip_version": sunstrip.__version__,
            "created_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")},
        "notes": _notes(sw, options, cross)}
    return parse_model(model, "model").to_dict()


def _notes(sw: Sweeps, options: ModelOptions, cross) -> list[str]:
    notes = [f"the random sigma is the scatter of {sw.provenance['realizations']} "
             "realizations per node, pooled over bins of the axis's angle",
             "the bias is the mean calibrated error of the valid realizations at a node: "
             "it holds the calibration's residual and that mean's own noise (sigma / "
             "sqrt(K))"]
    if cross is not None:
        notes.append(f"one axis: the cross angle was not varied (0 deg); the x table is "
                     f"assumed to hold for |angle_y| <= {cross[1]:.4f} deg, its cross "
                     "coupling not included (a two-axis dataset measures it)")
    if options.frame_period_ms is None:
        notes.append("the frame period is the exposure time (readout not modelled)")
    if len(sw.distance_au) == 1:
        notes.append(f"one solar distance ({sw.distance_au[0]:.5g} AU) and one SNR "
                     f"({sw.conditions['peak_snr'][0]:.4g} at the peak pixel)")
    return notes


def model_outputs(out: Path, fmt: str) -> list[Path]:
    """Every file ``error-model`` writes: the model or 42's block, and the block's notes."""
    out = Path(out)
    return [out] + ([out.with_suffix(".notes.txt")] if fmt == "42" else [])


def refuse_own_inputs(src: Path, cal_paths: list[Path], outputs: list[Path]) -> None:
    """Refuse, before any work, an output that is one of the inputs (the model converted,
    a calibration); a dataset's own files are :meth:`Dataset.check_output`'s.

    Raises
    ------
    DatasetError
        Naming ``--out`` and the input it would replace.
    """
    src = Path(src).resolve()
    inputs = [src] + [Path(p).resolve() for p in cal_paths]
    for path in outputs:
        target = Path(path).resolve()
        if target in inputs:
            what = "the model it converts" if target == src else "a calibration it reads"
            raise DatasetError(f"--out: {path} would replace {what}; write it elsewhere")


def run_error_model(src: Path, cal_paths: list[Path], out: Path, *, fmt: str = "json",
                    options: ModelOptions | None = None,
                    dtsim_s: float = DTSIM_S) -> tuple[dict, list[str]]:
    """Build the model of ``src`` and write it to ``out`` as JSON or as 42's FSS block
    (with ``out``'s ``.notes.txt`` beside it; ``dtsim_s`` 42's simulation step). Returns
    the model and the 42 notes."""
    if fmt not in FORMATS:
        raise DatasetError(f"--format: {fmt!r} is not json or 42")
    if not (np.isfinite(dtsim_s) and dtsim_s > 0):
        raise DatasetError(f"--dtsim: {dtsim_s} is not a step in seconds > 0")
    refuse_own_inputs(src, cal_paths, model_outputs(out, fmt))
    options = options or ModelOptions()
    reproduce = src.is_dir() and (src / "summary.json").exists() \
        and not (src / "manifest.json").exists()
    if options.realizations is not None and not reproduce:
        raise DatasetError(f"--realizations: only for a reproduce output ({src} is not one: "
                           "a dataset's realizations are its exposure's)")
    if src.is_file():
        if fmt != "42" or cal_paths:
            raise DatasetError(f"{src}: a model file; convert it with --format 42 alone")
        model = load_model(src).to_dict()
    elif reproduce:
        cache = (src / "cache").resolve()
        if cache in Path(out).resolve().parents:
            raise DatasetError(f"--out: {out} is inside the reproduce cache; write it elsewhere")
        model = assemble(reproduce_sweeps(src, cal_paths, options.realizations), options)
    else:
        model = assemble(dataset_sweeps(src, cal_paths, out), options)
    notes = []
    if fmt == "json":
        atomic_write_json(out, model)
    else:
        text, notes = fss_block(parse_model(model), dtsim_s=dtsim_s)
        atomic_write_bytes(out, text.encode("ascii"))
        atomic_write_bytes(out.with_suffix(".notes.txt"),
                           ("".join(f"- {n}\n" for n in notes)).encode())
    return model, notes

