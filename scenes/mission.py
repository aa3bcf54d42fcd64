"""A scene's ``[mission]`` section: the orbit, the epoch and duration, the attitude, the mounting.

The section sits beside the scene's own tables in the same TOML file; :func:`load_mission`
splits it off, so the scene validates (and hashes) as it always did and ``sunstrip
mission`` gets both. Geometry on these parameters is :mod:`scenes.orbit`'s.
"""

from __future__ import annotations

import datetime
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from scenes.frozen import Frozen as _Frozen
from scenes.load import SceneError, _one_line, resolve_path, scene_from_dict, scene_table
from scenes.schema import Scene

#: The Earth's equatorial radius (km), WGS-84: the occulting sphere's radius.
EARTH_RADIUS_KM = 6378.137


class Orbit(_Frozen):
    """A two-line element set (propagated by SGP4) or Keplerian elements (two-body).

    Keplerian elements are referred to the same frame as SGP4's output (TEME: the true
    equator and mean equinox of date), at the mission's epoch.
    """

    tle: tuple[str, str] | None = Field(None, strict=False, description="the two lines of "
                                         "a TLE")
    semi_major_axis_km: float | None = Field(None, gt=EARTH_RADIUS_KM, le=1e6)
    eccentricity: float = Field(0.0, ge=0, lt=0.9)
    inclination_deg: float = Field(0.0, ge=0, le=180)
    raan_deg: float = Field(0.0, ge=0, lt=360, description="right ascension of the node")
    arg_perigee_deg: float = Field(0.0, ge=0, lt=360)
    mean_anomaly_deg: float = Field(0.0, ge=0, lt=360, description="at the epoch")

    @model_validator(mode="after")
    def _one_kind(self) -> Orbit:
        if (self.tle is None) == (self.semi_major_axis_km is None):
            raise ValueError("mission.orbit: give either tle or semi_major_axis_km")
        if self.tle is not None:
            from sgp4.api import Satrec

            line1, line2 = self.tle
            for k, line in enumerate(self.tle, 1):
                if len(line) != 69 or line[0] != str(k) or not _checksum_ok(line):
                    raise ValueError(f"mission.orbit.tle: line {k} is not a TLE line "
                                     "(69 characters, its number first, a valid checksum)")
            sat = Satrec.twoline2rv(line1, line2)
            if sat.error:
                raise ValueError(f"mission.orbit.tle: SGP4 refuses it (error {sat.error})")
        elif self.semi_major_axis_km * (1 - self.eccentricity) <= EARTH_RADIUS_KM + 100:
            raise ValueError("mission.orbit.eccentricity: the perigee is below 100 km")
        return self


def _checksum_ok(line: str) -> bool:
    """A TLE line's modulo-10 checksum: its digits, and 1 for each minus sign."""
    total = sum(int(c) if c.isdigit() else c == "-" for c in line[:68])
    return line[68].isdigit() and total % 10 == int(line[68])


class Attitude(_Frozen):
    """How the body points.

    ``sun_pointing``: the Sun held at (``offset_deg``, ``cross_offset_deg``) in the head's
    frame, the head's y axis (the cylinder's) towards the orbit's normal. ``tumble``: the
    same attitude at the epoch, then a rotation at ``tumble_rate_deg_s`` about the head's
    axis ``tumble_axis`` (fixed in inertial space). ``nadir``: the body's z towards
    the Earth's centre, its y along the negative orbit normal; the head on it by
    ``[mission.mounting]``.
    """

    mode: Literal["sun_pointing", "tumble", "nadir"] = "sun_pointing"
    offset_deg: float = Field(0.0, ge=-89, le=89, description="the Sun's stage angle held")
    cross_offset_deg: float = Field(0.0, ge=-89, le=89)
    tumble_rate_deg_s: float = Field(0.05, gt=0, le=30)
    tumble_axis: tuple[float, float, float] = Field((0.0, 1.0, 0.0), strict=False)

    @model_validator(mode="after")
    def _axis(self) -> Attitude:
        if sum(c * c for c in self.tumble_axis) < 1e-12:
            raise ValueError("mission.attitude.tumble_axis: a zero vector")
        return self


class Mounting(_Frozen):
    """The head's frame on the body (nadir pointing): rotations about x, then y, then z."""

    roll_deg: float = Field(0.0, ge=-180, le=180)
    pitch_deg: float = Field(0.0, ge=-180, le=180)
    yaw_deg: float = Field(0.0, ge=-180, le=180)


class Mission(_Frozen):
    """The sensor's life in orbit: where, when, how it points, what is rendered."""

    orbit: Orbit
    epoch: datetime.datetime | None = Field(None, strict=False, description="UTC; default "
                                            "the TLE's epoch")
    duration_s: float = Field(86400.0, gt=0, le=30 * 86400)
    step_s: float = Field(10.0, ge=0.1, le=3600, description="the cadence")
    penumbra_step_s: float = Field(0.25, ge=0.01, le=60, description="the cadence through "
                                   "each eclipse's entry and exit")
    attitude: Attitude = Attitude()
    mounting: Mounting = Mounting()
    atmosphere_km: float = Field(0.0, ge=0, le=100, description="an opaque shell above the "
                                 "Earth's radius: the occulting limb's height")
    extinction_per_km: float = Field(0.0, ge=0, le=10, description="the atmosphere's "
                                     "extinction coefficient at the surface (1/km), "
                                     "falling off with extinction_scale_height_km; 0: "
                                     "off, the shell atmosphere_km alone")
    extinction_scale_height_km: float = Field(8.0, ge=1, le=100)
    max_cross_deg: float = Field(10.0, gt=0, le=60, description="the Sun counts as in the "
                                 "field within this cross angle")
    realizations: int = Field(1, ge=1, le=64, description="noisy exposures per step")
    noise_seed: int = Field(0, ge=0, lt=2**63)

    @model_validator(mode="after")
    def _epoch(self) -> Mission:
        if self.epoch is None and self.orbit.tle is None:
            raise ValueError("mission.epoch: required with Keplerian elements")
        if self.duration_s < self.step_s:
            raise ValueError("mission.duration_s: shorter than one step_s")
        return self

    @property
    def epoch_utc(self) -> datetime.datetime:
        """The epoch as an aware UTC datetime (the TLE's when none is given)."""
        if self.epoch is not None:
            e = self.epoch
            return e.replace(tzinfo=datetime.UTC) if e.tzinfo is None \
                else e.astimezone(datetime.UTC)
        from sgp4.api import Satrec

        sat = Satrec.twoline2rv(*self.orbit.tle)
        start = datetime.datetime(2000, 1, 1, 12, tzinfo=datetime.UTC)
        return start + datetime.timedelta(days=sat.jdsatepoch + sat.jdsatepochF - 2451545.0)


def mission_from_dict(data: dict[str, Any], source: str) -> Mission:
    """Validate a ``[mission]`` table, or raise SceneError naming ``mission.<field>``."""
    try:
        return Mission.model_validate(data)
    except ValidationError as exc:
        text = _one_line(exc, Mission)
        if not text.startswith("mission"):
            text = f"mission.{text}"
        raise SceneError(f"{source}: {text}") from exc


def load_mission(path: str | Path) -> tuple[Scene, Mission]:
    """A scene file with a ``[mission]`` section: the scene, and the mission.

    Raises
    ------
    SceneError
        One line naming the file and the key (``mission.orbit.tle``, ``lens.aperture_mm``).
    """
    where = resolve_path(path)
    table = scene_table(where)
    mission = table.pop("mission", None)
    if not isinstance(mission, dict):
        raise SceneError(f"{where}: mission: the scene has no [mission] section")
    scene = scene_from_dict(table, source=str(where))
    return scene, mission_from_dict(mission, str(where))
