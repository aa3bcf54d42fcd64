"""The figures of a mission run: its error along the orbit, at each disc fraction, over the field.

Pure numpy on the job's arrays (errors in arcsec, NaN where the reduction gave no angle).
"""

from __future__ import annotations

import itertools

import numpy as np

#: Visible-fraction bins of the penumbra table (their upper edges).
FRACTION_EDGES = (0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 1.0)


def error_stats(error_arcsec: np.ndarray) -> dict:
    """Count, valid share, mean, rms and max |error| (arcsec) of the finite errors."""
    e = np.asarray(error_arcsec, dtype=float).ravel()
    ok = np.isfinite(e)
    v = e[ok]
    if not v.size:
        return {"strips": int(e.size), "valid": 0, "mean_arcsec": None, "rms_arcsec": None,
                "max_abs_arcsec": None}
    return {"strips": int(e.size), "valid": int(ok.sum()),
            "mean_arcsec": float(v.mean()), "rms_arcsec": float(np.sqrt(np.mean(v * v))),
            "max_abs_arcsec": float(np.abs(v).max())}


def penumbra_table(fraction: np.ndarray, error_arcsec: np.ndarray) -> list[dict]:
    """Error and validity per visible-fraction bin (0, 0.1], (0.1, 0.25], ... (0.99, 1].

    ``fraction`` (n,) the intensity-weighted visible share of the disc, ``error_arcsec``
    (n, K) measured minus true. Bins with no strip are left out.
    """
    f = np.asarray(fraction, dtype=float)
    if not f.size:
        return []
    e = np.asarray(error_arcsec, dtype=float).reshape(len(f), -1)
    rows = []
    for lo, hi in itertools.pairwise(FRACTION_EDGES):
        inside = (f > lo) & (f <= hi)
        if inside.any():
            rows.append({"fraction_from": lo, "fraction_to": hi, **error_stats(e[inside])})
    return rows


def bias_shift_arcsec(fraction: np.ndarray, error_arcsec: np.ndarray,
                      whole_mean_arcsec: float | None) -> np.ndarray:
    """Each strip's mean error minus the whole Sun's: the penumbra's bias (arcsec)."""
    if not len(fraction):
        return np.zeros(0)
    e = np.asarray(error_arcsec, dtype=float).reshape(len(fraction), -1)
    ok = np.isfinite(e)
    count = ok.sum(axis=1)
    total = np.where(ok, e, 0.0).sum(axis=1)
    mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return mean - (whole_mean_arcsec or 0.0)
