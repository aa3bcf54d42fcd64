"""The ``calibrate`` and ``reduce`` jobs: strips of a run directory to positions to angles.

The strips are the exposed DN frames (``exposed.zarr``, all realizations, with their
saturation flags) when the directory has them, else the noise-free irradiance frames.
Estimators that need a noise-free reference (template, phase) build it from
``frames.exr``. Both are read through :class:`sunstrip.datasets.Dataset`, the exposure in
pieces of whole chunks. A strip holding a non-finite irradiance value gets the flag
:data:`~sunstrip.datasets.NON_FINITE` and no position.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from centroid.angles import position_to_angle
from centroid.calibration import ARCMIN, Calibration, fit_calibration
from centroid.estimators import NO_SUN, TRUNCATED, template_from_strips, threshold_centroid
from centroid.registry import NEEDS_REFERENCE, EstimatorSpec, Reference, estimate
from sunstrip.datasets import (
    NON_FINITE,
    AngleTable,
    Dataset,
    DatasetError,
    atomic_write_json,
    frame_pieces,
    read_json,
)

ARCSEC = ARCMIN / 60


def reference_from_frames(frames: np.ndarray) -> Reference:
    """Template and reference strip from noise-free frames (their own zero-threshold centroid).

    Frames whose image touches an end of the array are left out.
    """
    frames = np.asarray(frames, dtype=np.float64)
    est = threshold_centroid(frames, threshold=0.0)
    ok = est.flag == 0
    if ok.sum() < 2:
        raise DatasetError("frames.exr: fewer than 2 untruncated frames to build a reference")
    centre = est.position_px[ok]
    mid = int(np.argmin(np.abs(centre - (frames.shape[1] - 1) / 2)))
    return Reference(template_from_strips(frames[ok], centre), frames[ok][mid], float(centre[mid]))


def channel_suffix(channel: str, scene) -> str:
    """"" for the x channel, "_y" for the y channel of a two-axis dataset (else an error)."""
    if channel == "x":
        return ""
    if channel != "y":
        raise DatasetError(f"--channel: {channel!r} is not x or y")
    if scene.ccd.channels != "xy":
        raise DatasetError("--channel: y needs a two-axis dataset (ccd.channels = \"xy\")")
    return "_y"


def _strip_source(ds: Dataset, suffix: str, frames: np.ndarray):
    """(source name, realizations K, chunk frames, read(f0, f1) -> (strips (n, K, pixels),
    flags or None))."""
    exposure = ds.exposure()
    if exposure is not None:
        def read(f0, f1):
            return (exposure.read("dn" + suffix, f0, f1),
                    exposure.read("flags" + suffix, f0, f1))
        return "exposed", exposure.record.realizations, exposure.record.chunk_frames, read

    def read_frames(f0, f1):
        strips = frames[f0:f1, None, :]
        bad = ~np.isfinite(strips)
        if not bad.any():
            return strips, None
        return np.where(bad, np.float32(0), strips), bad.astype(np.uint8) * np.uint8(NON_FINITE)
    return "irradiance", 1, 1, read_frames


def measure(out: Path, spec: EstimatorSpec, channel: str = "x"):
    """Positions (n_frames, K) and flags of every strip, the truth angles (rad), the source.

    ``channel`` "y" reads a two-axis dataset's y channel, whose truth is the cross angle.
    Returns the manifest as a dict (its JSON form).
    """
    with Dataset.open(out, job="reduce") as ds:
        m = ds.manifest
        suffix = channel_suffix(channel, m.resolved_scene)
        frames = ds.frames()["irradiance" + suffix]
        finite = np.isfinite(frames).all(axis=1)
        reference = (reference_from_frames(frames[finite]) if spec.name in NEEDS_REFERENCE
                     else None)
        source, k, chunk, read = _strip_source(ds, suffix, frames)
        n = m.n_frames
        pos, flag = np.empty((n, k)), np.empty((n, k), np.int64)
        for f0, f1 in frame_pieces(n, k, chunk):  # memory bounded by the piece
            strips, flags = read(f0, f1)
            bad = None
            if flags is not None and (flags & NON_FINITE).any():
                bad = ((flags & NON_FINITE) != 0).any(axis=-1)
                flags = flags & np.uint8(~NON_FINITE & 0xFF)
            est = estimate(spec, np.asarray(strips, np.float32), saturated=flags,
                           reference=reference)
            pos[f0:f1], flag[f0:f1] = est.position_px, est.flag
            if bad is not None:
                flag[f0:f1] |= np.where(bad, NON_FINITE, 0)
                pos[f0:f1][bad] = np.nan
        key = "cross_angle_deg" if suffix else "stage_angle_deg"
        truth = np.deg2rad(np.asarray(getattr(m, key), dtype=np.float64))
        return m.to_dict(), pos, flag, truth, source


def run_calibrate(out: Path, spec: EstimatorSpec, *, kind: str = "piecewise_linear",
                  segment_arcmin: float = 5.0, channel: str = "x") -> dict:
    """Fit a calibration to the run's sweep (the mean position over realizations per angle).

    Frames flagged (no Sun, truncated, saturated) are left out.
    """
    manifest, pos, flag, truth, source = measure(out, spec, channel)
    valid = flag == 0
    counts = valid.sum(axis=1)
    mean = np.where(counts > 0, np.where(valid, pos, 0.0).sum(axis=1) / np.maximum(counts, 1),
                    np.nan)
    cal = fit_calibration(mean, truth, segment_rad=segment_arcmin * ARCMIN, kind=kind,
                          meta={"estimator": spec.to_dict(), "source": source,
                                "run": str(out), "config_hash": manifest["config_hash"],
                                "channel": channel,
                                "n_frames_used": int(np.isfinite(mean).sum())})
    return cal.to_dict()


def calibrate_to(out: Path, cal_path: Path, spec: EstimatorSpec, **options) -> dict:
    """:func:`run_calibrate`, written to ``cal_path`` while the run directory is held
    (no render replaces its frames between the fit and the file); returns the table."""
    with Dataset.open(out, job="calibrate") as ds:
        ds.check_output(cal_path, "--out")
        cal = run_calibrate(out, spec, **options)
        atomic_write_json(cal_path, cal)
    return cal


def load_calibration(path: Path) -> Calibration:
    """A calibration JSON file, or DatasetError with one line naming the file and field."""
    data = read_json(Path(path))
    if not isinstance(data, dict):
        kind = "null" if data is None else type(data).__name__
        raise DatasetError(f"{path}: not a calibration (a JSON {kind}, not an object)")
    try:
        cal = Calibration.from_dict(data)
    except (ValueError, AttributeError, KeyError, TypeError, IndexError) as exc:
        reason = f"missing key {exc}" if isinstance(exc, KeyError) else " ".join(
            str(exc).split())
        raise DatasetError(f"{path}: not a calibration ({reason})") from None
    estimator = cal.meta.get("estimator")
    if not isinstance(estimator, dict):
        raise DatasetError(f"{path}: meta.estimator: missing or not an object")
    try:
        EstimatorSpec(**estimator)
    except (TypeError, ValueError) as exc:
        raise DatasetError(f"{path}: meta.estimator: {' '.join(str(exc).split())}") from None
    if cal.meta.get("channel", "x") not in ("x", "y"):
        raise DatasetError(f"{path}: meta.channel: {cal.meta.get('channel')!r} is not x or y")
    return cal


COLUMNS = ("frame", "realization", "stage_angle_deg", "truth_arcsec", "measured_arcsec",
           "error_arcsec", "position_px", "flag")


def run_reduce(out: Path, spec: EstimatorSpec, cal: Calibration | None, csv_path: Path,
               channel: str = "x") -> dict:
    """Angles of every strip to ``csv_path`` and the Parquet file beside it
    (``.parquet``); returns summary statistics (arcsec)."""
    table = Path(csv_path)
    if table.suffix == ".parquet":
        raise DatasetError(f"--out: {csv_path} should be the CSV's name; the Parquet file is "
                           "written beside it")
    with Dataset.open(out, job="reduce") as ds:  # held: no render replaces the frames meanwhile
        for path in (table, table.with_suffix(".parquet")):
            ds.check_output(path, "--out")
        return _reduce(out, spec, cal, table, channel)


def _reduce(out: Path, spec: EstimatorSpec, cal: Calibration | None, table: Path,
            channel: str) -> dict:
    manifest, pos, flag, truth, source = measure(out, spec, channel)
    scene = manifest["scene"]
    if cal is None:
        angle = position_to_angle(pos, pitch_um=scene["ccd"]["pitch_um"],
                                  focal_length_mm=scene["lens"]["focal_length_mm"],
                                  n_pixels=scene["ccd"]["n_pixels"])
    else:
        angle = cal(pos)
    n, k = pos.shape
    err = (angle - truth[:, None]) / ARCSEC
    deg = np.rad2deg(truth)
    # the y channel measures the cross angle: its column says so
    names = COLUMNS if channel == "x" else tuple(
        "cross_angle_deg" if c == "stage_angle_deg" else c for c in COLUMNS)
    meta = {"run": str(out), "config_hash": manifest["config_hash"], "source": source,
            "channel": channel, "estimator": spec.to_dict(),
            "calibration": "lens model" if cal is None else "calibration table"}
    with AngleTable(table, names, meta) as writer:
        for f0, f1 in frame_pieces(n, k):
            frame = np.repeat(np.arange(f0, f1), k)
            writer.write(dict(zip(names, (
                frame, np.tile(np.arange(k), f1 - f0), deg[frame], truth[frame] / ARCSEC,
                angle[f0:f1].ravel() / ARCSEC, err[f0:f1].ravel(), pos[f0:f1].ravel(),
                flag[f0:f1].ravel()), strict=True)))
    ok = (flag == 0) & np.isfinite(err)
    e = err[ok]
    return {"source": source, "strips": int(n * k), "valid": int(ok.sum()),
            "no_sun": int(((flag & NO_SUN) > 0).sum()),
            "truncated": int(((flag & TRUNCATED) > 0).sum()),
            "non_finite": int(((flag & NON_FINITE) > 0).sum()),
            "mean_error_arcsec": float(e.mean()) if e.size else float("nan"),
            "rms_error_arcsec": float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
            "max_abs_error_arcsec": float(np.abs(e).max()) if e.size else float("nan"),
            "three_sigma_arcsec": float(3 * e.std()) if e.size > 1 else float("nan")}
