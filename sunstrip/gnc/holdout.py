"""An error model scored on strips it was not made from: the held-out test.

A model's bias table is checked at its own nodes by construction; what a GNC run sees is
the model between them (other angles, another temperature or distance), on the same
sensor, with fresh noise. For every held-out strip with a calibrated error e at true
angle a, z = (e - b(a)) / sigma(a) with the model's bias b and sigma there. A model
that holds is N(0, 1) in z, up to the noise of its own bias (a mean of K realizations:
std z ~ sqrt(1 + 1/K)). Pure numpy; the model is evaluated through
:class:`~sunstrip.gnc.sensor.SunSensorModel`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from centroid.angles import two_axis_direction
from scenes.units import ARCSEC
from sunstrip.gnc.sensor import AXES, SunSensorModel

#: What a held-out score must meet (the issue's GNC criteria): |mean z|, the range of
#: std z, and the fraction of |z| beyond 3.
CRITERIA = {"max_abs_mean_z": 0.2, "min_std_z": 0.8, "max_std_z": 1.25,
            "max_beyond_3_sigma": 0.01}


@dataclass(frozen=True)
class HeldOut:
    """Calibrated errors of strips the model did not see, on a grid of their own.

    Attributes
    ----------
    angle_x_deg, angle_y_deg : (nx,), (ny,) the strips' true angles (a full grid)
    temperature_c, distance_au : (T,), (D,) their conditions
    err : axis -> (S, T, D, ny, nx, K) calibrated errors (arcsec; NaN: no angle), S the
        model's sensors in its order
    label : what they are (for the record)
    """

    angle_x_deg: np.ndarray
    angle_y_deg: np.ndarray
    temperature_c: np.ndarray
    distance_au: np.ndarray
    err: dict[str, np.ndarray]
    label: str

    def select(self, own_parity: int | None) -> HeldOut:
        """The strips at every other x node (0: even, 1: odd; None: all): the halves that
        choose a variant and that score it."""
        if own_parity is None:
            return self
        keep = np.arange(len(self.angle_x_deg)) % 2 == own_parity
        return HeldOut(self.angle_x_deg[keep], self.angle_y_deg, self.temperature_c,
                       self.distance_au, {k: v[..., keep, :] for k, v in self.err.items()},
                       self.label)


def standardised(sm: SunSensorModel, held: HeldOut) -> dict[str, tuple[np.ndarray, ...]]:
    """Per axis: z of every valid held-out strip, and per grid point the model's bias
    and the strips' mean error (arcsec), for the correlation."""
    ax, ay = np.meshgrid(np.deg2rad(held.angle_x_deg), np.deg2rad(held.angle_y_deg))
    # the strips' Sun in the sensor frame, given to the model in its body frame
    v = two_axis_direction(ax.ravel(), ay.ravel()) @ sm.dcm_sensor_from_body
    out = {}
    for col, name in enumerate(AXES):
        if name not in held.err:
            continue
        err = held.err[name]
        zs, bias, mean = [], [], []
        for s, t, d in np.ndindex(*err.shape[:3]):
            e = sm.expected(v, held.distance_au[d], sensor=s,
                            temperature_c=held.temperature_c[t])
            b = e.bias_rad[:, col] / ARCSEC
            sig = e.sigma_rad[:, col] / ARCSEC
            x = err[s, t, d].reshape(len(v), -1)
            ok = e.valid[:, col][:, None] & np.isfinite(x) & (sig[:, None] > 0)
            zs.append(((x - b[:, None]) / np.where(sig > 0, sig, 1.0)[:, None])[ok])
            node = ok.any(axis=1)
            bias.append(b[node])
            with np.errstate(invalid="ignore"):
                mean.append((np.where(ok, x, 0).sum(1) / np.maximum(ok.sum(1), 1))[node])
        out[name] = (np.concatenate(zs), np.concatenate(bias), np.concatenate(mean))
    return out


def summary(z: np.ndarray, bias: np.ndarray, mean: np.ndarray) -> dict:
    """The score of one axis (:class:`sunstrip.gnc.model.Score`'s fields)."""
    if len(z) < 2:
        return {"strips": len(z), "mean_z": None, "std_z": None, "beyond_1_sigma": None,
                "beyond_2_sigma": None, "beyond_3_sigma": None, "bias_correlation": None,
                "passed": False}
    corr = None
    if len(bias) > 2 and np.std(bias) > 0 and np.std(mean) > 0:
        corr = float(np.corrcoef(bias, mean)[0, 1])
    s = {"strips": len(z), "mean_z": float(np.mean(z)), "std_z": float(np.std(z)),
         **{f"beyond_{k}_sigma": float(np.mean(np.abs(z) > k)) for k in (1, 2, 3)},
         "bias_correlation": corr}
    return s | {"passed": passes(s)}


def passes(s: dict) -> bool:
    """The score meets :data:`CRITERIA`."""
    c = CRITERIA
    return (s["mean_z"] is not None and abs(s["mean_z"]) <= c["max_abs_mean_z"]
            and c["min_std_z"] <= s["std_z"] <= c["max_std_z"]
            and s["beyond_3_sigma"] <= c["max_beyond_3_sigma"])


def shortfall(s: dict) -> float:
    """How far a score is from the criteria, as the worst ratio (<= 1: it passes): |mean|
    over its bound, |ln std| over ln 1.25 (the std range is symmetric in log), the
    fraction beyond 3 sigma over its bound."""
    if s["mean_z"] is None:
        return float("inf")
    c = CRITERIA
    return max(abs(s["mean_z"]) / c["max_abs_mean_z"],
               abs(np.log(s["std_z"])) / np.log(c["max_std_z"]),
               s["beyond_3_sigma"] / c["max_beyond_3_sigma"])


def score(sm: SunSensorModel, helds: list[HeldOut]) -> dict[str, dict]:
    """Per axis, the summary over all ``helds`` pooled."""
    parts: dict[str, list] = {}
    for held in helds:
        for name, arrays in standardised(sm, held).items():
            parts.setdefault(name, []).append(arrays)
    return {name: summary(*(np.concatenate(a) for a in zip(*p, strict=True)))
            for name, p in parts.items()}
