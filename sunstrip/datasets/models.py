"""The typed records of a run directory: the render's manifest and the exposure record.

``manifest.json`` is a :class:`Manifest`, written by render alone; the exposure record
(:class:`Exposure`) is the attributes of ``exposed.zarr``, written by expose alone, so no
job patches another's file. The manifest carries :data:`SCHEMA_VERSION`, the exposure
record :data:`EXPOSURE_SCHEMA_VERSION` (its store's layout); both are validated whole on
open (strict types, counts that agree with each other and with the scene, hashes that
match what they hash): a malformed or foreign file gives one line naming the file and the
field. A manifest of the layout before schema versions (``exposed.exr`` beside it) is
read as this version less its old ``exposure`` entry (see :func:`parse_manifest`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    StringConstraints,
    ValidationError,
    model_validator,
)

from detector.noise import FRAME_BLOCK
from scenes.load import SceneError, _one_line, config_hash, detector_hash, scene_from_resolved
from scenes.schema import Detector, Scene
from sunstrip.datasets.files import DatasetError

SCHEMA_VERSION = 2
"""Version of the run-directory layout: 2 = manifest.json, frames.exr, exposed.zarr."""
EXPOSURE_SCHEMA_VERSION = 3
"""Version of the exposure record and of exposed.zarr's layout: 3 = index coordinates on
every dimension and names without units (:mod:`~sunstrip.datasets.exposure_layout`); 2,
the layout before (angles named ``stage_angle_deg``), is still read."""
EXPOSURE_SCHEMAS_READ = (2, EXPOSURE_SCHEMA_VERSION)

Sha256 = Annotated[str, StringConstraints(pattern=r"^[0-9a-f]{64}$")]
Crc32 = Annotated[int, Field(ge=0, lt=2**32)]
IRRADIANCE_UNITS = "W m^-2 nm^-1"
#: Channel names of frames.exr (irradiance) and of exposed.zarr (dn, flags) per CCD channel.
CHANNEL_SUFFIX = {"x": "", "y": "_y"}


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)


class RenderVersions(_Record):
    """Versions of what made the frames."""

    sunstrip: str
    mitsuba: str
    drjit: str
    numpy: str
    python: str


class Manifest(_Record):
    """``manifest.json``: the resolved scene, the truth angles, provenance, timings."""

    schema_version: Literal[2]
    kind: Literal["sunstrip.render"]
    config_hash: Sha256
    scene: dict[str, Any]
    stage_angle_deg: list[float]
    cross_angle_deg: list[float]
    n_frames: int = Field(ge=1)
    n_pixels: int = Field(ge=1)
    samples_per_pixel: int = Field(ge=1)
    paths_per_frame: int = Field(ge=1)
    seed: int = Field(ge=0)
    channels: dict[str, str]
    units_note: str
    variant: str
    versions: RenderVersions
    wall_time_s: float = Field(ge=0)
    created_utc: str
    frames_crc32: Crc32 | None = Field(None, description="CRC-32 of frames.exr; None only "
                                       "while a layout-1 manifest is parsed (refused else)")
    non_finite_pixels: int = Field(0, ge=0, description="NaN or infinite irradiance values")

    _scene: Scene = PrivateAttr()

    @model_validator(mode="after")
    def _consistent(self) -> Manifest:
        try:
            scene = scene_from_resolved(self.scene, source="scene")
        except SceneError as exc:
            cause = exc.__cause__
            if isinstance(cause, ValidationError) and any(  # keys this version does not know
                    e["type"] in ("missing", "extra_forbidden") for e in cause.errors()):
                raise ValueError(f"made by an older sunstrip ({self.versions.sunstrip}; its "
                                 f"{exc}): render it again") from exc
            raise ValueError(str(exc)) from exc
        if config_hash(scene) != self.config_hash:
            raise ValueError("config_hash: does not match the manifest's scene")
        if self.n_frames != scene.sweep.n_frames or self.n_pixels != scene.ccd.n_pixels:
            raise ValueError(f"n_frames: {self.n_frames} frames x {self.n_pixels} pixels, the "
                             f"scene has {scene.sweep.n_frames} x {scene.ccd.n_pixels}")
        stage, cross = scene.sweep.grid_rad()
        for name, truth in (("stage_angle_deg", stage), ("cross_angle_deg", cross)):
            got = getattr(self, name)
            if len(got) != self.n_frames:
                raise ValueError(f"{name}: {len(got)} angles for {self.n_frames} frames")
            if not np.allclose(got, np.rad2deg(truth), rtol=0, atol=1e-9):
                raise ValueError(f"{name}: not the scene's sweep")
        if sorted(self.channels) != sorted(irradiance_channels(scene)):
            raise ValueError(f"channels: {sorted(self.channels)}, the scene's CCD has "
                             f"{irradiance_channels(scene)}")
        self._scene = scene
        return self

    @property
    def resolved_scene(self) -> Scene:
        """The manifest's scene, validated."""
        return self._scene

    def to_dict(self) -> dict[str, Any]:
        """The manifest as written (JSON types)."""
        return self.model_dump(mode="json")


class ExposureVersions(_Record):
    """Versions of what made and stored the exposure."""

    sunstrip: str
    numpy: str
    xarray: str
    zarr: str
    numcodecs: str


class Exposure(_Record):
    """The exposure record: the attributes of ``exposed.zarr``."""

    schema_version: Literal[EXPOSURE_SCHEMAS_READ]
    kind: Literal["sunstrip.exposure"]
    config_hash: Sha256
    frames_crc32: Crc32
    detector: dict[str, Any]
    detector_hash: Sha256
    noise_seed: int = Field(ge=0)
    realizations: int = Field(ge=1)
    frame_block: Literal[FRAME_BLOCK]
    chunk_frames: int = Field(ge=1)
    n_frames: int = Field(ge=1)
    n_pixels: int = Field(ge=1)
    channels: list[Literal["x", "y"]] = Field(min_length=1, max_length=2)
    dn_dtype: Literal["uint16", "uint32"]
    codec: str
    electrons_per_dn: float = Field(gt=0)
    flag_bits: dict[str, int]
    units: dict[str, str]
    durable: bool
    versions: ExposureVersions
    wall_time_s: float = Field(ge=0)
    strips_per_s: float = Field(ge=0)
    created_utc: str

    _detector: Detector = PrivateAttr()

    @model_validator(mode="after")
    def _consistent(self) -> Exposure:
        try:
            detector = Detector.model_validate(self.detector)
        except ValidationError as exc:
            raise ValueError(f"detector.{_one_line(exc)}") from exc
        if detector_hash(detector) != self.detector_hash:
            raise ValueError("detector_hash: does not match the record's detector")
        if self.chunk_frames % self.frame_block:
            raise ValueError(f"chunk_frames: {self.chunk_frames} is not a multiple of the "
                             f"noise streams' frame block {self.frame_block}")
        if self.dn_dtype != dn_dtype(detector.adc_bits):
            raise ValueError(f"dn_dtype: {self.dn_dtype} for a {detector.adc_bits}-bit ADC")
        if self.channels not in (["x"], ["x", "y"]):
            raise ValueError(f"channels: {self.channels} is not [x] or [x, y]")
        self._detector = detector
        return self

    @property
    def resolved_detector(self) -> Detector:
        return self._detector

    def to_dict(self) -> dict[str, Any]:
        return self.model_dump(mode="json")


def dn_dtype(adc_bits: int) -> str:
    """The DN array's type: uint16, or uint32 only for an ADC of more than 16 bits."""
    return "uint16" if adc_bits <= 16 else "uint32"


def irradiance_channels(scene: Scene) -> list[str]:
    """frames.exr's channel names for the scene's CCD: irradiance (and irradiance_y)."""
    return [f"irradiance{CHANNEL_SUFFIX[c]}" for c in ccd_channels(scene)]


def ccd_channels(scene: Scene) -> list[str]:
    """["x"], or ["x", "y"] for a two-axis head."""
    return ["x", "y"] if scene.ccd.channels == "xy" else ["x"]


def _validate(model: type[_Record], data: Any, path: Path | str) -> Any:
    if not isinstance(data, dict):
        kind = "null" if data is None else type(data).__name__
        raise DatasetError(f"{path}: not a JSON object (a {kind})")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise DatasetError(f"{path}: {_one_line(exc)}") from exc


def parse_manifest(data: Any, path: Path | str) -> tuple[Manifest, bool]:
    """Validate a manifest's content; also say whether it was of the old layout.

    A manifest without ``schema_version`` whose ``kind`` is ``sunstrip.render`` is of the
    layout before version 2: its fields are the same but for the ``exposure`` it carried
    (the exposure now lives in exposed.zarr), so it is read as version 2 without it.
    """
    legacy = (isinstance(data, dict) and "schema_version" not in data
              and data.get("kind") == "sunstrip.render")
    if legacy:
        data = {k: v for k, v in data.items() if k != "exposure"} | {
            "schema_version": SCHEMA_VERSION}
    elif isinstance(data, dict) and data.get("schema_version") not in (None, SCHEMA_VERSION):
        raise DatasetError(f"{path}: schema_version: {data.get('schema_version')!r} is not "
                           f"{SCHEMA_VERSION} (written by another sunstrip version)")
    elif (isinstance(data, dict) and data.get("schema_version") == SCHEMA_VERSION
          and data.get("frames_crc32") is None):
        # a null (or left out) checksum must not turn the check of frames.exr off
        state = "null" if "frames_crc32" in data else "missing"
        raise DatasetError(f"{path}: frames_crc32: {state}; frames.exr cannot be checked "
                           "without it (render it again)")
    return _validate(Manifest, data, path), legacy


def parse_exposure(data: Any, path: Path | str) -> Exposure:
    """Validate an exposure record (exposed.zarr's attributes), of the current schema or
    the one before (:data:`EXPOSURE_SCHEMAS_READ`)."""
    if isinstance(data, dict) and data.get("schema_version") not in (None,
                                                                     *EXPOSURE_SCHEMAS_READ):
        raise DatasetError(f"{path}: schema_version: {data.get('schema_version')!r} is not "
                           f"{EXPOSURE_SCHEMA_VERSION} or {EXPOSURE_SCHEMAS_READ[0]} "
                           "(written by another sunstrip version)")
    return _validate(Exposure, data, path)
