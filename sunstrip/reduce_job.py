"""The ``calibrate`` and ``reduce`` jobs: strips of a run directory to positions to angles.

The strips are the exposed DN frames (``exposed.exr``, all realizations, with their
saturation flags) when the directory has them, else the noise-free irradiance frames.
Estimators that need a noise-free reference (template, phase) build it from
``frames.exr``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from centroid.angles import position_to_angle
from centroid.calibration import ARCMIN, Calibration, fit_calibration
from centroid.estimators import NO_SUN, TRUNCATED, template_from_strips, threshold_centroid
from centroid.registry import NEEDS_REFERENCE, EstimatorSpec, Reference, estimate
from sunstrip.dataset import DatasetError, atomic_text_writer
from sunstrip.expose_job import EXPOSED, channel_suffix, frame_pieces, open_exposed
from sunstrip.exr_read import read_channel
from sunstrip.render_job import FRAMES, load_dataset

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


def measure(out: Path, spec: EstimatorSpec, channel: str = "x"):
    """Positions (n_frames, K) and flags of every strip, the truth angles (rad), the source.

    ``channel`` "y" reads a two-axis dataset's y channel, whose truth is the cross angle.
    """
    manifest, frames = load_dataset(out)
    suffix = channel_suffix(channel, manifest)
    if suffix:
        frames, _ = read_channel(out / FRAMES, "irradiance" + suffix)
    reference = reference_from_frames(frames) if spec.name in NEEDS_REFERENCE else None
    if (out / EXPOSED).exists() and "exposure" in manifest:
        _, dn, flags = open_exposed(out, channel)
        source = "exposed"
    else:
        dn, flags, source = np.asarray(frames)[:, None, :], None, "irradiance"
    n, k = dn.shape[:2]
    pos, flag = np.empty((n, k)), np.empty((n, k), np.int64)
    for f0, f1 in frame_pieces(n, k):  # memory bounded by the piece
        est = estimate(spec, np.asarray(dn[f0:f1], np.float32),
                       saturated=None if flags is None else flags(f0, f1), reference=reference)
        pos[f0:f1], flag[f0:f1] = est.position_px, est.flag
    key = "cross_angle_deg" if suffix else "stage_angle_deg"
    truth = np.deg2rad(np.asarray(manifest[key], dtype=np.float64))
    return manifest, pos, flag, truth, source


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


def load_calibration(path: Path) -> Calibration:
    """A calibration JSON file, or DatasetError with one line."""
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: missing") from None
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: not a calibration JSON file ({exc})") from None
    try:
        return Calibration.from_dict(data)
    except (ValueError, AttributeError) as exc:
        raise DatasetError(f"{path}: {exc}") from None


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


def run_reduce(out: Path, spec: EstimatorSpec, cal: Calibration | None, csv_path: Path,
               channel: str = "x") -> dict:
    """Angles of every strip to ``csv_path``; returns summary statistics (arcsec)."""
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
    with atomic_text_writer(csv_path) as f:
        # the y channel measures the cross angle: its column says so
        f.write(",".join(COLUMNS if channel == "x" else
                         ("cross_angle_deg" if c == "stage_angle_deg" else c for c in COLUMNS))
                + "\n")
        for f0, f1 in frame_pieces(n, k):
            f.writelines(_csv_lines(f0, f1, k, deg, truth / ARCSEC, angle / ARCSEC, err, pos,
                                    flag))
    ok = (flag == 0) & np.isfinite(err)
    e = err[ok]
    return {"source": source, "strips": int(n * k), "valid": int(ok.sum()),
            "no_sun": int(((flag & NO_SUN) > 0).sum()),
            "truncated": int(((flag & TRUNCATED) > 0).sum()),
            "mean_error_arcsec": float(e.mean()) if e.size else float("nan"),
            "rms_error_arcsec": float(np.sqrt(np.mean(e**2))) if e.size else float("nan"),
            "max_abs_error_arcsec": float(np.abs(e).max()) if e.size else float("nan"),
            "three_sigma_arcsec": float(3 * e.std()) if e.size > 1 else float("nan")}
