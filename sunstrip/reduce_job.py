"""The ``calibrate`` and ``reduce`` jobs: strips of a run directory to positions to angles.

The strips are the exposed DN frames (``exposed.zarr``, all realizations, with their
pixel flags) when the directory has them, else the noise-free irradiance frames; both are
read through :class:`sunstrip.datasets.Dataset`, the exposure in pieces of whole chunks.
The reduction is :mod:`centroid.reduction`'s through :mod:`validation.experiment`, the
same functions ``sunstrip reproduce`` runs: a fixed threshold from the calibration sweep,
knots in stage angle, a table per regime. Estimators that need a noise-free reference
(truncation_aware, template, phase) build it from the calibration run's ``frames.exr``;
the calibration keeps it, so ``reduce`` uses the same one (stretched to the dataset's
solar disc). A strip holding a non-finite irradiance value gets the flag
:data:`centroid.estimators.NON_FINITE` and no position.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.angles import position_to_angle
from centroid.estimators import NO_SUN, NON_FINITE, TRUNCATED, Estimate
from centroid.reduction import Reduction, RegimeSums, StageCalibration, fit_stage_calibration
from centroid.registry import NEEDS_REFERENCE, EstimatorSpec
from detector.model import PixelFlag
from scenes.load import replace
from scenes.schema import Scene
from scenes.units import ARCMIN, ARCSEC
from sunstrip import __version__
from sunstrip.datasets import (
    AngleTable,
    Dataset,
    DatasetError,
    atomic_write_json,
    frame_pieces,
    guard_outputs,
    read_json,
)
from sunstrip.datasets.calibration import design_difference, design_of, parse_calibration
from sunstrip.datasets.conventions import global_attributes, history_line, run_name
from sunstrip.datasets.files import one_line
from validation.experiment import (
    Experiment,
    build_reduction,
    peaks_above,
    reference_from_frames,
)

COLUMNS = ("frame", "realization", "stage_angle_deg", "truth_arcsec", "measured_arcsec",
           "error_arcsec", "position_px", "flag")
#: What a calibration's strips were, by its ``meta.source``.
SOURCES = {"exposed": "exposed DN", "irradiance": "noise-free irradiance"}
FORCE_HINT = "; pass --force to use it anyway"
#: What ``reduce`` without ``--cal`` says of its angles (on stdout, in the Parquet metadata).
UNCALIBRATED = ("the angles are uncalibrated: the lens model's (x = f tan angle), with its "
                "errors; calibrate a sweep and reduce with --cal for calibrated ones")


def channel_suffix(channel: str, scene: Scene) -> str:
    """"" for the x channel, "_y" for the y channel of a two-axis dataset (else an error)."""
    if channel == "x":
        return ""
    if channel != "y":
        raise DatasetError(f"channel: {channel!r} is not x or y")
    if scene.ccd.channels != "xy":
        raise DatasetError("channel: y needs a two-axis dataset (ccd.channels = \"xy\")")
    return "_y"


@dataclass(frozen=True)
class Strips:
    """What an open run directory holds for one channel, read piece by piece.

    Attributes
    ----------
    run : the directory
    manifest_hash : its render's config hash
    scene : the scene (with the exposure's detector)
    frames : noise-free irradiance (n_frames, n_pixels)
    n_frames, realizations, chunk_frames : the strips' shape and the store's chunking
    read : read(f0, f1) -> (strips (f1 - f0, K, n_pixels), pixel flags or None)
    truth_rad : (n_frames,) the channel's truth angle
    source : "exposed" or "irradiance"
    bias_dn : what the reduction subtracts first (the detector's bias; 0 for irradiance)
    """

    run: Path
    manifest_hash: str
    scene: Scene
    frames: np.ndarray
    n_frames: int
    realizations: int
    chunk_frames: int
    read: Callable[[int, int], tuple[np.ndarray, np.ndarray | None]]
    truth_rad: np.ndarray
    source: str
    bias_dn: float

    def pieces(self):
        """(f0, f1) frame ranges of bounded size, on chunk boundaries."""
        return frame_pieces(self.n_frames, self.realizations, self.chunk_frames)

    def estimates(self, reduction: Reduction):
        """(f0, Estimate) per piece; strips with a non-finite pixel flagged NON_FINITE."""
        for f0, f1 in self.pieces():
            strips, flags = self.read(f0, f1)
            bad = None
            if flags is not None and (flags & PixelFlag.NON_FINITE).any():
                bad = ((flags & PixelFlag.NON_FINITE) != 0).any(axis=-1)
                flags = flags & np.uint8(~PixelFlag.NON_FINITE & 0xFF)
            est = reduction.positions(np.asarray(strips, np.float32), flags)
            if bad is not None:
                est = Estimate(np.where(bad, np.nan, est.position_px),
                               est.flag | np.where(bad, NON_FINITE, 0).astype(np.uint8))
            yield f0, est


def open_strips(ds: Dataset, channel: str = "x") -> Strips:
    """The strips of an open run directory for ``channel`` ("y": a two-axis dataset's cross
    channel). They stay readable while ``ds`` is open."""
    m = ds.manifest
    suffix = channel_suffix(channel, m.resolved_scene)
    frames = ds.frames()["irradiance" + suffix]
    exposure = ds.exposure()
    key = "cross_angle_deg" if suffix else "stage_angle_deg"
    truth = np.deg2rad(np.asarray(getattr(m, key), dtype=np.float64))
    if exposure is not None:
        r = exposure.record
        scene = replace(m.resolved_scene, {f"detector.{k}": v for k, v in r.detector.items()},
                        source=f"{ds.path}: exposure record")

        def read(f0, f1):
            return (exposure.read("dn" + suffix, f0, f1),
                    exposure.read("flags" + suffix, f0, f1))

        return Strips(ds.path, m.config_hash, scene, frames, m.n_frames, r.realizations,
                      r.chunk_frames, read, truth, "exposed", scene.detector.bias_dn)

    def read_frames(f0, f1):
        strips = frames[f0:f1, None, :]
        bad = ~np.isfinite(strips)
        if not bad.any():
            return strips, None
        return (np.where(bad, np.float32(0), strips),
                bad.astype(np.uint8) * np.uint8(PixelFlag.NON_FINITE))

    return Strips(ds.path, m.config_hash, m.resolved_scene, frames, m.n_frames, 1, 1,
                  read_frames, truth, "irradiance", 0.0)


def _reduction(strips: Strips, spec: EstimatorSpec) -> Reduction:
    """The reduction ``strips`` define for ``spec``: threshold from their median peak."""
    reference = None
    if spec.name in NEEDS_REFERENCE:
        finite = np.isfinite(strips.frames).all(axis=1)
        try:
            reference = reference_from_frames(strips.frames[finite])
        except ValueError as exc:
            raise DatasetError(f"{strips.run}/frames.exr: {exc}") from exc
    peaks = [peaks_above(s, strips.bias_dn).ravel()
             for s, _ in (strips.read(f0, f1) for f0, f1 in strips.pieces())]
    peaks = np.concatenate(peaks)
    try:
        return build_reduction(spec, peaks[np.isfinite(peaks)], strips.scene,
                               bias_dn=strips.bias_dn, reference=reference,
                               weighted=strips.source == "exposed")
    except ValueError as exc:
        raise DatasetError(f"{strips.run}: {exc}") from exc


def run_calibrate(out: Path, spec: EstimatorSpec, *, kind: str = "piecewise_linear",
                  segment_arcmin: float = 5.0, channel: str = "x",
                  field: str = "whole") -> dict:
    """Fit a calibration to the run's sweep: every realization of every angle, a table per
    regime (``field = "untruncated"``: whole images only). Returns its JSON dict."""
    with Dataset.open(out, job="calibrate") as ds:
        strips = open_strips(ds, channel)
        reduction = _reduction(strips, spec)
        sums = RegimeSums(strips.n_frames)
        for f0, est in strips.estimates(reduction):
            sums.add(f0, est, strips.scene.ccd.n_pixels)
    try:
        cal = fit_stage_calibration(
            sums, strips.truth_rad, reduction, strips.scene.ccd.n_pixels,
            segment_rad=segment_arcmin * ARCMIN, kind=kind, field=field,
            meta={"source": strips.source, "run": run_name(out), "channel": channel,
                  "config_hash": strips.manifest_hash,
                  "semidiameter_arcsec": strips.scene.source_semidiameter_arcsec,
                  "pitch_um": strips.scene.ccd.pitch_um,
                  "focal_length_mm": strips.scene.lens.focal_length_mm})
    except ValueError as exc:
        raise DatasetError(f"calibrate {out}: {exc}") from exc
    return cal.to_dict()


def calibrate_to(out: Path, cal_path: Path, spec: EstimatorSpec, *, test: Path | None = None,
                 force: bool = False, **options) -> tuple[dict, dict | None]:
    """:func:`run_calibrate`, written to ``cal_path`` while the run directory (and the
    ``test`` sweep) is held: no render replaces their frames between the fit, the file
    and the score. Everything that can refuse the job does so before the file is
    written: the output path (:func:`guard_outputs`), the test sweep (missing, another
    design or other strips than the run's, unless ``force``).

    Returns
    -------
    cal, stats : the table's dict; its score on ``test`` (:func:`run_reduce`'s
        statistics), None without one
    """
    guard_outputs([cal_path], datasets=[out])
    channel = options.get("channel", "x")
    with contextlib.ExitStack() as held:
        ds = held.enter_context(Dataset.open(out, job="calibrate"))
        test_strips = None
        if test is not None:
            test_strips = open_strips(held.enter_context(Dataset.open(test, job="calibrate")),
                                      channel)
            source = "exposed" if ds.exposure() is not None else "irradiance"
            check_belongs(f"--test: {test}", design_of(ds.manifest.resolved_scene)
                          | {"source": source}, **applied_to(test_strips), force=force,
                          whose=f"{out}'s")
        cal = run_calibrate(out, spec, **options)
        atomic_write_json(cal_path, cal)
        if test_strips is None:
            return cal, None
        fitted = StageCalibration.from_dict(cal)
        exp, _, flag = reduce_strips(test_strips, fitted, fitted.reduction.spec,
                                     options.get("field", "whole"))
        return cal, _stats(test_strips, exp, flag, options.get("field", "whole"))


def load_calibration(path: Path) -> StageCalibration:
    """A calibration JSON file, validated whole by its schema
    (:func:`sunstrip.datasets.calibration.parse_calibration`).

    Raises
    ------
    DatasetError
        One line naming the file and the field.
    """
    data = read_json(Path(path))
    parse_calibration(data, path)   # the types, finite numbers, counts that agree
    try:                            # the values' meaning: estimator names, ranges
        return StageCalibration.from_dict(data)
    except (ValueError, TypeError, KeyError, IndexError, ArithmeticError) as exc:
        reason = f"missing key {exc}" if isinstance(exc, KeyError) else one_line(exc)
        raise DatasetError(f"{path}: {reason}") from exc


def applied_to(strips: Strips) -> dict:
    """:func:`check_belongs`'s description of the strips a calibration is applied to."""
    return {"scene": strips.scene, "run": strips.run, "source": strips.source}


def recorded_design(cal: StageCalibration) -> dict:
    """What a calibration says it was made for: its design (None where an older file
    does not record it) and its strips' ``source``."""
    return {"n_pixels": cal.n_pixels} | {key: cal.meta.get(key) for key in (
        "pitch_um", "focal_length_mm", "source")}


def check_belongs(label: str, recorded: Mapping, *, scene: Scene, run: Path | str,
                  source: str, force: bool = False, hint: str = FORCE_HINT,
                  whose: str = "the calibration's") -> None:
    """Refuse a calibration that does not fit the strips it is applied to: one of another
    design (pixel count, pitch or focal length; :func:`design_difference`), one that does
    not record its design, or one fitted to other strips (DN against irradiance: its
    threshold and bias are in their units). Another sweep of the same design (another
    config hash) fits; ``force`` accepts anything.

    Parameters
    ----------
    label : names the input, e.g. ``--cal: c.json``
    recorded : the calibration's design and source (:func:`recorded_design`)
    scene, run, source : the strips' (:class:`Strips`' attributes of those names)
    hint : added to the refusal (how to override it)
    whose : names the recorded values' owner

    Raises
    ------
    DatasetError
        One line naming the field and both values.
    """
    if force:
        return
    diff = design_difference(recorded, design_of(scene))
    if diff is not None:
        key, mine, theirs = diff
        if mine is None:
            raise DatasetError(f"{label}: {whose} record has no {key} (made by an older "
                               f"sunstrip): run calibrate again{hint}")
        raise DatasetError(f"{label}: {whose} {key} is {mine:g}, {run}'s {theirs:g}: "
                           f"another design{hint}")
    fitted = recorded.get("source")
    if fitted is not None and fitted != source:
        raise DatasetError(f"{label}: {whose} strips are {SOURCES.get(fitted, fitted)}, "
                           f"{run}'s {SOURCES[source]} (a threshold and a bias in other "
                           f"units){hint}")


def reduction_for(cal: StageCalibration, scene: Scene) -> Reduction:
    """``cal``'s reduction with its template stretched to ``scene``'s solar disc (the disc
    the calibration recorded; null or absent: not recorded, taken as the scene's)."""
    own = scene.source_semidiameter_arcsec
    return cal.reduction.for_disc(own / (cal.meta.get("semidiameter_arcsec") or own))


def reduce_strips(strips: Strips, cal: StageCalibration | None, spec: EstimatorSpec,
                  field: str = "whole") -> tuple[Experiment, np.ndarray, np.ndarray]:
    """Every strip's error (arcsec) as an :class:`Experiment`, and positions and flags.

    With ``cal`` its reduction is used (the template stretched to this run's solar disc)
    and its tables give the angles; without, ``spec`` with a threshold from these strips,
    and the lens model. ``field = "untruncated"`` leaves truncated images out.
    """
    if cal is not None:
        reduction = reduction_for(cal, strips.scene)
    else:
        reduction = _reduction(strips, spec)
    n, k = strips.n_frames, strips.realizations
    pos, flag = np.empty((n, k)), np.empty((n, k), np.uint8)
    angle = np.empty((n, k))
    s = strips.scene
    for f0, est in strips.estimates(reduction):
        f1 = f0 + len(est.position_px)
        pos[f0:f1], flag[f0:f1] = est.position_px, est.flag
        angle[f0:f1] = cal(est) if cal is not None else position_to_angle(
            est.position_px, pitch_um=s.ccd.pitch_um, focal_length_mm=s.lens.focal_length_mm,
            n_pixels=s.ccd.n_pixels)
    truncated = (flag & TRUNCATED) > 0
    bad = (flag & ~np.uint8(TRUNCATED)) > 0
    if field == "untruncated":
        bad |= truncated
    err = np.where(bad, np.nan, (angle - strips.truth_rad[:, None]) / ARCSEC)
    lens = position_to_angle(pos, pitch_um=s.ccd.pitch_um,
                             focal_length_mm=s.lens.focal_length_mm, n_pixels=s.ccd.n_pixels)
    exp = Experiment(np.rad2deg(strips.truth_rad),
                     (lens - strips.truth_rad[:, None]) / ARCSEC, err, truncated,
                     float(cal.meta["segment_arcmin"]) if cal else float("nan"),
                     int(cal.meta["regimes"]["whole"]["angles"]) if cal else 0,
                     reduction.spec.name)
    return exp, pos, flag


def run_reduce(out: Path, spec: EstimatorSpec, cal: StageCalibration | None, csv_path: Path,
               channel: str = "x", field: str = "whole", *, cal_path: Path | None = None,
               force: bool = False) -> dict:
    """Angles of every strip to ``csv_path`` and the Parquet file beside it
    (``.parquet``); returns summary statistics (arcsec).

    ``cal`` (read from ``cal_path``) must fit the run (:func:`check_belongs`) unless
    ``force``; the outputs may not replace a dataset's file or the calibration
    (:func:`guard_outputs`).
    """
    table = Path(csv_path)
    if table.suffix == ".parquet":
        raise DatasetError(f"--out: {csv_path} should be the CSV's name; the Parquet file is "
                           "written beside it")
    guard_outputs([table, table.with_suffix(".parquet")], datasets=[out],
                  inputs=[(cal_path, f"the calibration it reads ({cal_path})")]
                  if cal_path is not None else [])
    with Dataset.open(out, job="reduce") as ds:  # held: no render replaces the frames meanwhile
        strips = open_strips(ds, channel)
        if cal is not None:
            check_belongs(f"--cal: {cal_path or 'the calibration'}", recorded_design(cal),
                          **applied_to(strips), force=force)
        exp, pos, flag = reduce_strips(strips, cal, spec, field)
        _write_angles(table, strips, exp, pos, flag, channel, cal)
    return _stats(strips, exp, flag, field)


def score_calibration(test: Path, cal: StageCalibration, field: str = "whole",
                      channel: str = "x", *, force: bool = False) -> dict:
    """A calibration's errors on an independent sweep ``test`` (out of sample), as
    :func:`run_reduce`'s statistics, nothing written; ``test`` must fit ``cal``
    (:func:`check_belongs`) unless ``force``."""
    with Dataset.open(test, job="reduce") as ds:
        strips = open_strips(ds, channel)
        check_belongs(f"--test: {test}", recorded_design(cal), **applied_to(strips), force=force)
        exp, _, flag = reduce_strips(strips, cal, cal.reduction.spec, field)
    return _stats(strips, exp, flag, field)


def _write_angles(table: Path, strips: Strips, exp: Experiment, pos, flag, channel: str,
                  cal: StageCalibration | None) -> None:
    n, k = pos.shape
    err = exp.calibrated_arcsec
    truth_arcsec = strips.truth_rad / ARCSEC
    angle = err + truth_arcsec[:, None]
    deg = np.rad2deg(strips.truth_rad)
    # the y channel measures the cross angle: its column says so
    names = COLUMNS if channel == "x" else tuple(
        "cross_angle_deg" if c == "stage_angle_deg" else c for c in COLUMNS)
    cf = global_attributes("sunstrip reduced angles", sunstrip_version=__version__,
                           config_hash=strips.manifest_hash,
                           history=history_line(f"sunstrip {__version__} reduce "
                                                f"{run_name(strips.run)}",
                                                time.strftime("%Y-%m-%dT%H:%M:%SZ",
                                                              time.gmtime())))
    # ``source`` keeps its meaning here (the strips reduced: exposed or irradiance), which
    # calibrations and readers match; sunstrip's version is in ``history``
    meta = cf | {"run": run_name(strips.run), "config_hash": strips.manifest_hash,
            "source": strips.source, "channel": channel, "estimator": exp.estimator,
            "calibration": "lens model" if cal is None else "calibration table",
            "calibrated": "yes" if cal is not None else "no",
            **({} if cal is not None else {"note": UNCALIBRATED})}
    with AngleTable(table, names, meta) as writer:
        for f0, f1 in frame_pieces(n, k):
            frame = np.repeat(np.arange(f0, f1), k)
            writer.write(dict(zip(names, (
                frame, np.tile(np.arange(k), f1 - f0), deg[frame], truth_arcsec[frame],
                angle[f0:f1].ravel(), err[f0:f1].ravel(), pos[f0:f1].ravel(),
                flag[f0:f1].ravel()), strict=True)))


def _stats(strips: Strips, exp: Experiment, flag: np.ndarray, field: str) -> dict:
    err = exp.calibrated_arcsec
    ok = np.isfinite(err)
    e = err[ok]
    stats = {"source": strips.source, "estimator": exp.estimator, "field": field,
             "strips": int(err.size), "valid": int(ok.sum()),
             "no_sun": int(((flag & NO_SUN) > 0).sum()),
             "truncated": int(exp.truncated.sum()),
             "non_finite": int(((flag & NON_FINITE) > 0).sum())}
    keys = ("mean_error_arcsec", "rms_error_arcsec", "max_abs_error_arcsec",
            "max_abs_error_untruncated_arcsec", "three_sigma_random_arcsec",
            "three_sigma_total_arcsec")
    if not e.size:
        return stats | dict.fromkeys(keys, float("nan"))
    whole = (ok & ~exp.truncated).any()
    return stats | dict(zip(keys, (
        float(e.mean()), float(np.sqrt(np.mean(e**2))), exp.max_error(),
        exp.max_error(whole_field=False) if whole else float("nan"),
        3 * exp.random_sigma(whole_field=True), exp.three_sigma()), strict=True))
