"""The report's sections on the validation cases: each case's table, figure and what it
says, from the numbers (the paper's experiment: :mod:`report.narrative`).
"""

from __future__ import annotations

import numpy as np

from report.document import Heading, Image, Paragraph, Table


def _f(v, digits=3) -> str:
    return f"{v:.{digits}g}"


def case_sections(r) -> list:
    """The cases' sections, in the report's order."""
    px = r.scene.pixel_angle_arcsec
    return [*_fixed(r), *_invariance(r, px), *_asymmetry(r, px), *_tolerances(r),
            *_solar(r), *_band(r, px), *_ghost(r, px), *_coupling(r)]


def _fixed(r) -> list:
    f = r.fixed
    rows = tuple((f"{100 * p:g} %", _f(a), _f(b), _f(c), _f(d)) for p, a, b, c, d in zip(
        f.prnu_sigma, f.before_max_arcsec, f.before_rms_arcsec, f.after_max_arcsec,
        f.after_rms_arcsec, strict=True))
    return [Heading("Fixed error: pixel non-uniformity"),
            Paragraph("Noise-free DN of one sensor per PRNU level (the map's rms), whole "
                      "images, the experiment's fixed threshold; the calibration is fitted on "
                      "the even angles and scored on the odd ones. The paper expects the many "
                      "pixels to average PRNU out; they do not average out the pixels that "
                      "enter and leave the image at its edges, and a 5' table cannot follow "
                      "that one-pixel structure."),
            Table(("PRNU rms", "max before (\")", "rms before (\")", "max after (\")",
                   "rms after (\")"), rows),
            Image("fixed_error.png", "error against PRNU, before and after calibration",
                  "Two panels against the PRNU level: the max and rms error through the "
                  "lens model, and after calibration with the paper's 2 arcsec.")]


def _invariance(r, px) -> list:
    inv = r.invariance
    rows = []
    for name, (x, c, e) in (("intensity x", inv.intensity), ("gain e-/DN", inv.gain),
                            ("threshold", inv.threshold)):
        rows.append((name, ", ".join(_f(v) for v in x), _f(np.ptp(c) * px),
                     _f(np.ptp(e) * px)))
    return [Heading("Symmetric changes"),
            Paragraph("How far the fixed-threshold centroid and the edge method move (peak to "
                      "peak), on the rendered strip at 0.4 deg with uniform pixels (PRNU is an "
                      "asymmetry of its own, see the fixed error). The centroid still moves "
                      "where the image is not symmetric about a pixel: lens asymmetry and the "
                      "S-curve's dependence on the threshold. With the threshold a fraction "
                      "of the peak the centroid moves "
                      f"{_f(inv.relative_threshold_intensity_shift_px * px)}\" over the same "
                      "intensity range."),
            Table(("change", "values", "centroid moves (\")", "edge moves (\")"),
                  tuple(rows)),
            Image("invariance.png", "centroid and edge under symmetric changes",
                  "Three panels, the centroid's and the edge method's shifts against the "
                  "intensity, the gain and the threshold, on a symmetric-log scale.")]


def _asymmetry(r, px) -> list:
    a = r.asymmetry
    rows = [("background gradient " + _f(g), _f(s * px), "-") for g, s in zip(*a.gradient,
                                                                              strict=True)]
    rows += [("sunspot, " + _f(100 * f) + " % of the disc", _f(s * px), _f(rs * px))
             for f, s, rs in zip(*a.sunspot, r.sunspot_rendered, strict=True)]
    if len(a.truncation[1]):
        rows.append(("truncation at the field's ends (max)",
                     _f(np.nanmax(np.abs(a.truncation[1])) * px), "(rendered)"))
    rows.append(("lens asymmetry: centroid at 0 % minus at 50 % threshold (range)",
                 _f(np.ptp(a.lens[1]) * px), "(rendered)"))
    return [Heading("Asymmetric images"),
            Paragraph("Centroid shifts (arcsec, 10 % threshold) on the rendered strip at "
                      "0.4 deg. The sunspot (fully dark, centred half a radius towards higher "
                      "pixels) is drawn twice: as the closed-form projection of a dark disc "
                      "subtracted from the rendered strip, and rendered by the solar disc "
                      "emitter itself; the truncation and the lens's asymmetry come from "
                      "the rendered sweep."),
            Table(("case", "centroid shift (\")", "rendered (\")"), tuple(rows)),
            Image("asymmetry.png", "truncation, stray-light gradient, sunspot, lens",
                  "Four panels of centroid shifts: from truncation at the field's ends, "
                  "from a background gradient, from a sunspot, and from the lens's own "
                  "asymmetry.")]


def _tolerances(r) -> list:
    if not r.tolerances:
        return []
    angles = r.tolerances[0].angle_deg
    rows = tuple((t.key.split(".")[-1], f"{t.step:g} {t.unit}",
                  *(_f(v) for v in t.per_unit_arcsec), _f(np.abs(t.shift_arcsec).max()),
                  _f(t.nonlinear_arcsec)) for t in r.tolerances)
    return [Heading("Misalignment sensitivity"),
            Paragraph("Each assembly error rendered at -step and +step with the same seed "
                      "(with Monte Carlo frames the render noise cancels; the default frames have "
                      "none); the centroid's shift per unit, and what "
                      "stays of the +step shift after a straight line in the angle (offset "
                      "and scale, which a recalibration absorbs) is removed. An image that "
                      "moves also moves along the threshold's S-curve; that is in the "
                      "non-linear part too."),
            Table(("misalignment", "step", *(f"\" per unit at {a:g} deg" for a in angles),
                   "largest shift at +step (\")", "non-linear part at +step (\")"), rows)]


def _solar(r) -> list:
    rows = tuple((sd.estimator, label, _f(au, 6), _f(c), _f(w))
                 for sd in r.solar for label, au, c, w in zip(
                     sd.label, sd.au, sd.max_central_arcsec, sd.max_arcsec, strict=True))
    s0 = r.solar[0]
    change = 100 * max(abs(1 / au - 1) for au in s0.au)
    return [Heading("Solar distance"),
            Paragraph("The calibration made at 1 AU, applied to noise-free sweeps at the "
                      f"year's extremes (the disc up to {change:.1f} % larger or smaller): "
                      "errors in arcsec. The centroid of a whole image ignores the symmetric "
                      "change; the truncated centroid does not. The template fits are told "
                      "the disc's size (the template stretched by 1 / distance, known from "
                      "the ephemeris)."),
            Table(("estimator", "distance", "AU", f"max error within +-{s0.central_deg:g} deg",
                   "max error, whole field"), rows)]


def _band(r, px) -> list:
    b = r.spectral
    rows = [(f"centroid shift at {a:g} deg", _f(v * px)) for a, v in zip(
        b.angle_deg, b.centroid_shift_px, strict=True)]
    rows += [(f"S-curve peak to peak at {100 * t:g} %", f"{_f(m * px)} -> {_f(w * px)}")
             for t, m, w in zip(b.thresholds, b.mono_pp_px, b.band_pp_px, strict=True)]
    sp = r.scene.spectrum
    return [Heading("Band against monochrome rendering"),
            Paragraph(f"{sp.start_nm:g}-{sp.stop_nm:g} nm in {sp.samples} samples (N-BK7 "
                      "dispersion, Neckel & Labs limb darkening per wavelength, a 5772 K "
                      "blackbody Sun times a silicon CCD's quantum efficiency), the CCD "
                      "focused at the reference wavelength, against the monochrome render "
                      f"at {r.scene.sun.wavelength_nm:g} nm (arcsec)."),
            Table(("quantity", "band minus monochrome / monochrome -> band (\")"),
                  tuple(rows))]


def _ghost(r, px) -> list:
    angles = r.ghost[0][1].angle_deg
    rows = []
    for label, at10, at0 in r.ghost:
        rows.append((label, "10 %", *(_f(v * px) for v in at10.centroid_shift_px)))
        rows.append((label, "none", *(_f(v * px) for v in at0.centroid_shift_px)))
    st = r.scene.stray
    return [Heading("Stray light, rendered"),
            Paragraph("Each path is a sequence of face events, Fresnel-weighted (or weighted "
                      "by a diffuse BSDF's albedo), binned with the image; the table gives "
                      "how far each moves the centroid (arcsec) against the same render "
                      "without it, with a 10 % threshold and with none. The CCD reflects "
                      f"{st.ccd_reflectance:g} specularly. Faint, broad light (the ghosts "
                      "that crossed a focus again, the housing's scatter) moves the "
                      "unthresholded centroid towards the axis and vanishes under the "
                      "threshold; the window's ghosts, displaced but nearly focused, pass "
                      "it. The Earth is the rendered variant of the gradient case: a "
                      "Lambertian disc of radiance albedo x E_sun / pi whose limb lies "
                      "inside the field; outside it, it sends no direct light to the array."),
            Table(("stray light", "threshold", *(f"{a:g} deg" for a in angles)),
                  tuple(rows))]


def _coupling(r) -> list:
    c = r.coupling
    rows = []
    for label, name in (("reading moves with the other angle", "shift"),
                        ("error after the 1-D calibration", "error_1d"),
                        ("error after the 2-D calibration", "error_2d")):
        rows.append((label, *(_f(c.worst(f"{name}_{ax}", w)) for w in (None, 0.9)
                              for ax in ("x", "y"))))
    n = len(c.stage_deg)
    return [Heading("Two axes: cross-axis coupling"),
            Paragraph(f"Both channels over a {n} x {n} stage grid (projected-angle stage). "
                      "Worst values in arcsec; the 2-D (piecewise-bilinear) calibration is "
                      "fitted on a checkerboard half of the grid and scored on the other "
                      "half."),
            Table(("", "x", "y", "x, within 0.9 deg", "y, within 0.9 deg"), tuple(rows)),
            Image("coupling.png", "coupling and the errors after 1-D and 2-D calibration",
                  "Left: how far each channel's reading moves with the other angle. Right: "
                  "each angle's worst error after the one-axis and the two-axis "
                  "calibration.")]
