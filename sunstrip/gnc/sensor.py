"""The error model flown: Sun unit vectors in the body frame to measured angles and flags.

Pure numpy and vectorised; randomness only from the generator the caller passes.
"""

from __future__ import annotations

import itertools
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from centroid.estimators import NO_SUN
from scenes.units import ARCSEC
from sunstrip.gnc.model import ErrorModel, load_model
from sunstrip.gnc.table import AxisTable

#: Flag bits of a measurement beyond the strip flags (1 no Sun, 2 truncated, 4 saturated,
#: 8 non-finite): the true angles lie outside the model's tables (nothing is known there),
#: the axis is not measured (the y axis of a one-axis sensor), and the Sun's disc is
#: partly occulted (a penumbra: an image the model was never made from; in the umbra the
#: flag is 1, no Sun).
OUTSIDE_TABLE = 16
NOT_MEASURED = 32
PARTIAL_SUN = 64
#: How far from 1 the norm of a Sun unit vector may be.
UNIT_TOLERANCE = 1e-6
#: The physical ranges of the conditions a measurement is asked at.
DISTANCE_RANGE_AU = (1e-3, 1e3)
TEMPERATURE_RANGE_C = (-273.15, 1000.0)
AXES = ("x", "y")


def elementary_dcm(axis: int, angle_rad: float) -> np.ndarray:
    """The frame rotation about axis 1, 2 or 3 by ``angle_rad`` (v_new = R v_old)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    i, j = [(1, 2), (2, 0), (0, 1)][axis - 1]
    r = np.eye(3)
    r[i, i] = r[j, j] = c
    r[i, j], r[j, i] = s, -s
    return r


def dcm_from_euler(angles_deg, seq: int) -> np.ndarray:
    """42's A2C: C = R_k3(t3) R_k2(t2) R_k1(t1) for the sequence k1 k2 k3 (e.g. 123)."""
    digits = [int(c) for c in str(seq)]
    if not 1 <= len(digits) <= 3 or not set(digits) <= {1, 2, 3} or any(
            a == b for a, b in itertools.pairwise(digits)):
        raise ValueError(f"euler_seq: {seq} is not an Euler sequence of axes 1, 2, 3")
    c = np.eye(3)
    for axis, angle in zip(digits, np.deg2rad(np.asarray(angles_deg, np.float64)),
                           strict=False):
        c = elementary_dcm(axis, angle) @ c
    return c


def check_rotation(dcm, name: str = "mounting") -> np.ndarray:
    """A 3 x 3 proper rotation matrix, or ValueError naming ``name``."""
    c = np.asarray(getattr(dcm, "as_matrix", lambda: dcm)(), np.float64)
    if c.shape != (3, 3) or not np.allclose(c @ c.T, np.eye(3), atol=1e-9) \
            or np.linalg.det(c) < 0:
        raise ValueError(f"{name}: not a 3 x 3 proper rotation matrix")
    return c


@dataclass(frozen=True)
class Measurement:
    """Measured angles of N Sun vectors: columns x and y.

    Attributes
    ----------
    angle_rad : (N, 2) measured angles; NaN where not valid
    true_angle_rad : (N, 2) the true angles in S (atan2(s_x, s_z), atan2(s_y, s_z))
    flags : (N, 2) uint8 bits (strip flags, :data:`OUTSIDE_TABLE`, :data:`NOT_MEASURED`)
    valid : (N, 2) an angle is given
    """

    angle_rad: np.ndarray
    true_angle_rad: np.ndarray
    flags: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class Expected:
    """What the model expects of N Sun vectors, before noise: columns x and y.

    Attributes
    ----------
    true_angle_rad : (N, 2) the true angles in S
    bias_rad, sigma_rad : (N, 2) the bias and the random sigma there (NaN: no table)
    flags, valid : as in :class:`Measurement`
    """

    true_angle_rad: np.ndarray
    bias_rad: np.ndarray
    sigma_rad: np.ndarray
    flags: np.ndarray
    valid: np.ndarray


def _half_steps(nodes: np.ndarray) -> tuple[float, float]:
    if len(nodes) == 1:
        return 0.0, 0.0
    return (nodes[1] - nodes[0]) / 2, (nodes[-1] - nodes[-2]) / 2


def _within(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Inside the nodes' range (always, for a single node: the model has one value)."""
    return np.ones(np.shape(x), bool) if len(nodes) == 1 else \
        (x >= nodes[0]) & (x <= nodes[-1])


class SunSensorModel:
    """A sun sensor as its error model gives it.

    Parameters
    ----------
    model : path of an error model file, or a parsed :class:`ErrorModel`
    mounting : C (3 x 3, s_S = C s_B) or an object with ``as_matrix()`` (a SciPy
        ``Rotation``); default the model's mounting
    """

    def __init__(self, model: str | Path | ErrorModel, mounting=None):
        m = model if isinstance(model, ErrorModel) else load_model(model)
        self.model = m
        self.dcm_sensor_from_body = check_rotation(
            m.mounting.dcm_sensor_from_body if mounting is None else mounting)
        g = m.grid
        self._ax = np.deg2rad(np.asarray(g.angle_x_deg))
        self._ay = np.deg2rad(np.asarray(g.angle_y_deg))
        self._au = np.asarray(g.distance_au, np.float64)
        self._temp = np.asarray(g.temperature_c, np.float64)
        self._tables = {name: AxisTable(name, axis, g) for name, axis in m.axes.items()}
        cross = m.cross_field_deg
        self._cross = None if cross is None else np.deg2rad(np.asarray(cross))

    @property
    def sensors(self) -> int:
        """The number of sensor realizations in the model (``sensor=`` 0 .. sensors-1)."""
        return self.model.sensors

    def draw_sensor(self, rng: np.random.Generator) -> int:
        """One of the model's sensors, uniformly: a GNC Monte Carlo's sensor for a run."""
        return int(rng.integers(self.sensors))

    @property
    def axes_measured(self) -> tuple[str, ...]:
        return tuple(self.model.axes_measured)

    def true_angles(self, sun_unit_vectors_body) -> tuple[np.ndarray, np.ndarray]:
        """(N, 2) true angles in S and (N,) the boresight component s_z.

        Raises
        ------
        ValueError
            Not (N, 3) finite unit vectors (|s| within 1e-6 of 1), naming the first row
            that is not.
        """
        try:
            s_b = np.atleast_2d(np.asarray(sun_unit_vectors_body, np.float64))
        except (TypeError, ValueError) as exc:
            raise ValueError("sun_unit_vectors_body: not an array of numbers") from exc
        if s_b.shape[-1] != 3 or s_b.ndim != 2:
            raise ValueError(f"sun_unit_vectors_body: shape {s_b.shape}, not (N, 3)")
        norm = np.linalg.norm(s_b, axis=1)
        bad = ~np.isfinite(norm) | (np.abs(norm - 1) > UNIT_TOLERANCE)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"sun_unit_vectors_body: row {i} has norm {norm[i]:.9g}, not a "
                             "unit vector")
        s = s_b @ self.dcm_sensor_from_body.T
        return np.stack([np.arctan2(s[:, 0], s[:, 2]), np.arctan2(s[:, 1], s[:, 2])],
                        axis=1), s[:, 2]

    def _inside(self, ax: np.ndarray, ay: np.ndarray) -> np.ndarray:
        lo, hi = _half_steps(self._ax)
        inside = (ax >= self._ax[0] - lo) & (ax <= self._ax[-1] + hi)
        if self._cross is not None:
            return inside & (ay >= self._cross[0]) & (ay <= self._cross[1])
        lo, hi = _half_steps(self._ay)
        return inside & (ay >= self._ay[0] - lo) & (ay <= self._ay[-1] + hi)

    def expected(self, sun_unit_vectors_body, distance_au=None, shadow_factor=None, *,
                 sensor=0, temperature_c=None) -> Expected:
        """The model's bias and sigma for each Sun unit vector (body frame), no noise.

        Parameters
        ----------
        sun_unit_vectors_body : (N, 3) the Sun's direction in the body frame
        distance_au : scalar or (N,) solar distance (default the model's reference)
        shadow_factor : scalar or (N,) the visible fraction of the Sun's flux as
            Basilisk's ``eclipse`` gives it (default 1): 0 gives no Sun (flag 1), a
            penumbra between 0 and 1 :data:`PARTIAL_SUN`; neither gives an angle
        sensor : scalar or (N,) the sensor realization, 0 .. :attr:`sensors` - 1
        temperature_c : scalar or (N,) the sensor's temperature (default the model's
            reference)

        Notes
        -----
        For an axis with true angle a (S frame), b is the axis's bias
        (:class:`~sunstrip.gnc.table.AxisTable`: its variant along a, linear in the other
        angle, the temperature and the distance; the nearest node's value where a corner
        with weight is not valid) and sigma its bin's (bilinear in temperature and
        distance). The flags are the nearest node's; an angle is given where that node is
        valid, the true angles lie inside the tables (and the temperature and distance
        inside theirs, where there are several), s_z > 0 and the whole disc is seen.
        """
        true, s_z = self.true_angles(sun_unit_vectors_body)
        n = len(true)
        m = self.model

        def column(value, default, name, lo, hi):
            try:
                v = np.broadcast_to(np.asarray(default if value is None else value,
                                               np.float64), (n,))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{name}: not a number or {n} numbers") from exc
            if not np.all(np.isfinite(v) & (v >= lo) & (v <= hi)):
                raise ValueError(f"{name}: not finite in {lo:g}..{hi:g}")
            return v

        d = column(distance_au, m.reference_distance_au, "distance_au", *DISTANCE_RANGE_AU)
        temp = column(temperature_c, m.reference_temperature_c, "temperature_c",
                      *TEMPERATURE_RANGE_C)
        lit = column(shadow_factor, 1.0, "shadow_factor", 0.0, 1.0)
        try:
            k = np.broadcast_to(np.asarray(sensor), (n,))
        except ValueError as exc:
            raise ValueError(f"sensor: not an integer or {n} integers") from exc
        if k.dtype.kind not in "iu" or np.any((k < 0) | (k >= self.sensors)):
            raise ValueError(f"sensor: not an integer in 0..{self.sensors - 1}")
        shadow = np.where(lit <= 0, np.uint8(NO_SUN), np.uint8(PARTIAL_SUN))
        ax, ay = true[:, 0], true[:, 1]
        if self._cross is not None:
            ay_table = np.zeros(n)
        else:
            ay_table = ay
        inside = self._inside(ax, ay) & _within(self._au, d) & _within(self._temp, temp)
        bias, sigma = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
        flags = np.full((n, 2), NOT_MEASURED, np.uint8)
        valid = np.zeros((n, 2), bool)
        for col, name in enumerate(AXES):
            if name not in self._tables:
                continue
            tab = self._tables[name]
            own, other = (ax, ay_table) if name == "x" else (ay_table, ax)
            bias[:, col] = tab.bias_arcsec_at(k, temp, d, own, other) * ARCSEC
            sigma[:, col] = tab.sigma_rad_at(temp, d, own)
            near = tab.nearest_index(k, temp, d, own, other)
            f = np.where(inside, tab.flags[near], OUTSIDE_TABLE).astype(np.uint8)
            f = np.where(s_z > 0, f, np.uint8(NO_SUN))
            flags[:, col] = np.where(lit < 1, shadow, f)
            valid[:, col] = inside & np.isfinite(tab.bias_arcsec[near]) & (lit >= 1) \
                & tab.supported(k, temp, d, own, other)
        return Expected(true, bias, sigma, flags, valid)

    def measure(self, sun_unit_vectors_body, rng: np.random.Generator,
                distance_au=None, shadow_factor=None, *, sensor=0,
                temperature_c=None) -> Measurement:
        """Measured angles and flags for each Sun unit vector (body frame), shape (N, 3).

        Parameters
        ----------
        sun_unit_vectors_body : (N, 3) the Sun's direction in the body frame
        rng : the generator of the random errors; N x 2 standard normals are drawn per
            call whatever the validity, so the stream does not depend on the geometry
        distance_au, shadow_factor, sensor, temperature_c : as in :meth:`expected`

        Notes
        -----
        measured = Q(a + b + sigma z), z ~ N(0, 1), with a, b, sigma, the flags and the
        validity of :meth:`expected`, Q the rounding to the quantisation step (if any).
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng: a numpy.random.Generator, not {type(rng).__name__}")
        e = self.expected(sun_unit_vectors_body, distance_au, shadow_factor, sensor=sensor,
                          temperature_c=temperature_c)
        z = rng.standard_normal((len(e.true_angle_rad), 2))
        value = e.true_angle_rad + e.bias_rad + e.sigma_rad * z
        for col, name in enumerate(AXES):
            q = self._tables[name].quantisation_rad if name in self._tables else 0.0
            if q > 0:
                value[:, col] = q * np.round(value[:, col] / q)
        valid = e.valid & np.isfinite(value)
        return Measurement(np.where(valid, value, np.nan), e.true_angle_rad, e.flags, valid)


class OutputStage:
    """The tracker's output: ``latency_frames`` frames late, through its first-order
    filter (gain ``alpha``), restarted at every invalid sample. One call per frame."""

    def __init__(self, latency_frames: int, alpha: float):
        self.alpha = float(alpha)
        self._queue: deque = deque(maxlen=latency_frames + 1)
        self._y = np.full(2, np.nan)

    def push(self, angle_rad: np.ndarray, valid: np.ndarray,
             flags: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Give this frame's measurement; return the output of this frame (angle, valid,
        flags): the measurement ``latency_frames`` earlier, filtered (nothing valid until
        then)."""
        self._queue.append((np.asarray(angle_rad, np.float64), np.asarray(valid, bool),
                            np.asarray(flags, np.uint8)))
        if len(self._queue) < self._queue.maxlen:
            return np.full(2, np.nan), np.zeros(2, bool), np.full(2, NO_SUN, np.uint8)
        x, ok, f = self._queue[0]
        restart = ~ok | ~np.isfinite(self._y)
        self._y = np.where(ok, np.where(restart, x, self._y + self.alpha * (x - self._y)),
                           np.nan)
        return self._y.copy(), ok, f

