"""Trade-study files: a base scene, the parameters to vary, how to combine them.

A study TOML file::

    base = "feng1987"            # a preset or a scene file (relative to the study file;
                                 # it may have a base of its own: docs/trades.md)
    combine = "product"          # or "zip": the i-th values of every list together
    [fixed]                      # optional: dotted keys set on every point
    "detector.noise_model" = "paper"
    [vary]                       # dotted keys -> lists of values
    "ccd.pitch_um" = [13.5, 27.0]
    "estimator.name" = ["centroid", "edge"]
    [settings]                   # optional: sizes of each point's computation
    sweep_count = 301

Keys are scene keys (``ccd.pitch_um``, ``lens.focal_length_mm``, ``detector.paper_delta``,
``sun.date``, ``spectrum.kind`` ...), study keys ``estimator.name``,
``estimator.threshold_fraction``, ``estimator.half_width_px``, ``estimator.fit_fraction``,
or lab keys: ``lab.`` and a scene key (``"lab.source.kind" = "collimator"``,
``"lab.source.profile" = ["uniform", "solar"]``, ``"lab.source.medium"`` ...). A point
with lab keys is calibrated on the lab (its scene with the lab keys applied) and tested on
its own scene, the flight: its calibrated figures are the calibration's transfer.
Every point's scene is validated here, before any work starts; every failure is a
:class:`StudyError` (a :class:`scenes.load.SceneError`) with a one-line message.
"""

from __future__ import annotations

import datetime
import hashlib
import itertools
import json
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from centroid.registry import EstimatorSpec
from scenes.load import SceneError, _one_line, load_scene, replace, resolve_base, scene_inputs
from scenes.schema import Scene

#: Bump when a point's computation changes, so old cache entries are not reused.
TRADE_VERSION = 2
ESTIMATOR_KEYS = ("name", "threshold_fraction", "half_width_px", "fit_fraction")
#: Scene sections a study may not vary: the study's settings own them.
RESERVED = ("sweep", "render", "name", "description")
MAX_POINTS = 100_000
#: What a ``lab.`` key may change: the source, the medium, the temperature of the lab.
LAB_SECTIONS = ("source.", "thermal.")
FIDELITIES = ("analytic", "render")


class StudyError(SceneError):
    """A study file that cannot be run; the message is one line."""


class Settings(BaseModel):
    """Sizes of one point's computation (the same for every point of a study).

    Attributes
    ----------
    sweep_count : angles of the calibration sweep (the test sweep has one fewer, between)
    field_fraction : the sweeps span +- this fraction of the point's half field
    sweep_spp, fixed_spp, s_curve_spp : render samples per pixel of the sweeps, of the
        fixed angles (random error, Cramer-Rao bound) and of the one-pixel S-curve
    realizations : noisy frames per fixed angle (random error)
    sweep_realizations : noisy frames per angle of the calibration and test sweeps
    segment_arcmin : calibration segment (the paper: 5')
    seed : render seed of the first sweep (the others use seed + 1 .. + 4)
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    sweep_count: int = Field(301, ge=21, le=100_001)
    field_fraction: float = Field(1.0, gt=0, le=1.5)
    sweep_spp: int = Field(64, ge=1, le=100_000)
    fixed_spp: int = Field(1024, ge=1, le=100_000)
    s_curve_spp: int = Field(1024, ge=1, le=100_000)
    realizations: int = Field(200, ge=10, le=100_000)
    sweep_realizations: int = Field(2, ge=2, le=1000)
    segment_arcmin: float = Field(5.0, gt=0, le=600)
    seed: int = Field(0, ge=0, lt=2**62)


class Study(BaseModel):
    """A validated study file (values as read, before the grid is built)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    base: str = "feng1987"
    description: str = ""
    combine: Literal["product", "zip"] = "product"
    fixed: dict[str, Any] = Field(default_factory=dict)
    vary: dict[str, list[Any]]
    settings: Settings = Settings()


@dataclass(frozen=True)
class Point:
    """One point of a study: its varied values, its scene and its estimator."""

    index: int
    params: dict[str, Any]
    scene: Scene
    spec: EstimatorSpec
    role: str = "grid"
    lab_scene: Scene | None = None   # the calibration's scene, when the study has lab keys


@dataclass(frozen=True)
class Plan:
    """A study ready to run: the grid points and the base design."""

    study: Study
    source: Path
    keys: tuple[str, ...]
    points: tuple[Point, ...]
    base_design: Point


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out |= _flatten(value, f"{name}.")
        else:
            out[name] = value
    return out


def _json_value(value: Any) -> Any:
    return value.isoformat() if isinstance(value, datetime.date) else value


def read_study_toml(path: Path) -> dict[str, Any]:
    """A study file's TOML (a trade's or a design search's), or one line naming it."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise StudyError(f"{path}: no such study file") from err
    except (OSError, UnicodeDecodeError) as exc:
        raise StudyError(f"{path}: cannot read ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: not valid TOML ({exc})") from exc


def read_study(path: Path) -> Study:
    """Read and validate the study file's structure (not yet its points)."""
    data = read_study_toml(path)
    for table in ("vary", "fixed"):
        if isinstance(data.get(table), dict):
            data[table] = _flatten(data[table])
    if "vary" in data and isinstance(data["vary"], dict):
        for key, values in data["vary"].items():
            if not isinstance(values, list):
                raise StudyError(f"{path}: vary.{key}: expected a list of values "
                                 f"(got {values!r})")
    try:
        return Study.model_validate(data)
    except ValidationError as exc:
        raise StudyError(f"{path}: {_one_line(exc)}") from exc


def check_key(path: Path, table: str, key: str, inputs: dict) -> None:
    """Refuse a key no scene, estimator or lab key names (one line naming ``table.key``)."""
    section, _, rest = key.partition(".")
    if section == "lab":
        if not rest.startswith(LAB_SECTIONS):
            raise StudyError(f"{path}: {table}.{key}: a lab key sets the lab's "
                             f"{' or '.join(s.rstrip('.') for s in LAB_SECTIONS)}")
        section, _, rest = rest.partition(".")
        key = f"{section}.{rest}"
    if section == "estimator":
        if rest not in ESTIMATOR_KEYS:
            raise StudyError(f"{path}: {table}.{key}: unknown key (estimator keys: "
                             f"{', '.join(ESTIMATOR_KEYS)})")
        return
    if section in RESERVED:
        raise StudyError(f"{path}: {table}.{key}: cannot be varied (the study's [settings] "
                         "set the sweeps and the render)")
    node: Any = inputs
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            raise StudyError(f"{path}: {table}.{key}: unknown key")
        node = node[part]
    if isinstance(node, dict):
        raise StudyError(f"{path}: {table}.{key}: a section, not a value")


def _combinations(path: Path, study: Study) -> list[dict[str, Any]]:
    vary = study.vary
    if not vary:
        raise StudyError(f"{path}: vary: no parameters to vary (an empty grid)")
    for key, values in vary.items():
        if not values:
            raise StudyError(f"{path}: vary.{key}: empty list of values (an empty grid)")
    keys = list(vary)
    if study.combine == "zip":
        lengths = {k: len(v) for k, v in vary.items()}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise StudyError(f"{path}: vary: combine = \"zip\" needs lists of equal length "
                             f"({shown})")
        rows = list(zip(*vary.values(), strict=True))
    else:
        total = 1
        for v in vary.values():
            total *= len(v)
        if total > MAX_POINTS:
            raise StudyError(f"{path}: vary: {total} points, more than {MAX_POINTS}")
        rows = list(itertools.product(*vary.values()))
    return [dict(zip(keys, row, strict=True)) for row in rows]


def _estimator(path: Path, values: dict[str, Any], where: str) -> EstimatorSpec:
    try:
        spec = EstimatorSpec(**values)
    except (TypeError, ValueError) as exc:
        raise StudyError(f"{path}: {where}: estimator.{exc}") from exc
    return spec


def _split(updates: dict[str, Any]) -> tuple[dict, dict, dict]:
    """(scene, estimator, lab) updates."""
    est = {k.partition(".")[2]: v for k, v in updates.items() if k.startswith("estimator.")}
    lab = {k.partition(".")[2]: v for k, v in updates.items() if k.startswith("lab.")}
    scene = {k: v for k, v in updates.items() if not k.startswith(("estimator.", "lab."))}
    return scene, est, lab


def make_point(path: Path, base: Scene, fixed: dict, params: dict, index: int, total: int,
               role: str = "grid", where: str | None = None) -> Point:
    """The point of ``base`` with ``fixed | params`` applied (scene, estimator and lab
    keys), validated: :class:`StudyError` naming the point (``where``, by default its
    place in the grid) when a value is refused."""
    where = where or (f"point {index + 1} of {total}" if role == "grid" else "the base design")
    scene_up, est_up, lab_up = _split(fixed | params)
    try:
        scene = replace(base, scene_up, source=f"{path} ({where})") if scene_up else base
        lab = replace(scene, lab_up, source=f"{path} ({where}, lab)") if lab_up else None
    except SceneError as exc:
        raise StudyError(str(exc)) from exc
    spec = _estimator(path, est_up, where)
    return Point(index, {k: _json_value(v) for k, v in params.items()}, scene, spec, role,
                 lab)


def plan_study(path: Path | str) -> Plan:
    """Read a study file and validate every point; raise :class:`StudyError` if any fails."""
    path = Path(path)
    study = read_study(path)
    try:  # a scene file beside the study (which may itself have a base), or a preset
        base = load_scene(resolve_base(study.base, path))
    except SceneError as exc:
        raise StudyError(str(exc)) from exc
    inputs = scene_inputs(base)
    for table, keys in (("fixed", study.fixed), ("vary", study.vary)):
        for key in keys:
            check_key(path, table, key, inputs)
    overlap = sorted(set(study.fixed) & set(study.vary))
    if overlap:
        raise StudyError(f"{path}: fixed.{overlap[0]}: also in [vary]")
    combos = _combinations(path, study)
    points = tuple(make_point(path, base, study.fixed, c, i, len(combos))
                   for i, c in enumerate(combos))
    reference = make_point(path, base, study.fixed, {}, -1, len(combos), role="base design")
    return Plan(study, path, tuple(study.vary), points, reference)


def point_hash(point: Point, fidelity: str, settings: Settings) -> str:
    """SHA-256 (hex) of everything that determines a point's figures."""
    if fidelity not in FIDELITIES:
        raise ValueError(f"fidelity {fidelity!r}: {' or '.join(FIDELITIES)}")
    data = {"scene": scene_inputs(point.scene), "estimator": point.spec.to_dict(),
            "fidelity": fidelity, "settings": settings.model_dump(mode="json"),
            "version": TRADE_VERSION}
    if point.lab_scene is not None:
        data["lab"] = scene_inputs(point.lab_scene)
    for part in ("scene", "lab"):
        for key in ("name", "description", "tolerances"):  # tolerances: not this point's
            data.get(part, {}).pop(key, None)
    blob = json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()
