"""Run directories made without a render: a scene, synthetic frames, a committed dataset."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from scenes.load import config_hash, load_scene, replace
from sunstrip.datasets import Dataset
from sunstrip.datasets.models import irradiance_channels
from sunstrip.render_job import render_manifest


def small_scene(count: int = 300, **updates):
    """The preset with ``count`` stage angles (and any dotted-key updates)."""
    return replace(load_scene("feng1987_mono"), {"sweep.count": count, "render.spp": 4} | updates)


def synthetic_frames(scene) -> dict[str, np.ndarray]:
    """A Gaussian band following the stage angle (and the cross angle for y), float32."""
    stage, cross = scene.sweep.grid_rad()
    n = scene.ccd.n_pixels
    px = np.arange(n)
    out = {}
    for name, angle in zip(irradiance_channels(scene), (stage, cross), strict=False):
        centre = (n - 1) / 2 + scene.lens.focal_length_mm * np.tan(angle) / (
            scene.ccd.pitch_um * 1e-3)
        out[name] = (20 * np.exp(-((px[None] - centre[:, None]) / 8.0) ** 2)).astype(np.float32)
    return out


def make_run(path: Path, scene=None, frames: dict | None = None) -> Path:
    """A committed run directory at ``path`` (frames.exr + manifest.json)."""
    scene = scene or small_scene()
    stage, cross = scene.sweep.grid_rad()
    h = config_hash(scene)
    with Dataset.for_render(path, h, force=True) as ds:
        ds.commit_render(frames or synthetic_frames(scene),
                         render_manifest(scene, h, stage, 0.5, cross))
    return path


def listing(directory: Path) -> dict[str, bytes]:
    """Every file under a directory (relative name -> bytes), the lock file left out."""
    return {p.relative_to(directory).as_posix(): p.read_bytes()
            for p in sorted(directory.rglob("*")) if p.is_file() and p.name != ".lock"}


@pytest.fixture
def runs():
    """The helpers above, for the tests (conftest modules are not importable)."""
    return SimpleNamespace(small_scene=small_scene, synthetic_frames=synthetic_frames,
                           make_run=make_run, listing=listing)
