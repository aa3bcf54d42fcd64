"""Design-search files: parameters with bounds, objectives, constraints, a budget.

A study TOML file (the format is docs/optimize.md)::

    base = "feng1987_mono"       # as a trade study's: a preset or a scene file
    seed = 0                     # keys the sampler's draws (one SeedSequence per batch)
    sampler = "tpe"              # or "nsga2"
    [parameters]                 # dotted keys -> bounds or choices
    "ccd.pitch_um" = { low = 15.0, high = 45.0 }         # a float
    "ccd.n_pixels" = { low = 100, high = 300 }           # an integer (both bounds ints)
    "lens.focal_length_mm" = { low = 50.0, high = 200.0, log = true }
    "estimator.name" = { choices = ["centroid", "windowed"] }
    [[objectives]]
    figure = "head_length_mm"    # a trade figure or a derived one (:data:`DERIVED`)
    direction = "minimize"
    [[constraints]]
    figure = "calibrated_max_error_arcsec"
    max = 2.0
    [budget]
    trials = 200                 # analytic trials in all (a rerun continues the study)
    [promote]
    count = 8                    # trials rendered (the deterministic renderer)
    [settings]                   # each point's computation: the trade's Settings

The keys of ``[parameters]`` and ``[fixed]`` are those of a trade study (scene,
``estimator.`` and ``lab.`` keys, checked by :func:`validation.trade_schema.check_key`);
each bound is validated as a scene value before any work starts. Every failure is a
:class:`validation.trade_schema.StudyError` with one line naming the field.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from scenes.load import SceneError, _one_line, load_scene, resolve_base, scene_inputs
from scenes.schema import Scene
from validation.trade import FIGURES
from validation.trade_schema import (
    Point,
    Settings,
    StudyError,
    _flatten,
    check_key,
    make_point,
    read_study_toml,
)

SAMPLERS = ("tpe", "nsga2")
#: Figures computed from the scene alone, beside the trade's.
DERIVED = ("head_length_mm",)
OBJECTIVE_FIGURES = (*FIGURES, *DERIVED)
#: What an analytic batch asks of the sampler at once (and NSGA-II's population).
DEFAULT_BATCH = 8


def head_length_mm(scene: Scene) -> float:
    """The optical track of the head (mm): lens vertex to CCD.

    Notes
    -----
    L = t_c + d, the lens's centre thickness t_c plus its flat face to the CCD, d
    (``Scene.ccd_distance_mm``: the scene's focus rule, defocus and window included). The
    housing's walls and the CCD's package add to it alike for every design.
    """
    return scene.lens.center_thickness_mm + scene.ccd_distance_mm


def derived_figures(scene: Scene) -> dict[str, float]:
    """The :data:`DERIVED` figures of a scene."""
    return {"head_length_mm": head_length_mm(scene)}


class Parameter(BaseModel):
    """One searched key: ``low``/``high`` (``log``, ``step``) or ``choices``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = Field(None, gt=0)
    choices: list[Any] | None = None

    @model_validator(mode="after")
    def _shape(self) -> Parameter:
        if self.choices is not None:
            if self.low is not None or self.high is not None:
                raise ValueError("give either choices or low and high, not both")
            if not self.choices:
                raise ValueError("choices: empty (nothing to choose from)")
            if len({json.dumps(c, sort_keys=True, default=str) for c in self.choices}) \
                    < len(self.choices):
                raise ValueError("choices: a value is repeated")
            return self
        if self.low is None or self.high is None:
            raise ValueError("needs low and high (or choices)")
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError("low and high must be finite")
        if self.low >= self.high:
            raise ValueError(f"empty bounds (low {self.low} >= high {self.high})")
        if self.log and self.low <= 0:
            raise ValueError(f"log: low {self.low} must be > 0")
        if self.log and self.step is not None:
            raise ValueError("log and step cannot go together")
        return self

    @property
    def kind(self) -> Literal["float", "int", "categorical"]:
        """``categorical`` with choices, ``int`` when both bounds are integers."""
        if self.choices is not None:
            return "categorical"
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (self.low, self.high))
        return "int" if ints else "float"


class Objective(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    figure: str
    direction: Literal["minimize", "maximize"] = "minimize"


class Constraint(BaseModel):
    """``min <= figure <= max`` (either bound may be left out, not both)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    figure: str
    min: float | None = None
    max: float | None = None

    @model_validator(mode="after")
    def _bounded(self) -> Constraint:
        if self.min is None and self.max is None:
            raise ValueError("needs min or max")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ValueError(f"infeasible (min {self.min} > max {self.max})")
        return self


class Budget(BaseModel):
    """``trials``: analytic trials in the study (all runs together); ``timeout_s``: this
    run stops asking for new batches after this long (0: no limit); ``batch``: trials
    asked at once (the results do not depend on the worker count, only on this)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    trials: int = Field(100, ge=1, le=100_000)
    timeout_s: float = Field(0.0, ge=0)
    batch: int = Field(DEFAULT_BATCH, ge=1, le=1000)


class Promote(BaseModel):
    """``count``: the most promising analytic trials rendered (0: none); ``spacing``: a
    trial closer than this to one already chosen (the RMS over the parameters of their
    differences as fractions of each range) is chosen only when no other is left (0: no
    spacing)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    count: int = Field(8, ge=0, le=10_000)
    spacing: float = Field(0.1, ge=0, le=1)


class OptimizeStudy(BaseModel):
    """A validated design-search file, values as read."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    base: str = "feng1987"
    description: str = ""
    seed: int = Field(0, ge=0, lt=2**63)
    sampler: Literal["tpe", "nsga2"] = "tpe"
    fixed: dict[str, Any] = Field(default_factory=dict)
    parameters: dict[str, Parameter]
    objectives: list[Objective] = Field(min_length=1, max_length=4)
    constraints: list[Constraint] = Field(default_factory=list)
    budget: Budget = Budget()
    promote: Promote = Promote()
    settings: Settings = Settings()


@dataclass(frozen=True)
class OptimizePlan:
    """A study ready to run: its file, base scene and the identity of its search."""

    study: OptimizeStudy
    source: Path
    base: Scene
    fingerprint: str

    @property
    def keys(self) -> tuple[str, ...]:
        return tuple(self.study.parameters)

    def point(self, params: dict[str, Any], where: str) -> Point:
        """The design at ``params`` (with ``[fixed]``), validated: StudyError if refused."""
        return make_point(self.source, self.base, self.study.fixed, params, 0, 1,
                          role="trial", where=where)


def read_optimize_study(path: Path) -> OptimizeStudy:
    """Read and validate the file's structure (not yet its scenes)."""
    data = read_study_toml(path)
    if isinstance(data.get("fixed"), dict):
        data["fixed"] = _flatten(data["fixed"])
    if isinstance(data.get("parameters"), dict):
        data["parameters"] = _flatten_parameters(path, data["parameters"])
    try:
        return OptimizeStudy.model_validate(data)
    except ValidationError as exc:
        raise StudyError(f"{path}: {_one_line(exc)}") from exc


_PARAMETER_FIELDS = frozenset(Parameter.model_fields)


def _flatten_parameters(path: Path, table: dict, prefix: str = "") -> dict[str, Any]:
    """Nested tables down to the tables of a parameter (those whose keys are its fields)."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if not isinstance(value, dict):
            raise StudyError(f"{path}: parameters.{name}: expected a table "
                             f"{{ low = ..., high = ... }} or {{ choices = [...] }} "
                             f"(got {value!r})")
        if value and set(value) <= _PARAMETER_FIELDS:
            out[name] = value
        elif value and not set(value) & _PARAMETER_FIELDS:
            out |= _flatten_parameters(path, value, f"{name}.")
        else:
            raise StudyError(f"{path}: parameters.{name}: unknown field "
                             f"{sorted(set(value) - _PARAMETER_FIELDS) or '(empty table)'} "
                             f"(fields: {', '.join(sorted(_PARAMETER_FIELDS))})")
    return out


def plan_optimize(path: Path | str) -> OptimizePlan:
    """Read a study file and check every key, objective, constraint and bound."""
    path = Path(path)
    study = read_optimize_study(path)
    if not study.parameters:
        raise StudyError(f"{path}: parameters: nothing to search (an empty table)")
    try:
        base = load_scene(resolve_base(study.base, path))
    except SceneError as exc:
        raise StudyError(str(exc)) from exc
    inputs = scene_inputs(base)
    for table, keys in (("fixed", study.fixed), ("parameters", study.parameters)):
        for key in keys:
            check_key(path, table, key, inputs)
    overlap = sorted(set(study.fixed) & set(study.parameters))
    if overlap:
        raise StudyError(f"{path}: fixed.{overlap[0]}: also in [parameters]")
    _check_figures(path, study)
    plan = OptimizePlan(study, path, base, fingerprint(study))
    for key, par in study.parameters.items():  # each bound a valid design on the base
        values = par.choices if par.kind == "categorical" else (par.low, par.high)
        for value in values:
            try:
                plan.point({key: value}, where=f"parameters.{key} = {value!r}")
            except StudyError as exc:
                raise StudyError(f"{path}: parameters.{key}: {value!r} is refused "
                                 f"({str(exc).split(': ', 2)[-1]})") from exc
    return plan


def _check_figures(path: Path, study: OptimizeStudy) -> None:
    known = ", ".join(OBJECTIVE_FIGURES)
    seen = set()
    for i, obj in enumerate(study.objectives):
        if obj.figure not in OBJECTIVE_FIGURES:
            raise StudyError(f"{path}: objectives[{i}].figure: {obj.figure!r} is not a "
                             f"figure (figures: {known})")
        if obj.figure in seen:
            raise StudyError(f"{path}: objectives[{i}].figure: {obj.figure!r} twice")
        seen.add(obj.figure)
    lows: dict[str, float] = {}
    highs: dict[str, float] = {}
    for i, con in enumerate(study.constraints):
        if con.figure not in OBJECTIVE_FIGURES:
            raise StudyError(f"{path}: constraints[{i}].figure: {con.figure!r} is not a "
                             f"figure (figures: {known})")
        if con.min is not None:
            lows[con.figure] = max(lows.get(con.figure, -math.inf), con.min)
        if con.max is not None:
            highs[con.figure] = min(highs.get(con.figure, math.inf), con.max)
        if lows.get(con.figure, -math.inf) > highs.get(con.figure, math.inf):
            raise StudyError(f"{path}: constraints[{i}]: infeasible ({con.figure} >= "
                             f"{lows[con.figure]} and <= {highs[con.figure]})")


def fingerprint(study: OptimizeStudy) -> str:
    """SHA-256 (hex) of what defines the search: everything but the budget and the
    promotion, which a rerun may extend."""
    data = study.model_dump(mode="json", exclude={"budget": {"trials", "timeout_s"},
                                                  "promote": True})
    blob = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()


def violations(figures: dict[str, float], constraints: list[Constraint]) -> list[float]:
    """One value per bound, <= 0 when met (Optuna's convention), relative to the bound.

    Notes
    -----
    For ``figure <= max``: (f - max) / max(|max|, 1); for ``figure >= min``:
    (min - f) / max(|min|, 1). An undefined figure (NaN) violates by +inf.
    """
    out = []
    for con in constraints:
        f = figures.get(con.figure, math.nan)
        for bound, sign in ((con.max, 1.0), (con.min, -1.0)):
            if bound is None:
                continue
            v = sign * (f - bound) / max(abs(bound), 1.0)
            out.append(math.inf if math.isnan(v) else v)
    return out
