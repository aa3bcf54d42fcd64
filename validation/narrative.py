"""The report's sections: each case's table, figure and what it says, from the numbers.

Statements that compare are computed (``_cmp``), so the text follows the results.
"""

from __future__ import annotations

import numpy as np

from validation.report import Heading, Image, Paragraph, Table


def _f(v, digits=3) -> str:
    return f"{v:.{digits}g}"


def _cmp(a: float, b: float, rel: float = 0.1) -> str:
    if abs(a / b - 1) <= rel:
        return f"agrees with it within {100 * abs(a / b - 1):.1f} %"
    return f"is {a / b:.2f} times it"


def narrative(r, m: dict) -> list:
    px = m["pixel_angle_arcsec"]
    out = [Heading("Where the simulation and the paper differ, and why")]
    out.append(Paragraph(
        f"The paper's eq. 4 with its own numbers (n = 30, A = 1/2, delta = 1/100) gives "
        f"Delta = 0.032 px = 1.9\"; with the simulated profile (n = {m['pixels_covered']}, "
        f"A = {_f(m['normalized_area'])}) it gives {_f(m['predicted_delta_arcsec'])}\". The "
        f"measured scatter of the centroid with white noise of 1/100 of the peak is "
        f"{_f(m['centroid_sigma_arcsec'])}\" (1 sigma), which "
        f"{_cmp(m['centroid_sigma_arcsec'], m['a6_sigma_arcsec'])} A6 "
        f"({_f(m['a6_sigma_arcsec'])}\"). The paper compares its Delta with a measured "
        f"3 sigma of 1.2\" and a sigma of 0.4\": that fits delta read as a *maximum* "
        f"fluctuation (about 3 sigma), which makes sigma {_f(m['centroid_sigma_arcsec'] / 3)}\""
        f" here. Both readings are in the table; the preset's detector follows the 1-sigma "
        f"reading (its noise, rms over the image, is {100 * _mean_delta(r):.2f} % of the "
        f"peak above the threshold), and its calibrated 3 sigma "
        f"({_f(m['calibrated_3sigma_arcsec'])}\") is "
        f"{m['calibrated_3sigma_arcsec'] / 1.2:.1f} times the paper's 1.2\"."))
    s_pp = m["s_curve_pp_arcsec"]
    out.append(Paragraph(
        f"After calibration the largest error over the field is "
        f"{_f(m['calibrated_max_error_arcsec'])}\" (paper: < 2\"), over the untruncated "
        f"field {_f(m['calibrated_max_error_untruncated_arcsec'])}\", inside |angle| <= "
        f"{m['central_field_deg']} deg {_f(m['calibrated_max_error_central_arcsec'])}\". "
        f"Three things stop the preset at 2\": the kink where the image starts to leave "
        f"the array (a 5' segment straddling it cannot follow it), the random error of the "
        f"1-sigma reading of delta, and the fixed pattern of a "
        f"{100 * r.scene.detector.prnu_sigma:g} % PRNU; what remains besides is the "
        f"one-pixel S-curve of the 10 % threshold ({_f(s_pp)}\" peak to peak), which 5' "
        f"segments ({300 / px:.1f} px) cannot follow either. The detector variants in "
        f"the experiment's section separate these. Subdivision (pixel / random 3 sigma): "
        f"{_f(m['subdivision'])} points per pixel (paper: 30)."))
    out += _random(r, m, px)
    out += _method(r, px)
    out += _experiment(r, m)
    out += _fixed(r)
    out += _invariance(r, px)
    out += _asymmetry(r, px)
    out += _tolerances(r)
    out += _solar(r)
    out += _band(r, px)
    out += _ghost(r, px)
    out += _coupling(r)
    out.append(Heading("Provenance"))
    s = r.scene
    out.append(Paragraph(
        f"Scene `{s.name}`: f = {s.lens.focal_length_mm} mm, R = {_f(s.lens.radius_mm, 6)} mm "
        f"N-BK7 at {s.sun.wavelength_nm} nm, aperture {s.lens.aperture_mm} mm, CCD at "
        f"{_f(s.ccd_distance_mm, 7)} mm (best focus), {s.ccd.n_pixels} x {s.ccd.pitch_um} um, "
        f"Sun semidiameter {_f(s.sun.semidiameter_arcsec, 6)}\", {s.sun.limb_darkening} limb "
        f"darkening; detector {s.detector.noise_model} noise, PRNU {s.detector.prnu_sigma}, "
        f"{s.detector.adc_bits}-bit ADC. Plan `{r.plan_name}`; wall time "
        f"{m['wall_time_s']:.1f} s."))
    return out


def _mean_delta(r) -> float:
    """The preset detector's mean sigma / A_m over the fixed angles."""
    return float(np.mean([p.delta for p in r.random if p.model == "physical"]))


def _random(r, m, px) -> list:
    rows = tuple((p.model, _f(p.delta), _f(p.angle_deg), str(p.realizations), str(p.n),
                  _f(p.area), _f(p.sigma_px * px), _f(p.a6_px * px), _f(p.exact_px * px),
                  _f(p.crlb_px * px), _f(p.efficiency))
                 for p in r.random)
    worst = max(abs(p.sigma_px / p.exact_px - 1) for p in r.random if p.model == "paper")
    return [
        Heading("Random error"),
        Paragraph(f"{r.random[0].realizations} noisy realizations at each of "
                  f"{len({p.angle_deg for p in r.random})} fixed angles, fixed threshold at "
                  "10 % of the noise-free peak. The delta column is sigma / A_m, A_m the "
                  "peak above the threshold, as A6 has it (delta = 1/100 of the output's "
                  "peak is 0.0111 of A_m with quantisation). `exact` is the first-order "
                  "propagation "
                  "sum (i - x)^2 s_i^2 / (sum v')^2, which is A6 for equal noise; the bound is "
                  "Cramer-Rao for the same noise. White noise: measured and exact agree to "
                  f"{100 * worst:.1f} % at worst. A6's assumptions (equal noise, symmetric "
                  "image) fail for the physical model (shot noise grows with the signal) "
                  "and where quantisation (1/12 DN^2) is not small against the noise."),
        Table(("model", "delta", "angle (deg)", "K", "n", "A", "sigma (\")", "A6 (\")",
               "exact (\")", "CRLB (\")", "efficiency"), rows),
        Image("sigma_vs_delta.png", "sigma against delta, with eq. 4, A6 and the bound"),
        Image("efficiency.png", "efficiency = (bound / sigma)^2"),
    ]


def _method(r, px) -> list:
    rows = tuple((f"{100 * t:g} %", _f(pp * px), _f(pp, 4))
                 for t, pp in zip(r.method.thresholds, r.method.peak_to_peak_px, strict=True))
    return [Heading("Method error: the S-curve"),
            Paragraph("A noise-free sweep over one pixel in 1/100 px steps; error against "
                      "the straight line through the zero-threshold centroid."),
            Table(("threshold", "peak to peak (\")", "peak to peak (px)"), rows),
            Image("s_curve.png", "S-curve for several thresholds")]


def _experiment(r, m) -> list:
    e = r.experiment
    lo, hi = e.field_deg(False)
    return [Heading("The paper's experiment"),
            Paragraph(f"Calibration: {e.n_calibration} positions over the whole field, one "
                      f"segment every {e.segment_arcmin:g}'; test: an independent noisy sweep "
                      f"at other angles ({len(e.test_angle_deg)} positions). Without "
                      f"calibration (lens model) the error reaches "
                      f"{_f(m['uncalibrated_max_error_arcsec'])}\"; after it "
                      f"{_f(m['calibrated_max_error_arcsec'])}\" (3 sigma: random "
                      f"{_f(m['calibrated_3sigma_arcsec'])}\" from the scatter of the "
                      f"realizations at each angle, all errors "
                      f"{_f(m['calibrated_3sigma_total_arcsec'])}\"). The image is whole from "
                      f"{_f(lo)} to {_f(hi)} deg; beyond, it is truncated by the array's end "
                      "and the calibration follows the truncated centroid. Where truncation "
                      "begins the centroid's slope changes abruptly, and a 5' segment that "
                      "straddles that kink cannot follow it: the largest errors sit there, "
                      "not in the truncated zone itself. Inside |angle| <= "
                      f"{m['central_field_deg']} deg the largest error is "
                      f"{_f(m['calibrated_max_error_central_arcsec'])}\"."),
            Paragraph("The same experiment with other detectors shows what limits the "
                      "accuracy (errors in arcsec, whole field / untruncated field):"),
            Table(("detector", "max error", "3 sigma random", "3 sigma all",
                   "max, untruncated", f"max, |angle| <= {m['central_field_deg']} deg"),
                  tuple((label, _f(v.max_error()), _f(3 * v.random_sigma(True)),
                         _f(v.three_sigma()), _f(v.max_error(whole_field=False)),
                         _f(v.max_error_within(m["central_field_deg"])))
                        for label, v in r.variants)),
            Image("fig4_output_5arcmin.png", "output against angle over 5' (Fig. 4)"),
            Image("fig5_output_60arcsec.png", "output against angle over 60\" (Fig. 5)"),
            Image("error_vs_angle.png", "error against angle before and after calibration")]


def _fixed(r) -> list:
    f = r.fixed
    rows = tuple((f"{100 * p:g} %", _f(a), _f(b), _f(c), _f(d)) for p, a, b, c, d in zip(
        f.prnu_sigma, f.before_max_arcsec, f.before_rms_arcsec, f.after_max_arcsec,
        f.after_rms_arcsec, strict=True))
    return [Heading("Fixed error: pixel non-uniformity"),
            Table(("PRNU", "max before (\")", "rms before (\")", "max after (\")",
                   "rms after (\")"), rows),
            Image("fixed_error.png", "error against PRNU, before and after calibration")]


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
            Image("invariance.png", "centroid and edge under symmetric changes")]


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
            Image("asymmetry.png", "truncation, stray-light gradient, sunspot, lens")]


def _tolerances(r) -> list:
    if not r.tolerances:
        return []
    angles = r.tolerances[0].angle_deg
    rows = tuple((t.key.split(".")[-1], f"{t.step:g} {t.unit}",
                  *(_f(v) for v in t.per_unit_arcsec), _f(np.abs(t.shift_arcsec).max()),
                  _f(t.nonlinear_arcsec)) for t in r.tolerances)
    return [Heading("Misalignment sensitivity"),
            Paragraph("Each assembly error rendered at -step and +step with the same seed "
                      "(the render noise cancels); the centroid's shift per unit, and what "
                      "stays of the +step shift after a straight line in the angle (offset "
                      "and scale, which a recalibration absorbs) is removed. An image that "
                      "moves also moves along the threshold's S-curve; that is in the "
                      "non-linear part too."),
            Table(("misalignment", "step", *(f"\" per unit at {a:g} deg" for a in angles),
                   "largest shift at +step (\")", "non-linear part at +step (\")"), rows)]


def _solar(r) -> list:
    s = r.solar
    rows = tuple((label, _f(au, 6), _f(c), _f(w)) for label, au, c, w in zip(
        s.label, s.au, s.max_central_arcsec, s.max_arcsec, strict=True))
    change = 100 * max(abs(1 / au - 1) for au in s.au)
    return [Heading("Solar distance"),
            Paragraph("The calibration made at 1 AU, applied to noise-free sweeps at the "
                      f"year's extremes (the disc up to {change:.1f} % larger or smaller): "
                      "errors in arcsec. "
                      "The centroid of a whole image ignores the symmetric change; the "
                      "truncated centroid does not."),
            Table(("distance", "AU", f"max error within +-{s.central_deg:g} deg",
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
            Image("coupling.png", "coupling and the errors after 1-D and 2-D calibration")]
