"""Read scene TOML files and presets into validated :class:`scenes.schema.Scene` objects.

Every failure becomes a :class:`SceneError` whose message is one line naming the file,
the key and the reason.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from scenes.schema import Detector, Scene

PRESET_DIR = Path(__file__).resolve().parent
DEFAULT_PRESET = "feng1987"


class SceneError(ValueError):
    """A scene that cannot be used; the message is one line: ``source: key: reason``."""


def presets() -> list[str]:
    """Names of the built-in presets (TOML files shipped in ``scenes/``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def resolve_path(name_or_path: str | Path) -> Path:
    """A preset name (``feng1987``) or a path to a TOML file, as a path."""
    p = Path(name_or_path)
    if p.suffix != ".toml" and not p.exists() and (PRESET_DIR / f"{p.name}.toml").exists():
        return PRESET_DIR / f"{p.name}.toml"
    return p


def load_scene(name_or_path: str | Path = DEFAULT_PRESET) -> Scene:
    """Load and validate a scene from a preset name or a TOML path.

    Raises
    ------
    SceneError
        Missing or unreadable file, bad TOML, unknown key, wrong type or impossible value.
    """
    path = resolve_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise SceneError(f"{path}: no such scene file or preset "
                         f"(presets: {', '.join(presets())})") from err
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"{path}: cannot read ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: not valid TOML ({exc})") from exc
    return scene_from_dict(data, source=str(path))


def scene_from_dict(data: dict[str, Any], source: str = "<scene>") -> Scene:
    """Validate a nested dict (as read from TOML) into a Scene, or raise SceneError."""
    try:
        return Scene.model_validate(data)
    except ValidationError as exc:
        raise SceneError(f"{source}: {_one_line(exc)}") from exc


def scene_from_resolved(resolved: dict[str, Any], source: str = "<manifest>") -> Scene:
    """A Scene from a resolved dump (as in a manifest): computed fields are dropped."""
    return scene_from_dict(_drop_computed(Scene, resolved), source=source)


def _drop_computed(model, data: dict[str, Any]) -> dict[str, Any]:
    out = {}
    for key, value in data.items():
        if key in model.model_computed_fields:
            continue
        field = model.model_fields.get(key)
        sub = field.annotation if field else None
        nested = isinstance(value, dict) and isinstance(sub, type) and hasattr(sub, "model_fields")
        out[key] = _drop_computed(sub, value) if nested else value
    return out


def scene_inputs(scene: Scene) -> dict[str, Any]:
    """The scene's own keys (no computed fields), ready for :func:`scene_from_dict`."""
    return scene.model_dump(mode="json", exclude_computed_fields=True)


def replace(scene: Scene, updates: dict[str, Any], source: str = "<override>") -> Scene:
    """A validated copy with dotted keys replaced, e.g. ``{"render.spp": 64}``."""
    data = scene_inputs(scene)
    for dotted, value in updates.items():
        *parents, leaf = dotted.split(".")
        node = data
        for key in parents:
            node = node[key]
        node[leaf] = value
    return scene_from_dict(data, source=source)


def resolved_dict(scene: Scene) -> dict[str, Any]:
    """The full resolved configuration (inputs and computed fields), JSON-ready."""
    return scene.model_dump(mode="json")


def config_hash(scene: Scene) -> str:
    """SHA-256 (hex) of everything that determines the rendered (irradiance) frames.

    The name, the description, the detector and the tolerances (they describe a
    population of instruments, not this one) are left out, so renaming a scene or
    changing its detector keeps the render's cache.
    """
    data = scene_inputs(scene)
    for key in ("name", "description", "detector", "tolerances"):
        data.pop(key)
    return _hash(data)


def detector_hash(scene: Scene | Detector) -> str:
    """SHA-256 (hex) of the detector parameters (they determine the exposed frames), of a
    scene's detector or of a detector alone."""
    detector = scene.detector if isinstance(scene, Scene) else scene
    return _hash(detector.model_dump(mode="json", exclude_computed_fields=True))


def _hash(data: dict) -> str:
    blob = json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()


def _one_line(exc: ValidationError) -> str:
    errors = exc.errors(include_url=False)
    first = errors[0]
    loc = ".".join(str(p) for p in first["loc"])
    msg = first["msg"].removeprefix("Value error, ")
    if first["type"] == "extra_forbidden":
        text = f"{loc}: unknown key"
    elif first["type"] == "missing":
        text = f"{loc}: required key is missing"
    elif msg.split(":")[0].count(".") and " " not in msg.split(":")[0]:
        text = msg  # the validator already names its key
    else:
        got = first.get("input")
        shown = "" if isinstance(got, dict) else f" (got {got!r})"
        text = f"{loc}: {msg}{shown}" if loc else f"{msg}{shown}"
    more = len(errors) - 1
    return text + (f" (and {more} more problem{'s' * (more > 1)})" if more else "")
