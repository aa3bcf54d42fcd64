"""The built-in presets' names, without loading the schema (the CLI's help lists them)."""

from __future__ import annotations

from pathlib import Path

PRESET_DIR = Path(__file__).resolve().parent
DEFAULT_PRESET = "feng1987"


def presets() -> list[str]:
    """Names of the built-in presets (TOML files shipped in ``scenes/``)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))
