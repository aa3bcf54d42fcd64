"""The error model's JSON: typed records, their JSON Schema, one-line errors.

An error model (:data:`FORMAT`) describes a sun sensor the way an attitude simulator uses
it: per measured axis, the bias left after calibration and the random sigma, tabulated
against the true angles (and the solar distance where the data has several), the
validity of each table node (the dataset's strip flags), the field, the quantisation,
and the tracker's update rate and latency, with the hashes of what it was made from.
Angles are degrees and errors arcseconds in the file (radians inside the code).

``model.schema.json`` beside this module is :func:`json_schema` written out (a test
keeps the two equal); :func:`parse_model` checks the structure with the same records
and then the consistency the schema cannot express (table shapes, increasing nodes).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from sunstrip.datasets.files import DatasetError, read_json

FORMAT = "sunstrip.error_model/2"
SCHEMA_PATH = Path(__file__).with_name("model.schema.json")
#: The sensor frame S of the model, in words (also written into every model).
FRAME_NOTE = ("S: z the boresight; angle_x = atan2(s_x, s_z), angle_y = atan2(s_y, s_z) of "
              "the Sun's unit vector s in S (42's H and V angles with a Z_AXIS boresight); "
              "S is the head frame of render/sun.py turned 180 deg about z, so angle_x is "
              "the dataset's stage angle and angle_y its cross angle")

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Finite], Field(min_length=3, max_length=3)]


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class Mounting(_Record):
    """The sensor's mounting: the rotation from the body frame B to the sensor frame S."""

    dcm_sensor_from_body: Annotated[list[Vec3], Field(min_length=3, max_length=3)] = Field(
        description="C with s_S = C s_B (a proper rotation)")
    euler_deg: Vec3 = Field(description="the same rotation as 42's angles (A2C)")
    euler_seq: int = Field(description="42's Euler sequence, e.g. 123")

    @model_validator(mode="after")
    def _proper(self) -> Mounting:
        c = np.asarray(self.dcm_sensor_from_body)
        if not np.allclose(c @ c.T, np.eye(3), atol=1e-9) or np.linalg.det(c) < 0:
            raise ValueError("dcm_sensor_from_body: not a proper rotation (orthonormal, "
                             "determinant +1)")
        return self


class Grid(_Record):
    """The nodes of every table: the sensors, the temperature, the solar distance, the
    true angles in S."""

    sensor_seeds: list[Annotated[int, Field(ge=0)]] = Field(
        min_length=1, description="the sensor realizations (their PRNU / dark-signal "
        "seeds): a table's first index")
    temperature_c: list[Finite] = Field(min_length=1, description="increasing")
    distance_au: list[Finite] = Field(min_length=1, description="increasing")
    angle_y_deg: list[Finite] = Field(min_length=1, description="increasing; [0] for one "
                                      "axis (the cross angle was not varied)")
    angle_x_deg: list[Finite] = Field(min_length=2, description="increasing")


class Sigma(_Record):
    """The random sigma of an axis, constant over bins of its own measured angle."""

    edges_deg: list[Finite] = Field(min_length=2, description="bin edges, increasing")
    sigma_arcsec: list[list[list[Finite | None]]] = Field(
        description="[temperature][distance][bin], pooled over the sensors; null: no "
        "valid strips there")
    dof: list[list[list[int]]] = Field(description="[temperature][distance][bin] degrees "
                                       "of freedom of the pooled scatter (sum over nodes "
                                       "and sensors of valid realizations - 1)")


class BiasModel(_Record):
    """How the bias is carried between the nodes (:mod:`sunstrip.gnc.bias`)."""

    interpolation: Literal["linear", "cubic"] = Field(
        description="of the rest along the axis's own angle, over runs of one node class")
    harmonics: int = Field(ge=0, le=8, description="pixel-phase harmonics (0: none)")
    knot_spacing_deg: Finite | None = Field(description="of the hats modulating them "
                                            "(null: one span over the field)")
    pixels_per_tan: Finite = Field(gt=0, description="P in phi = P tan a: f / pitch")
    knots_deg: list[Finite] = Field(min_length=2, description="the hats' knots, increasing")
    coefficients: list[list[list[list[list[list[Finite]]]]]] | None = Field(
        description="[sensor][temperature][distance][line][knot][term] (term: 1, cos, sin "
        "of each harmonic); a line is a node of the other angle; null without harmonics")


class Axis(_Record):
    """One measured angle."""

    bias_arcsec: list[list[list[list[list[Finite | None]]]]] = Field(
        description="[sensor][temperature][distance][angle_y node][angle_x node] mean "
        "calibrated error of the valid realizations; null where the node is not valid")
    flags: list[list[list[list[list[Annotated[int, Field(ge=0, lt=256)]]]]]] = Field(
        description="[sensor][temperature][distance][angle_y node][angle_x node] "
        "strip-flag bits set in most realizations (1 no Sun, 2 truncated, 4 saturated, 8 "
        "non-finite)")
    bias_model: BiasModel
    sigma: Sigma
    field_deg: list[Finite] = Field(min_length=2, max_length=2, description="the range of "
                                    "this axis's angle with valid nodes (reference distance, "
                                    "the other angle's node nearest 0)")
    truncated_deg: list[list[Finite]] = Field(description="intervals of this axis's angle "
                                              "where the image is truncated (same row)")
    noise_equivalent_angle_arcsec: Finite = Field(ge=0, description="sigma pooled over the "
                                                  "field at the reference distance and "
                                                  "temperature")
    quantisation_arcsec: Finite = Field(ge=0, description="LSB of the output angle; 0: "
                                        "not quantised")


class Timing(_Record):
    """The tracker's output timing: one exposure per frame."""

    exposure_time_ms: Finite = Field(gt=0)
    frame_period_ms: Finite = Field(gt=0)
    update_rate_hz: Finite = Field(gt=0)
    latency_frames: int = Field(ge=0, description="frames between the exposure and its "
                                "output (1: read out and reduced during the next frame)")
    latency_s: Finite = Field(ge=0)
    filter_alpha: Finite = Field(gt=0, le=1, description="gain of the tracker's output "
                                 "filter y_k = y_(k-1) + a (x_k - y_(k-1)); 1: none")
    filter_lag_frames: Finite = Field(ge=0, description="(1 - a) / a: the filter's lag "
                                      "behind a constant rate")


class Calibration(_Record):
    """A calibration the model applied."""

    channel: Literal["x", "y"]
    estimator: str
    field: str
    config_hash: str | None
    sha256: str | None = Field(description="of the calibration file; null: fitted here")


class Provenance(_Record):
    """What the model was made from."""

    source: Literal["dataset", "reproduce"]
    path: str
    scene: str
    config_hash: str
    detector_hash: str
    realizations: int = Field(ge=2)
    noise_seed: int = Field(ge=0)
    calibrations: list[Calibration]
    sunstrip_version: str
    created_utc: str


class Score(_Record):
    """The model against strips it was not made from: z = (error - bias) / sigma."""

    strips: int = Field(ge=0, description="valid strips scored")
    mean_z: Finite | None
    std_z: Finite | None
    beyond_1_sigma: Finite | None = Field(description="fraction of |z| > 1")
    beyond_2_sigma: Finite | None
    beyond_3_sigma: Finite | None
    bias_correlation: Finite | None = Field(description="of the model's bias with the "
                                            "strips' mean error per angle")
    passed: bool

    @model_validator(mode="after")
    def _scored(self) -> Score:
        figures = (self.mean_z, self.std_z, self.beyond_1_sigma, self.beyond_2_sigma,
                   self.beyond_3_sigma)
        if self.strips and any(f is None for f in figures):
            raise ValueError("strips scored, but mean_z, std_z or a beyond_* fraction null")
        return self


class VariantScore(_Record):
    """One bias variant's score on the selection half of the held-out angles."""

    name: str
    shortfall: Finite | None = Field(description="how far it misses the criteria (0: "
                                     "passes); null: the nodes do not resolve the variant")
    axes: dict[Literal["x", "y"], Score] | None


class HeldOutScore(_Record):
    """The chosen variant's score on one held-out sweep."""

    label: str
    axes: dict[Literal["x", "y"], Score]


class Validation(_Record):
    """The held-out score, and how the bias variant was chosen."""

    source: Literal["test", "split"] = Field(description="test: an independent sweep "
                                             "(--test); split: the source's own nodes, "
                                             "every other one held out")
    path: str | None
    node_spacing_deg: Finite = Field(description="the model's largest step between "
                                     "adjacent valid nodes of its own angle")
    node_spacing_pixels: Finite = Field(description="the same in pixels")
    criteria: dict[str, Finite] = Field(description="|mean z|, std z range, fraction "
                                        "beyond 3 sigma")
    variants: list[VariantScore] = Field(description="each variant's score on the "
                                         "selection half of the held-out angles")
    chosen: str
    axes: dict[Literal["x", "y"], Score] = Field(description="the chosen variant on the "
                                                 "scoring half (angles not used to choose)")
    held_out: list[HeldOutScore] = Field(description="the same per held-out sweep "
                                         "(label, axes)")
    passed: bool
    forced: bool = Field(description="written although it failed (--force)")


class ErrorModel(_Record):
    """An error model file (``"format": "sunstrip.error_model/2"``)."""

    format: Literal["sunstrip.error_model/2"]
    frame: str
    axes_measured: list[Literal["x", "y"]] = Field(min_length=1, max_length=2)
    mounting: Mounting
    cross_field_deg: Annotated[list[Finite], Field(min_length=2, max_length=2)] | None = Field(
        description="one axis: the range of angle_y over which the x table is assumed to "
        "hold (not in the data); null for two axes")
    grid: Grid
    reference_distance_au: Finite = Field(gt=0)
    reference_temperature_c: Finite = Field(description="the temperature of the field, "
                                            "the NEA and 42's block")
    axes: dict[Literal["x", "y"], Axis]
    timing: Timing
    conditions: dict[str, list[Finite]] = Field(description="per distance node: "
                                                "peak_snr, semidiameter_arcsec")
    provenance: Provenance
    validation: Validation | None = Field(description="null: not scored (--force "
                                          "without held-out strips)")
    notes: list[str]

    @model_validator(mode="after")
    def _consistent(self) -> ErrorModel:
        g = self.grid
        for name in ("angle_x_deg", "angle_y_deg", "distance_au", "temperature_c"):
            if np.any(np.diff(getattr(g, name)) <= 0):
                raise ValueError(f"grid.{name}: not increasing")
        if sorted(self.axes) != sorted(self.axes_measured):
            raise ValueError(f"axes: {sorted(self.axes)}, axes_measured "
                             f"{self.axes_measured}")
        if (self.cross_field_deg is None) != (len(self.axes_measured) == 2):
            raise ValueError("cross_field_deg: give it for one axis (only)")
        shape = (len(g.sensor_seeds), len(g.temperature_c), len(g.distance_au),
                 len(g.angle_y_deg), len(g.angle_x_deg))
        for name, axis in self.axes.items():
            for key in ("bias_arcsec", "flags"):
                got = np.shape(np.asarray(getattr(axis, key), dtype=object))
                if got != shape:
                    raise ValueError(f"axes.{name}.{key}: shape {got}, the grid's {shape}")
            _check_bias_model(name, axis.bias_model, shape)
            s = axis.sigma
            bins = (len(g.temperature_c), len(g.distance_au), len(s.edges_deg) - 1)
            for key in ("sigma_arcsec", "dof"):
                got = np.shape(np.asarray(getattr(s, key), dtype=object))
                if got != bins:
                    raise ValueError(f"axes.{name}.sigma.{key}: shape {got}, not {bins}")
            if np.any(np.diff(s.edges_deg) <= 0):
                raise ValueError(f"axes.{name}.sigma.edges_deg: not increasing")
        for key, values in self.conditions.items():
            if len(values) != len(g.distance_au):
                raise ValueError(f"conditions.{key}: {len(values)} values for "
                                 f"{len(g.distance_au)} distances")
        return self

    @property
    def sensors(self) -> int:
        """The number of sensor realizations."""
        return len(self.grid.sensor_seeds)

    def to_dict(self) -> dict[str, Any]:
        """The model as written (JSON types)."""
        return self.model_dump(mode="json")


def _check_bias_model(name: str, b: BiasModel, shape: tuple[int, ...]) -> None:
    """The harmonic coefficients' shape: (sensor, temperature, distance, line, knot, term)."""
    where = f"axes.{name}.bias_model"
    if np.any(np.diff(b.knots_deg) <= 0):
        raise ValueError(f"{where}.knots_deg: not increasing")
    if (b.coefficients is None) != (b.harmonics == 0):
        raise ValueError(f"{where}.coefficients: give them with harmonics (only)")
    if b.coefficients is None:
        return
    lines = shape[3] if name == "x" else shape[4]
    want = (*shape[:3], lines, len(b.knots_deg), 1 + 2 * b.harmonics)
    got = np.shape(np.asarray(b.coefficients, dtype=np.float64))
    if got != want:
        raise ValueError(f"{where}.coefficients: shape {got}, not {want}")


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of an error model file."""
    schema = ErrorModel.model_json_schema()
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema}


def schema_text() -> str:
    """:func:`json_schema` as the text of ``model.schema.json``."""
    return json.dumps(json_schema(), indent=2, sort_keys=True) + "\n"


def _one_line(exc: ValidationError) -> str:
    first = exc.errors(include_url=False)[0]
    loc = ".".join(str(p) for p in first["loc"]) or "model"
    msg = first["msg"].removeprefix("Value error, ")
    if first["type"] == "missing":
        return f"{loc}: required key is missing"
    if first["type"] == "extra_forbidden":
        return f"{loc}: unknown key"
    return msg if not first["loc"] else f"{loc}: {msg}"


def parse_model(data: Any, source: str | Path = "model") -> ErrorModel:
    """Validate an error model's content; DatasetError with one line naming the field."""
    if not isinstance(data, dict):
        kind = "null" if data is None else type(data).__name__
        raise DatasetError(f"{source}: not an error model (a JSON {kind}, not an object)")
    if data.get("format") != FORMAT:
        raise DatasetError(f"{source}: format: expected {FORMAT!r}, got "
                           f"{data.get('format')!r}")
    try:
        return ErrorModel.model_validate(data)
    except ValidationError as exc:
        raise DatasetError(f"{source}: {_one_line(exc)}") from exc


def load_model(path: str | Path) -> ErrorModel:
    """Read and validate an error model file."""
    return parse_model(read_json(Path(path)), path)
