"""A Basilisk module flying a sunstrip error model (needs the ``[gnc]`` extra: ``bsk``).

:class:`SunstripFss` is a Python ``SysModel``. Each update it reads the spacecraft's
state (``SCStatesMsg``: position and attitude) and the Sun's (``SpicePlanetStateMsg``,
as ``spiceInterface`` or ``planetEphemeris`` write it), forms the Sun's unit vector in
the body frame, draws a measurement from :class:`~sunstrip.gnc.sensor.SunSensorModel`
with its own generator, passes it through the tracker's output stage (latency, filter)
and writes two messages:

* ``sunlineOutMsg`` (``NavAttMsg``): ``vehSunPntBdy``, the measured Sun direction in the
  body frame (both angles through the mounting), the zero vector when either axis is
  not valid or the sensor has one axis only (Basilisk's way of saying "no Sun", which
  its sun-pointing guidance understands); ``timeTag`` the exposure's time (s);
* ``fssOutMsg`` (``CSSArraySensorMsg``): the raw output, ``CosValue`` laid out as
  :data:`RAW_LAYOUT` (angles in rad, 0 where not valid; validity 0/1; flag bits),
  ``timeTag`` the exposure's time (s). Basilisk 2.12 has no fine-sun-sensor payload
  and a new payload needs a C++ build, so the raw record uses this existing generic
  time-tagged array of doubles.

Run the module's task at the model's update rate (``model.timing.update_rate_hz``) and
after the spacecraft's (a lower priority): one update is one frame.
"""

from __future__ import annotations

import numpy as np
from Basilisk.architecture import astroConstants, messaging, sysModel
from Basilisk.utilities import RigidBodyKinematics

from sunstrip.gnc.sensor import OutputStage, SunSensorModel

#: ``fssOutMsg.CosValue[i]``: what each of the first entries holds.
RAW_LAYOUT = ("angle_x_rad", "angle_y_rad", "valid_x", "valid_y", "flags_x", "flags_y")
AU_M = astroConstants.AU * 1000.0


def sun_in_body(sc_state, sun_state) -> tuple[np.ndarray, float]:
    """The Sun's unit vector in the body frame and its distance (AU) from Basilisk's
    spacecraft and Sun states (positions in the inertial frame N, m; attitude sigma_BN)."""
    r = np.asarray(sun_state.PositionVector, np.float64) - np.asarray(sc_state.r_BN_N)
    d = float(np.linalg.norm(r))
    c_bn = np.asarray(RigidBodyKinematics.MRP2C(list(sc_state.sigma_BN)))
    return c_bn @ (r / d), d / AU_M


def sunline_body(sensor: SunSensorModel, angle_rad: np.ndarray) -> np.ndarray:
    """The unit vector in B of the two measured angles (tan a_x = s_x / s_z, ...)."""
    s_s = np.array([np.tan(angle_rad[0]), np.tan(angle_rad[1]), 1.0])
    return sensor.dcm_sensor_from_body.T @ (s_s / np.linalg.norm(s_s))


class SunstripFss(sysModel.SysModel):
    """A fine sun sensor from a sunstrip error model.

    Parameters
    ----------
    model : error model path (or parsed model)
    seed : the measurement generator's seed (numpy SeedSequence entropy); ``Reset``
        restarts it
    mounting : body to sensor rotation (default the model's)
    """

    def __init__(self, model, seed: int, mounting=None):
        super().__init__()
        self.sensor = SunSensorModel(model, mounting)
        self.seed = int(seed)
        self.scStateInMsg = messaging.SCStatesMsgReader()
        self.sunInMsg = messaging.SpicePlanetStateMsgReader()
        self.sunlineOutMsg = messaging.NavAttMsg()
        self.fssOutMsg = messaging.CSSArraySensorMsg()
        self._rng = None
        self._stage = None

    def Reset(self, CurrentSimNanos):
        for name in ("scStateInMsg", "sunInMsg"):
            if not getattr(self, name).isLinked():
                self.bskLogger.error(f"SunstripFss.{name} is not linked")
        t = self.sensor.model.timing
        self._rng = np.random.default_rng(np.random.SeedSequence(self.seed))
        self._stage = OutputStage(t.latency_frames, t.filter_alpha)

    def UpdateState(self, CurrentSimNanos):
        s_b, distance_au = sun_in_body(self.scStateInMsg(), self.sunInMsg())
        m = self.sensor.measure(s_b[None], self._rng, distance_au=distance_au)
        angle, valid, flags = self._stage.push(m.angle_rad[0], m.valid[0], m.flags[0])
        t = self.sensor.model.timing
        stamp = CurrentSimNanos * 1e-9 - t.latency_s
        nav = messaging.NavAttMsgPayload()
        nav.timeTag = stamp
        if valid.all():
            nav.vehSunPntBdy = sunline_body(self.sensor, angle).tolist()
        self.sunlineOutMsg.write(nav, CurrentSimNanos, self.moduleID)
        raw = messaging.CSSArraySensorMsgPayload()
        values = list(raw.CosValue)
        values[:len(RAW_LAYOUT)] = [*np.where(valid, angle, 0.0), *valid.astype(float),
                                    *flags.astype(float)]
        raw.CosValue = values
        raw.timeTag = stamp
        self.fssOutMsg.write(raw, CurrentSimNanos, self.moduleID)


def attitude_towards_sun(angle_x_deg: float, angle_y_deg: float, sun_n: np.ndarray,
                         mounting: np.ndarray) -> np.ndarray:
    """sigma_BN (MRP) that puts the Sun (unit vector ``sun_n`` in N) at the given true
    angles in S, with S's y axis as near N's z axis as the geometry allows."""
    s_s = np.array([np.tan(np.deg2rad(angle_x_deg)), np.tan(np.deg2rad(angle_y_deg)), 1.0])
    s_s /= np.linalg.norm(s_s)
    # a frame T with the Sun on z: rows are T's axes in N
    z = sun_n / np.linalg.norm(sun_n)
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    c_tn = np.stack([x, np.cross(z, x), z])
    # the rotation R in S taking e_z to s_s (about e_z x s_s), so that C_SN = R C_TN
    axis = np.cross([0.0, 0.0, 1.0], s_s)
    angle = np.arcsin(min(1.0, np.linalg.norm(axis)))
    r = np.eye(3) if angle == 0 else _rotation(axis / np.linalg.norm(axis), angle)
    c_bn = mounting.T @ r @ c_tn
    return np.asarray(RigidBodyKinematics.C2MRP(c_bn))


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """The active rotation of vectors by ``angle`` about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def fly_tumble(model, *, steps: int, rate_deg_s: tuple[float, float, float],
               start_deg: tuple[float, float] = (0.0, 0.0), seed: int = 1) -> dict:
    """A spacecraft 1 AU from the Sun, tumbling freely (a spherical body) from an attitude
    that puts the Sun at ``start_deg`` in the sensor frame, with body rates
    ``rate_deg_s``; the sensor module runs each frame. Returns the recorded arrays.

    Returns
    -------
    dict of time_s (T,), sigma_BN (T, 3), r_BN_N (T, 3), sun_N (3,), raw (T, 6)
    (:data:`RAW_LAYOUT`), sunline_B (T, 3), time_tag_s (T,) and the module
    """
    from Basilisk.simulation import spacecraft
    from Basilisk.utilities import SimulationBaseClass, macros

    fss = SunstripFss(model, seed)
    period_ns = macros.sec2nano(fss.sensor.model.timing.frame_period_ms / 1000)
    sim = SimulationBaseClass.SimBaseClass()
    proc = sim.CreateNewProcess("dynamics")
    proc.addTask(sim.CreateNewTask("frame", period_ns))
    sc = spacecraft.Spacecraft()
    sc.ModelTag = "tumbler"
    sc.hub.mHub = 100.0
    sc.hub.IHubPntBc_B = (np.eye(3) * 10.0).tolist()
    sun_n = np.zeros(3)
    r0 = np.array([AU_M, 0.0, 0.0])
    sc.hub.r_CN_NInit = r0.reshape(3, 1).tolist()
    sc.hub.v_CN_NInit = [[0.0], [0.0], [0.0]]
    sigma0 = attitude_towards_sun(*start_deg, sun_n - r0, fss.sensor.dcm_sensor_from_body)
    sc.hub.sigma_BNInit = sigma0.reshape(3, 1).tolist()
    sc.hub.omega_BN_BInit = np.deg2rad(np.asarray(rate_deg_s, float)).reshape(3, 1).tolist()
    sun_msg = messaging.SpicePlanetStateMsg()
    sun_state = messaging.SpicePlanetStateMsgPayload()
    sun_state.PositionVector = sun_n.tolist()
    sun_state.PlanetName = "sun"
    sun_msg.write(sun_state)
    fss.scStateInMsg.subscribeTo(sc.scStateOutMsg)
    fss.sunInMsg.subscribeTo(sun_msg)
    sim.AddModelToTask("frame", sc, 20)
    sim.AddModelToTask("frame", fss, 10)
    records = [m.recorder() for m in (sc.scStateOutMsg, fss.fssOutMsg, fss.sunlineOutMsg)]
    for rec in records:
        sim.AddModelToTask("frame", rec, 5)
    sim.InitializeSimulation()
    sim.ConfigureStopTime(period_ns * (steps - 1))
    sim.ExecuteSimulation()
    state, raw, line = records
    return {"time_s": np.asarray(state.times()) * 1e-9, "sigma_BN": np.asarray(state.sigma_BN),
            "r_BN_N": np.asarray(state.r_BN_N), "sun_N": sun_n,
            "raw": np.asarray(raw.CosValue)[:, :len(RAW_LAYOUT)],
            "sunline_B": np.asarray(line.vehSunPntBdy), "time_tag_s": np.asarray(raw.timeTag),
            "module": fss}
