"""Where an error model's errors come from: a dataset, its held-out sweep, a reproduce run.

Each source gives :class:`Sweeps`: calibrated errors on the model's grid (sensor,
temperature, distance, angle_y, angle_x, realization) and the held-out strips that
score it (:class:`sunstrip.gnc.holdout.HeldOut`).

* an exposed run directory and its calibration(s) (``--cal``, one per channel): every
  strip is reduced as ``sunstrip reduce --cal`` does; ``--test DIR`` is another exposed
  run of the same scene and sensor at other angles and another noise seed;
* a ``sunstrip reproduce`` output: its lab-to-flight renders (the fast variant's
  calibration and test sweeps) and the grid the model needs, rendered here into its
  cache once: node sweeps at every temperature and solar distance of the grid, and
  held-out sweeps between the nodes, at a temperature and a distance between the grid's.
  Each sensor (``--sensors``: the sensor Monte Carlo's seeds) is exposed in memory,
  calibrated with reproduce's preset estimator, and its sweeps reduced.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.reduction import StageCalibration
from detector.model import electrons_per_irradiance, peak_snr
from scenes.load import resolved_dict
from sunstrip.datasets import Dataset, DatasetError
from sunstrip.datasets.models import ccd_channels
from sunstrip.gnc.holdout import HeldOut
from sunstrip.reduce_job import (
    Strips,
    applied_to,
    check_belongs,
    load_calibration,
    open_strips,
    recorded_design,
    reduce_strips,
)

#: Noise seeds of a one-sensor reproduce model's exposures: its calibration sweep, and
#: the root of its test sweeps' (each sweep its own, derived from it).
CAL_SEED, TEST_SEED = 1, 2
#: The reproduce grid's solar distances: this many, evenly from perihelion to aphelion.
#: The residual changes non-monotonically with the disc's size; interpolated linearly
#: between 3 nodes it misses by 0.31" rms, between 9 by 0.030-0.040", between 13 by
#: 0.027-0.029" (about the measurement's own floor), under a tenth of sigma (0.039")
#: everywhere (measured, docs/gnc.md).
DISTANCES = 13
#: Its node sweep's angles over the flight test sweep's range (14.4": a quarter pixel).
NODES = 601


@dataclass(frozen=True)
class Sweeps:
    """A source's errors on the model's grid.

    Attributes
    ----------
    angle_x_deg, angle_y_deg, temperature_c, distance_au : the grid (increasing)
    sensor_seeds : the sensors' PRNU / dark-signal seeds (the tables' first index)
    err, flags : axis -> (S, T, D, ny, nx, K) calibrated errors (arcsec, NaN: no angle),
        strip flags
    reference : indices of the reference temperature and distance
    pixels_per_tan : f / pitch of the scene (the pixel phase of :mod:`sunstrip.gnc.bias`)
    pixel_angle_arcsec : pitch / f
    scene : the reference sweep's scene, with the detector that exposed it
    conditions : per distance (reference temperature): peak_snr, semidiameter_arcsec
    provenance : the model's provenance less the version and the time
    held : held-out strips (empty: score on a split of these nodes)
    """

    angle_x_deg: np.ndarray
    angle_y_deg: np.ndarray
    temperature_c: np.ndarray
    distance_au: np.ndarray
    sensor_seeds: tuple[int, ...]
    err: dict[str, np.ndarray]
    flags: dict[str, np.ndarray]
    reference: tuple[int, int]
    pixels_per_tan: float
    pixel_angle_arcsec: float
    scene: object
    conditions: dict[str, list[float]]
    provenance: dict
    held: tuple[HeldOut, ...] = ()


def calibration_record(cal: StageCalibration, path: Path | None) -> dict:
    """The provenance of one calibration (the file's sha256; None: fitted here)."""
    return {"channel": cal.meta.get("channel", "x"), "estimator": cal.reduction.spec.name,
            "field": cal.field, "config_hash": cal.meta.get("config_hash"),
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest() if path else None}


def peak_snr_of(scene, frames: np.ndarray) -> float:
    """The peak pixel's SNR of ``frames`` (the brightest pixel of the sweep)."""
    det = scene.detector
    e = electrons_per_irradiance(det, scene.ccd, scene.sun.wavelength_nm) * float(
        np.nanmax(frames))
    return float(peak_snr(det, e))


def pixels_per_tan_of(scene) -> float:
    """P = f / pitch: pixels per unit tan of the angle (nominal build)."""
    return scene.lens.focal_length_mm / (scene.ccd.pitch_um * 1e-3)


def on_grid(stage_deg, cross_deg, values: np.ndarray, two_axis: bool):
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


def match_calibrations(cal_paths: list[Path], channels: list[str]) -> dict:
    """channel -> (calibration, path), one per channel of the dataset."""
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


def _reduced(ds: Dataset, cals: dict, channels: list[str]):
    """Per channel, (ny, nx, K) calibrated errors and flags, and the grid's nodes."""
    m = ds.manifest
    err, flags = {}, {}
    for ch in channels:
        strips = open_strips(ds, ch)
        cal = cals[ch][0]
        check_belongs(f"--cal: {cals[ch][1]}", recorded_design(cal), **applied_to(strips),
                      hint="")
        exp, _, flag = reduce_strips(strips, cal, cal.reduction.spec, cal.field)
        err[ch], ux, uy = on_grid(m.stage_angle_deg, m.cross_angle_deg,
                                  exp.calibrated_arcsec, len(channels) == 2)
        flags[ch] = on_grid(m.stage_angle_deg, m.cross_angle_deg, flag, len(channels) == 2)[0]
    return err, flags, ux, uy, strips.scene


def _without_sweep(scene) -> dict:
    d = resolved_dict(scene)
    d.pop("sweep", None)
    d.pop("name", None)
    return d


def _first_difference(a: dict, b: dict, prefix: str = "") -> str | None:
    for key in sorted(set(a) | set(b)):
        if a.get(key) != b.get(key):
            if isinstance(a.get(key), dict) and isinstance(b.get(key), dict):
                return _first_difference(a[key], b[key], f"{prefix}{key}.")
            return f"{prefix}{key}"
    return None


def dataset_held_out(test: Path, scene, noise_seed: int, cals: dict,
                     channels: list[str]) -> HeldOut:
    """``--test DIR``: the same scene and sensor at other angles, another noise seed."""
    with Dataset.open(test, job="error-model") as ds:
        exposure = ds.exposure()
        if exposure is None:
            raise DatasetError(f"--test: {test} is not exposed (sunstrip expose {test} "
                               "--seed N, N not the source's)")
        if exposure.record.noise_seed == noise_seed:
            raise DatasetError(f"--test: {test} was exposed with the source's noise seed "
                               f"{noise_seed}; expose it with another --seed")
        err, _, ux, uy, sc = _reduced(ds, cals, channels)
    diff = _first_difference(_without_sweep(scene), _without_sweep(sc))
    if diff is not None:
        raise DatasetError(f"--test: {test} differs from the source in {diff} (held-out "
                           "strips must be the same sensor and scene at other angles)")
    return HeldOut(ux, uy, np.array([sc.thermal.temperature_c]), np.array([sc.sun.au]),
                   {k: v[None, None, None] for k, v in err.items()}, f"dataset {test}")


def dataset_sweeps(src: Path, cal_paths: list[Path], test: Path | None,
                   check_output: Callable[[Dataset], None]) -> Sweeps:
    """An exposed run directory's errors through its calibrations (and ``--test``'s)."""
    with Dataset.open(src, job="error-model") as ds:
        check_output(ds)
        exposure = ds.exposure()
        if exposure is None or exposure.record.realizations < 2:
            raise DatasetError(f"{src}: needs an exposure of 2 or more realizations (the "
                               f"random sigma is their scatter): sunstrip expose {src} "
                               "--realizations 4")
        m, rec = ds.manifest, exposure.record
        channels = ccd_channels(m.resolved_scene)
        cals = match_calibrations(cal_paths, channels)
        err, flags, ux, uy, scene = _reduced(ds, cals, channels)
        snr = peak_snr_of(scene, np.stack(list(ds.frames().values())))
    held = () if test is None else (dataset_held_out(test, scene, rec.noise_seed, cals,
                                                     channels),)
    return Sweeps(
        ux, uy, np.array([scene.thermal.temperature_c]), np.array([scene.sun.au]),
        (scene.detector.sensor_seed,), {k: v[None, None, None] for k, v in err.items()},
        {k: v[None, None, None] for k, v in flags.items()}, (0, 0), pixels_per_tan_of(scene),
        scene.pixel_angle_arcsec, scene,
        {"peak_snr": [snr], "semidiameter_arcsec": [scene.source_semidiameter_arcsec]},
        {"source": "dataset", "path": str(src), "scene": scene.name,
         "config_hash": m.config_hash, "detector_hash": rec.detector_hash,
         "realizations": rec.realizations, "noise_seed": rec.noise_seed,
         "calibrations": [calibration_record(*cals[c]) for c in channels]}, held)


def memory_strips(path: Path, scene, frames: np.ndarray, dn: np.ndarray, fl: np.ndarray,
                  truth_rad: np.ndarray, config_hash: str) -> Strips:
    """An exposure held in memory, as :func:`reduce_strips` reads one."""
    return Strips(path, config_hash, scene, frames, len(frames), dn.shape[1], len(frames),
                  lambda f0, f1: (dn[f0:f1], fl[f0:f1]), truth_rad, "exposed",
                  scene.detector.bias_dn)
