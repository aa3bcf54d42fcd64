"""First-order optics at the operating point (medium, temperature), for the report's text.

Pure numpy; the renderer traces the same lens (:func:`render.lens.lens_geometry`).
"""

from __future__ import annotations

from scenes import optics
from scenes.schema import Scene


def focal_length_mm(scene: Scene) -> float:
    """Effective focal length at the operating point (mm): R' / (n_rel - 1)."""
    n = scene.operating_index_at(scene.sun.wavelength_nm)
    return scene.lens.radius_mm * scene.lens_scale / (n - 1)


def focus_error_um(scene: Scene) -> float:
    """CCD distance minus the exact-trace best focus at the operating point (um).

    Positive: the CCD lies beyond the focus. Zero (to the trace's precision) for a
    ``focus = "best"`` scene at its build point without ``ccd.defocus_um``.
    """
    s = scene.lens_scale
    lens = scene.lens
    focus = optics.best_focus_distance_mm(lens.radius_mm * s, lens.center_thickness_mm * s,
                                          lens.aperture_mm * s,
                                          scene.operating_index_at(scene.sun.wavelength_nm))
    return (scene.operating_ccd_distance_mm - focus) * 1e3


def plate_scale_change(scene: Scene) -> float:
    """Relative change of the image scale from the build point (dimensionless).

    Notes
    -----
    The chief ray through the stop at the curved vertex lands at x = (d + t / n) tan(a)
    (d the flat face to CCD distance, t the thickness, n the glass's relative index), so
    the scale is d + t / n: the housing's growth moves it, the lens's power hardly does.
    """
    lens, s = scene.lens, scene.lens_scale
    lam = scene.sun.wavelength_nm
    built = scene.ccd_distance_mm + lens.center_thickness_mm / lens.index_at(lam)
    now = scene.operating_ccd_distance_mm \
        + lens.center_thickness_mm * s / scene.operating_index_at(lam)
    return now / built - 1.0


def pixel_scale_change(scene: Scene) -> float:
    """Relative change of the image scale in pixels from the build point (dimensionless).

    Notes
    -----
    The image scale in mm (:func:`plate_scale_change`) over the pitch: the die grows by
    1 + alpha_Si dT (:attr:`scenes.schema.Scene.operating_pitch_um`), so
    (1 + plate_scale_change) / (1 + alpha_Si dT) - 1; for an aluminium housing the die
    takes back about alpha_Si / alpha_housing = 11 % of the housing's effect.
    """
    return (1.0 + plate_scale_change(scene)) * scene.ccd.pitch_um / scene.operating_pitch_um \
        - 1.0
