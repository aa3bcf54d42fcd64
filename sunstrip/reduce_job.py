"""The ``calibrate`` and ``reduce`` jobs: strips of a run directory to positions to angles.

The strips are the exposed DN frames (``exposed.exr``, all realizations, with their
saturation flags) when the directory has them, else the noise-free irradiance frames.
The reduction is :mod:`centroid.reduction`'s through :mod:`validation.experiment`, the
same functions ``sunstrip reproduce`` runs: a fixed threshold from the calibration sweep,
knots in stage angle, a table per regime. Estimators that need a noise-free reference
(truncation_aware, template, phase) build it from the calibration run's ``frames.exr``;
the calibration keeps it, so ``reduce`` uses the same one (stretched to the dataset's
solar disc).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.angles import position_to_angle
from centroid.estimators import NO_SUN, TRUNCATED
from centroid.reduction import Reduction, RegimeSums, StageCalibration, fit_stage_calibration
from centroid.registry import NEEDS_REFERENCE, EstimatorSpec
from scenes.schema import Scene
from scenes.units import ARCMIN, ARCSEC
from sunstrip.dataset import DatasetError, atomic_text_writer
from sunstrip.expose_job import EXPOSED, _scene, channel_suffix, frame_pieces, open_exposed
from sunstrip.exr_read import read_channel
from sunstrip.render_job import FRAMES, load_dataset
from validation.experiment import (
    Experiment,
    build_reduction,
    peaks_above,
    reference_from_frames,
)


@dataclass(frozen=True)
class Strips:
    """What a run directory holds for one channel, read lazily.

    Attributes
    ----------
    manifest, scene : the run's manifest and scene (with the exposure's detector)
    frames : noise-free irradiance (n_frames, n_pixels)
    dn : (n_frames, K, n_pixels) DN, or the frames as (n_frames, 1, n_pixels)
    flags : flags(f0, f1) -> pixel flags of frames f0 .. f1 - 1, or None
    truth_rad : (n_frames,) the channel's truth angle
    source : "exposed" or "irradiance"
    bias_dn : what the reduction subtracts first (the detector's bias; 0 for irradiance)
    """

    manifest: dict
    scene: Scene
    frames: np.ndarray
    dn: np.ndarray
    flags: object
    truth_rad: np.ndarray
    source: str
    bias_dn: float

    def pieces(self):
        """(f0, f1) frame ranges of bounded size."""
        return frame_pieces(self.dn.shape[0], self.dn.shape[1])

    def estimates(self, reduction: Reduction):
        """(f0, Estimate) per piece of the strips."""
        for f0, f1 in self.pieces():
            strips = np.asarray(self.dn[f0:f1], np.float32)
            yield f0, reduction.positions(strips, None if self.flags is None
                                          else self.flags(f0, f1))


def open_strips(out: Path, channel: str = "x") -> Strips:
    """The strips of ``out`` for ``channel`` ("y": a two-axis dataset's cross channel)."""
    manifest, frames = load_dataset(out)
    suffix = channel_suffix(channel, manifest)
    if suffix:
        frames, _ = read_channel(out / FRAMES, "irradiance" + suffix)
    exposed = (out / EXPOSED).exists() and "exposure" in manifest
    detector = manifest["exposure"]["detector"] if exposed else None
    scene = _scene(manifest, detector, source=f"{out}: exposure")
    if exposed:
        _, dn, flags = open_exposed(out, channel)
    else:
        dn, flags = np.asarray(frames)[:, None, :], None
    key = "cross_angle_deg" if suffix else "stage_angle_deg"
    truth = np.deg2rad(np.asarray(manifest[key], dtype=np.float64))
    return Strips(manifest, scene, np.asarray(frames), dn, flags, truth,
                  "exposed" if exposed else "irradiance",
                  scene.detector.bias_dn if exposed else 0.0)


def _reduction(strips: Strips, spec: EstimatorSpec) -> Reduction:
    """The reduction ``strips`` define for ``spec``: threshold from their median peak."""
    reference = None
    if spec.name in NEEDS_REFERENCE:
        try:
            reference = reference_from_frames(strips.frames)
        except ValueError as exc:
            raise DatasetError(f"{FRAMES}: {exc}") from exc
    peaks = np.concatenate([peaks_above(strips.dn[f0:f1], strips.bias_dn).ravel()
                            for f0, f1 in strips.pieces()])
    try:
        return build_reduction(spec, peaks, strips.scene, bias_dn=strips.bias_dn,
                               reference=reference, weighted=strips.source == "exposed")
    except ValueError as exc:
        raise DatasetError(f"calibrate: {exc}") from exc


def run_calibrate(out: Path, spec: EstimatorSpec, *, kind: str = "piecewise_linear",
                  segment_arcmin: float = 5.0, channel: str = "x",
                  field: str = "whole") -> dict:
    """Fit a calibration to the run's sweep: every realization of every angle, a table per
    regime (``field = "untruncated"``: whole images only). Returns its JSON dict."""
    strips = open_strips(out, channel)
    reduction = _reduction(strips, spec)
    sums = RegimeSums(len(strips.truth_rad))
    for f0, est in strips.estimates(reduction):
        sums.add(f0, est, strips.scene.ccd.n_pixels)
    try:
        cal = fit_stage_calibration(
            sums, strips.truth_rad, reduction, strips.scene.ccd.n_pixels,
            segment_rad=segment_arcmin * ARCMIN, kind=kind, field=field,
            meta={"source": strips.source, "run": str(out), "channel": channel,
                  "config_hash": strips.manifest["config_hash"],
                  "semidiameter_arcsec": strips.scene.sun.semidiameter_arcsec})
    except ValueError as exc:
        raise DatasetError(f"calibrate {out}: {exc}") from exc
    return cal.to_dict()


def load_calibration(path: Path) -> StageCalibration:
    """A calibration JSON file, or DatasetError with one line."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a calibration JSON file ({exc})") from exc
    try:
        return StageCalibration.from_dict(data)
    except (ValueError, AttributeError, TypeError) as exc:
        raise DatasetError(f"{path}: {exc}") from exc


def _fixed6(values: np.ndarray) -> list[str]:
    """"%.6f" of each value, "" for NaN."""
    return ["" if v != v else f"{v:.6f}" for v in values.tolist()]


def _csv_lines(f0: int, f1: int, k: int, deg, truth_arcsec, measured_arcsec, err_arcsec, pos,
               flag) -> list[str]:
    """The CSV lines of frames f0 .. f1 - 1 (all realizations), column by column."""
    frame = np.repeat(np.arange(f0, f1), k)
    cols = [list(map(str, frame.tolist())),
            list(map(str, np.tile(np.arange(k), f1 - f0).tolist())),
            [repr(v) for v in deg[frame].tolist()],
            [f"{v:.6f}" for v in truth_arcsec[frame].tolist()],
            _fixed6(measured_arcsec[f0:f1].ravel()), _fixed6(err_arcsec[f0:f1].ravel()),
            _fixed6(pos[f0:f1].ravel()), list(map(str, flag[f0:f1].ravel().tolist()))]
    return [",".join(row) + "\n" for row in zip(*cols, strict=True)]


COLUMNS = ("frame", "realization", "stage_angle_deg", "truth_arcsec", "measured_arcsec",
           "error_arcsec", "position_px", "flag")


def reduce_strips(strips: Strips, cal: StageCalibration | None, spec: EstimatorSpec,
                  field: str = "whole") -> tuple[Experiment, np.ndarray, np.ndarray]:
    """Every strip's error (arcsec) as an :class:`Experiment`, and positions and flags.

    With ``cal`` its reduction is used (the template stretched to this run's solar disc)
    and its tables give the angles; without, ``spec`` with a threshold from these strips,
    and the lens model. ``field = "untruncated"`` leaves truncated images out.
    """
    if cal is not None:
        scale = strips.scene.sun.semidiameter_arcsec \
            / cal.meta.get("semidiameter_arcsec", strips.scene.sun.semidiameter_arcsec)
        reduction = cal.reduction.for_disc(scale)
    else:
        reduction = _reduction(strips, spec)
    n, k = strips.dn.shape[:2]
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
               channel: str = "x", field: str = "whole") -> dict:
    """Angles of every strip to ``csv_path``; returns summary statistics (arcsec)."""
    strips = open_strips(out, channel)
    exp, pos, flag = reduce_strips(strips, cal, spec, field)
    n, k = pos.shape
    err = exp.calibrated_arcsec
    angle = err + (strips.truth_rad / ARCSEC)[:, None]
    deg = np.rad2deg(strips.truth_rad)
    with atomic_text_writer(csv_path) as f:
        # the y channel measures the cross angle: its column says so
        f.write(",".join(COLUMNS if channel == "x" else
                         ("cross_angle_deg" if c == "stage_angle_deg" else c for c in COLUMNS))
                + "\n")
        for f0, f1 in strips.pieces():
            f.writelines(_csv_lines(f0, f1, k, deg, strips.truth_rad / ARCSEC, angle, err, pos,
                                    flag))
    ok = np.isfinite(err)
    e = err[ok]
    stats = {"source": strips.source, "estimator": exp.estimator, "field": field,
             "strips": int(n * k), "valid": int(ok.sum()),
             "no_sun": int(((flag & NO_SUN) > 0).sum()),
             "truncated": int(exp.truncated.sum())}
    if not e.size:
        return stats | dict.fromkeys(("mean_error_arcsec", "rms_error_arcsec",
                                      "max_abs_error_arcsec", "max_abs_error_untruncated_arcsec",
                                      "three_sigma_random_arcsec", "three_sigma_total_arcsec"),
                                     float("nan"))
    return stats | {"mean_error_arcsec": float(e.mean()),
                    "rms_error_arcsec": float(np.sqrt(np.mean(e**2))),
                    "max_abs_error_arcsec": exp.max_error(),
                    "max_abs_error_untruncated_arcsec": exp.max_error(whole_field=False)
                    if (ok & ~exp.truncated).any() else float("nan"),
                    "three_sigma_random_arcsec": 3 * exp.random_sigma(whole_field=True),
                    "three_sigma_total_arcsec": exp.three_sigma()}

