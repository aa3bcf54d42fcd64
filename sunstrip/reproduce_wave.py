"""The report's diffraction entry: the LSF the frames were convolved with, and its check.

The renderer's line-spread function (:mod:`render.diffraction`) of the preset lens at
three field angles, its width, and the worst difference (of its peak) from hcipy's
Fraunhofer propagation of an independently traced and phased pupil
(:func:`validation.wave_optics.hcipy_lsf`).
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from render.diffraction import BINS_PER_PIXEL
from render.lens import lens_geometry
from render.sun import sun_frames
from render.tracer import StripTracer
from scenes.load import config_hash, replace
from scenes.schema import Scene
from scenes.units import ARCSEC
from sunstrip.datasets import DatasetError, atomic_write_json, read_json
from validation.wave_optics import fwhm, hcipy_lsf

#: Field angles (deg) of the LSF check: the axis and the two ends of the field.
FIELD_DEG = (-1.2, 0.0, 1.2)
#: Taps either side of the chief ray compared (+-405 um at 1/16 of a 27 um pixel).
HALF_TAPS = 240


def cached_diffraction_summary(scene: Scene, cache: Path) -> dict:
    """:func:`diffraction_summary`, computed once per config hash under ``cache`` (a warm
    ``reproduce`` builds no tracer)."""
    path = cache / f"diffraction-{config_hash(scene)[:12]}.json"
    try:
        return read_json(path)
    except DatasetError:         # none yet, or damaged: computed again
        pass
    out = diffraction_summary(scene)
    cache.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path, out)
    return out


def diffraction_summary(scene: Scene) -> dict:
    """``summary.json``'s ``diffraction``: whether the frames have it, the LSF's full width
    at half maximum on axis and across the field (arcsec of stage angle, at the scene's
    reference wavelength: a band's other samples scale with their wavelength), and the
    independent check."""
    if not scene.render.diffracts:
        return {"enabled": False}
    mono = replace(scene, {"spectrum.kind": "mono"}, source="diffraction check")
    tracer = StripTracer(mono)
    wave = tracer.image
    angles = np.deg2rad(FIELD_DEG)
    kernels = wave.kernels(sun_frames(angles))
    plate_um_per_arcsec = mono.lens.focal_length_mm * 1e3 * ARCSEC
    widths = [fwhm(k, wave.step_mm) * 1e3 / plate_um_per_arcsec for k in kernels]
    out = {"enabled": True, "wavelength_nm": mono.sun.wavelength_nm,
           "lsf_fwhm_arcsec": widths[FIELD_DEG.index(0.0)],
           "lsf_fwhm_by_field_arcsec": dict(zip(map(str, FIELD_DEG), widths, strict=True)),
           "bins_per_pixel": BINS_PER_PIXEL}
    try:
        package = f"hcipy {version('hcipy')}"
    except PackageNotFoundError:
        out["independent_check"] = {"package": None,
                                    "reason": "hcipy is not installed (pip install hcipy)"}
        return out
    geom = lens_geometry(mono)
    index = mono.operating_index_at(mono.sun.wavelength_nm)
    m = np.arange(-HALF_TAPS, HALF_TAPS + 1)
    worst = 0.0
    for angle, kernel in zip(angles, kernels, strict=True):
        ours = kernel[len(kernel) // 2 + m]
        theirs = hcipy_lsf(geom, index, float(angle), wave.wavelength_mm, m * wave.step_mm)
        worst = max(worst, float(np.abs(ours / ours.max() - theirs).max()))
    out["independent_check"] = {"package": package, "field_deg": list(FIELD_DEG),
                                "worst_difference_of_peak": worst}
    return out
