"""A synthetic error model from known errors (no dataset), for the gnc tests."""

import numpy as np
import pytest

from sunstrip.gnc import parse_model
from sunstrip.gnc.build import make_axis
from sunstrip.gnc.model import FORMAT, FRAME_NOTE

K = 40


def synthetic_model(two_axis=False, quantisation_arcsec=0.0, seed=7):
    """A model from known errors: bias 2" sin(3a) (+ 0.5" b), sigma 0.3" + 0.2" |a|,
    truncated beyond |a| > 0.8 deg, no Sun beyond 0.95 deg."""
    rng = np.random.default_rng(seed)
    ax = np.linspace(-1.0, 1.0, 101)
    ay = np.linspace(-1.0, 1.0, 11) if two_axis else np.array([0.0])
    axes = {}
    for name in ("x", "y") if two_axis else ("x",):
        a = (ax[None, :] if name == "x" else ay[:, None]) + 0 * ax[None, :] + 0 * ay[:, None]
        other = (ay[:, None] if name == "x" else ax[None, :]) + 0 * a
        bias = 2.0 * np.sin(3.0 * a) + 0.5 * other
        sigma = 0.3 + 0.2 * np.abs(a)
        err = bias[..., None] + sigma[..., None] * rng.standard_normal((*a.shape, K))
        flags = np.where(np.abs(a) > 0.8, 2, 0)[..., None].repeat(K, -1).astype(np.uint8)
        gone = np.abs(a) > 0.95
        err[gone], flags[gone] = np.nan, 1
        axes[name] = make_axis(err[None, None, None], flags[None, None, None], ax, ay,
                               axis=name, reference=(0, 0), sigma_bin_deg=0.2,
                               quantisation_arcsec=quantisation_arcsec)
    return parse_model({
        "format": FORMAT, "frame": FRAME_NOTE, "axes_measured": sorted(axes),
        "mounting": {"dcm_sensor_from_body": np.eye(3).tolist(), "euler_deg": [0.0] * 3,
                     "euler_seq": 123},
        "cross_field_deg": None if two_axis else [-0.9, 0.9],
        "grid": {"sensor_seeds": [0], "temperature_c": [20.0], "distance_au": [1.0],
                 "angle_y_deg": ay.tolist(), "angle_x_deg": ax.tolist()},
        "reference_distance_au": 1.0, "reference_temperature_c": 20.0, "axes": axes,
        "timing": {"exposure_time_ms": 10.0, "frame_period_ms": 10.0, "update_rate_hz": 100.0,
                   "latency_frames": 1, "latency_s": 0.01, "filter_alpha": 1.0,
                   "filter_lag_frames": 0.0},
        "conditions": {"peak_snr": [300.0]},
        "provenance": {"source": "dataset", "path": "synthetic", "scene": "synthetic",
                       "config_hash": "0" * 64, "detector_hash": "0" * 64,
                       "realizations": K, "noise_seed": seed, "calibrations": [],
                       "sunstrip_version": "test", "created_utc": "now"},
        "validation": None, "notes": []})



@pytest.fixture
def synthetic():
    """:func:`synthetic_model` (conftest modules are not importable)."""
    return synthetic_model
