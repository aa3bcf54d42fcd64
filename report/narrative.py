"""The report's sections on the paper's experiment: readings, random error, the S-curve,
the experiment, the estimators beyond the paper, the sensor Monte Carlo.

Statements that compare are computed (``_cmp``, ``_where``), so the text follows the
results. The validation cases' sections: :mod:`report.narrative_cases`.
"""

from __future__ import annotations

import numpy as np

from report.document import Heading, Image, Paragraph, Table
from report.narrative_cases import case_sections
from report.unknowns import section as unknowns_section
from validation.unknowns_score import HEADLINE


def _f(v, digits=3) -> str:
    return f"{v:.{digits}g}"


def _cmp(a: float, b: float, rel: float = 0.1) -> str:
    if abs(a / b - 1) <= rel:
        return f"agrees with it within {100 * abs(a / b - 1):.1f} %"
    return f"is {a / b:.2f} times it"


def _verdict(value: float, limit: float) -> str:
    return (f"meets the paper's {limit:g}\"" if value < limit
            else f"misses the paper's {limit:g}\" by {value - limit:.2f}\"")


def _better_side(key: str | None) -> int:
    """Which way a row is better than the paper: -1 lower (errors, sigmas), +1 higher (a
    subdivision), 0 neither (the design's own figures: pixel angle, field, n, A)."""
    key = key or ""
    if key.startswith("subdivision"):
        return 1
    if key.endswith("_arcsec") and key != "pixel_angle_arcsec":
        return -1
    return 0


def _interval(tolerance: str) -> tuple[float, float]:
    """(low, high) of a row's "tolerance (paper)": "< 2", ">= 28.88" or "1.85-1.95"."""
    if tolerance.startswith("<"):
        return -np.inf, float(tolerance[1:])
    if tolerance.startswith(">="):
        return float(tolerance[2:]), np.inf
    lo, _, hi = tolerance.partition("-")
    return float(lo), float(hi)


def paper_tally(table: list[dict]) -> dict[str, list[dict]]:
    """The summary table's rows compared with the paper, by outcome: ``within`` its
    interval, ``better`` than it (past the interval on the good side: a smaller error, a
    larger subdivision), ``missed`` (past it on the bad side, or a figure of the design
    that differs), and ``fitted`` (inside it by construction; not a prediction)."""
    out: dict[str, list[dict]] = {"within": [], "better": [], "missed": [], "fitted": []}
    for row in table:
        v = row["vs_paper"]
        if v == "fitted":
            out["fitted"].append(row)
        elif v is True:
            out["within"].append(row)
        elif v is False:
            side = _better_side(row.get("key"))
            lo, hi = _interval(row["paper_tolerance"])
            value = row["simulated"]
            good = (side < 0 and value < lo) or (side > 0 and value > hi)
            out["better" if good else "missed"].append(row)
    return out


def tally_text(table: list[dict], detail: bool = False) -> str:
    """"5 of 15 predicted rows within the paper's figures, 1 better than them, 9 miss
    them (3 more fitted to them)"; ``detail`` names the better rows and their values."""
    t = paper_tally(table)
    compared = len(t["within"]) + len(t["better"]) + len(t["missed"])
    fitted = f" ({len(t['fitted'])} more fitted to them)" if t["fitted"] else ""
    unit = {True: "\"", False: ""}
    better = "; ".join(f"{row['quantity'].split(' (')[0]}: {_f(row['simulated'])}"
                       f"{unit['arcsec' in row['quantity']]} against the paper's "
                       f"{row['paper']}{unit['arcsec' in row['quantity']]}"
                       for row in t["better"])
    return (f"{len(t['within'])} of {compared} predicted rows within the paper's figures, "
            f"{len(t['better'])} better than them{f' ({better})' if detail and better else ''}"
            f", {len(t['missed'])} miss{'es' * (len(t['missed']) == 1)} them{fitted}")


def verdict(m: dict) -> str:
    """The report's opening sentence: the paper's < 2\" over what it leaves open (when the
    run has that space), at the preset point, and the table's rows against the paper."""
    preset = m["calibrated_max_error_arcsec"]
    at = (f"the largest calibrated error over the whole +-{m['field_half_deg']:g} deg field "
          f"(`{m['estimator']}`) is {_f(preset)}\" at the preset point, which "
          f"{_verdict(preset, 2.0)}")
    u = m.get("unknowns")
    if u:
        row = u["rows"][HEADLINE]
        h = row["holds_fraction"]
        at = (f"the paper's < 2\" holds in {100 * h:.0f} % (+-"
              f"{100 * np.sqrt(h * (1 - h) / u['n_points']):.0f} %) of what the paper leaves "
              f"open ({u['n_points']} points; median {_f(row['median'])}\", 5-95 % "
              f"{_f(row['p5'])}-{_f(row['p95'])}\"), and " + at)
    return f"Verdict: {at}; {tally_text(m['table'], detail=True)}."


def _where(exp) -> str:
    """Where the experiment's largest error sits, as measured."""
    angle = exp.worst_angle_deg()
    rows = np.isclose(exp.test_angle_deg, angle)
    cut = bool(exp.truncated[rows].any())
    return (f"at {angle:+.3f} deg, " + ("where the image runs off the array" if cut
                                        else "on a whole image"))


def narrative(r, m: dict) -> list:
    out = unknowns_section(r, m)   # the verdict over what the paper leaves open
    out += _readings_intro(r, m)
    out += _random(r, m)
    out += _method(r, m)
    out += _experiment(r, m)
    out += _beyond(r, m)
    out += _readings(r, m)
    out += _monte_carlo(r, m)
    out += case_sections(r)
    out.append(Heading("Provenance"))
    s, d = r.scene, r.scene.detector
    tm = r.timing
    out.append(Paragraph(
        f"Scene `{s.name}`: f = {s.lens.focal_length_mm} mm, R = {_f(s.lens.radius_mm, 6)} mm "
        f"N-BK7 at {s.sun.wavelength_nm} nm, aperture {s.lens.aperture_mm} mm, CCD at "
        f"{_f(s.ccd_distance_mm, 7)} mm (best focus), {s.ccd.n_pixels} x {s.ccd.pitch_um} um, "
        f"Sun semidiameter {_f(s.sun.semidiameter_arcsec, 6)}\", {s.sun.limb_darkening} limb "
        f"darkening; detector {d.noise_model} noise, full well {d.full_well_e:g} e-, read "
        f"noise {d.read_noise_e:g} e-, {d.gain_e_per_dn:g} e-/DN, exposure "
        f"{d.exposure_time_ms:g} ms, PRNU {100 * d.prnu_fraction:g} % read as "
        f"{d.prnu_reading}, {d.adc_bits}-bit ADC. Plan `{r.plan_name}`: {tm.renders} renders "
        f"({tm.cached} read from the cache in this run) that took {tm.render_s:.1f} s when "
        f"they were made, {tm.this_run_render_s:.1f} s to render or read now, and "
        f"{tm.analysis_s:.1f} s of analysis."))
    return out


def _readings_intro(r, m) -> list:
    rd = m["readings"]
    px = m["pixel_angle_arcsec"]
    exp = r.experiment
    return [Heading("The detector, read as the paper's figures mean"), Paragraph(
        f"The paper gives delta = 1/100 and compares the Delta it predicts from it (1.9\") with "
        f"a measured 3 sigma (1.2\"): its delta is a maximum fluctuation, about 3 sigma, so the "
        f"preset's peak pixel has an SNR of {rd['peak_snr']:.0f} ({rd['peak_signal_e']:.3g} e- "
        f"of a {rd['full_well_e']:.3g} e- well, {rd['read_noise_e']:g} e- read noise; the "
        f"exposure, {rd['exposure_time_ms']:g} ms, is what puts that SNR in the on-axis "
        f"image's brightest pixel). Its PRNU of \"typically 10 %\" is read as a datasheet "
        f"quotes it, the largest deviation of a pixel from the mean: the median sensor of "
        f"{r.scene.ccd.n_pixels} pixels then has a map rms of {100 * rd['prnu_sigma']:.2f} %. "
        f"The threshold is eq. 2's: a fixed v_g = {r.threshold_dn:.1f} DN above the bias, 10 % "
        f"of the calibration sweep's median peak. The other readings bracket these in the "
        f"readings table below."), Paragraph(
        f"At the preset's point{' (one point of the space above)' if m.get('unknowns') else ''}"
        f", after a calibration with knots every 5' of stage angle, the largest error "
        f"over the whole field (+-{m['field_half_deg']:g} deg) is "
        f"{_f(m['calibrated_max_error_arcsec'])}\" with the `{r.preset_estimator}` reduction "
        f"(the paper's centroid where the image is whole, a fit of the visible disc where it "
        f"runs off the array), which {_verdict(m['calibrated_max_error_arcsec'], 2.0)}; it "
        f"sits {_where(exp)}. On whole images it is "
        f"{_f(m['calibrated_max_error_untruncated_arcsec'])}\", and "
        f"{_f(m['noise_free_max_error_arcsec'])}\" without temporal noise (the S-curve and the "
        f"PRNU's fixed pattern: "
        f"{_verdict(m['noise_free_max_error_arcsec'], 2.0)}). The random 3 sigma is "
        f"{_f(m['calibrated_3sigma_arcsec'])}\" over the whole field and "
        f"{_f(m['calibrated_3sigma_untruncated_arcsec'])}\" on whole images (paper: 1.2\"). "
        f"The paper's subdivision is the pixel over the largest corrected error: "
        f"{_f(m['subdivision_max_error'])} points per {px:.4g}\" pixel (paper: 30, "
        f"58\"/2\"); the pixel over the random 3 sigma would be "
        f"{_f(m['subdivision_three_sigma'])}. A maximum over "
        f"{exp.calibrated_arcsec.size} noisy strips moves with the noise seed, so "
        f"beside it: the 99th percentile of the calibrated |error| is "
        f"{_f(m['calibrated_p99_error_arcsec'])}\", and the systematic residual (the rms over "
        f"angles of each angle's mean over its realizations) "
        f"{_f(m['systematic_rms_arcsec'])}\". The "
        f"paper's centroid alone, truncated images included, reaches "
        f"{_f(m['paper_algorithm']['calibrated_max_error_arcsec'])}\" over the field. Over "
        f"{m['sensor_monte_carlo']['sensors']} independent sensors the largest error has a "
        f"median of {_f(m['sensor_monte_carlo']['max_error_p50_arcsec'])}\" and a 95th "
        f"percentile of {_f(m['sensor_monte_carlo']['max_error_p95_arcsec'])}\"."),
        _why(r)]


def _reading(r, prefix: str):
    return next(res for res in r.readings if res.label.startswith(prefix))


def _why(r) -> Paragraph:
    """What the preset's whole-field error is made of, from the readings' experiments."""
    def worst(prefix, k=0):
        return _f(_reading(r, prefix).experiments[k].max_error())

    return Paragraph(
        f"What it is made of (the readings table below, `{r.preset_estimator}`, largest error "
        f"over the field): with neither temporal noise nor PRNU, the 10 % threshold's S-curve "
        f"leaves {worst('no temporal noise, uniform')}\"; the PRNU's "
        f"fixed pattern raises that to {worst('no temporal noise (')}\" (a 5' table cannot "
        f"follow its one-pixel structure); the temporal noise to {worst('preset')}\". A 5 % "
        f"threshold, whose S-curve is four times smaller, gives {worst('threshold 5')}\" "
        f"(the paper gives no threshold, but says its method error is far below 1 % of a "
        f"pixel, which fits a low one). The template fit has no S-curve: "
        f"{worst('no temporal noise, uniform', 1)}\" without noise or PRNU, "
        f"{worst('preset', 1)}\" with both.")


def _random(r, m) -> list:
    px = m["pixel_angle_arcsec"]
    rows = tuple((p.model, _f(p.delta), _f(p.angle_deg), str(p.realizations), str(p.n),
                  _f(p.area), _f(p.sigma_px * px), _f(p.a6_px * px), _f(p.exact_px * px),
                  _f(p.crlb_px * px), _f(p.efficiency))
                 for p in r.random)
    worst = max(abs(p.sigma_px / p.exact_px - 1) for p in r.random if p.model == "paper")
    return [
        Heading("Random error"),
        Paragraph(f"{r.random[0].realizations} noisy realizations at each of "
                  f"{len({p.angle_deg for p in r.random})} fixed angles, the threshold fixed "
                  "at 10 % of the noise-free peak above bias. The paper's eq. 4 with its own "
                  "numbers (n = 30, A = 1/2, delta = 1/100) gives 1.9\"; with white noise of "
                  "1/100 of the peak as 1 sigma the simulated centroid scatters by "
                  f"{_f(m['centroid_sigma_arcsec'])}\", which "
                  f"{_cmp(m['centroid_sigma_arcsec'], m['a6_sigma_arcsec'])} A6 "
                  f"({_f(m['a6_sigma_arcsec'])}\"), and a third of that under the paper's "
                  "reading. The delta column is sigma / A_m, A_m the peak above the "
                  "threshold, as A6 has it. `exact` is the first-order propagation "
                  "sum (i - x)^2 s_i^2 / (sum v')^2, which is A6 for equal noise; the bound is "
                  "Cramer-Rao for the same noise. White noise: measured and exact agree to "
                  f"{100 * worst:.1f} % at worst. Under the preset's physical noise (shot "
                  "noise grows with the signal, so A6's equal noise does not hold) the "
                  f"centroid scatters by {_f(m['physical_sigma_arcsec'])}\" (paper: 0.4\"; "
                  f"bound {_f(m['physical_crlb_arcsec'])}\")."),
        Table(("model", "delta", "angle (deg)", "K", "n", "A", "sigma (\")", "A6 (\")",
               "exact (\")", "CRLB (\")", "efficiency"), rows),
        Image("sigma_vs_delta.png", "sigma against delta, with eq. 4, A6 and the bound",
              "Log-log plot of the measured random sigma against delta, with the lines of "
              "eq. 4, A6 and the Cramer-Rao bound and the paper's 0.4 arcsec marked."),
        Image("efficiency.png", "efficiency = (bound / sigma)^2",
              "The centroid's efficiency at each fixed angle, one series per noise model "
              "and delta, with error bars and the bound at 1."),
    ]


def _method(r, m) -> list:
    px = m["pixel_angle_arcsec"]
    rows = tuple((f"{100 * t:g} %", _f(pp * px), _f(pp, 4))
                 for t, pp in zip(r.method.thresholds, r.method.peak_to_peak_px, strict=True))
    return [Heading("Method error: the S-curve"),
            Paragraph("A noise-free sweep over one pixel in 1/100 px steps; error against the "
                      "straight line through the zero-threshold centroid. Each threshold is "
                      "fixed, a fraction of the calibration sweep's median peak, as the "
                      f"experiment's is: at its 10 % the S-curve is {_f(m['s_curve_pp_arcsec'])}\" "
                      "peak to peak, which 5' segments cannot follow."),
            Table(("threshold", "peak to peak (\")", "peak to peak (px)"), rows),
            Image("s_curve.png", "S-curve for several fixed thresholds",
                  "The centroid's error against the position within one pixel, one curve "
                  "per threshold, peak to peak in the legend.")]


def _experiment(r, m) -> list:
    e = r.experiment
    regimes = e.n_calibration
    lo, hi = e.field_deg(False)
    rows = tuple((name, _f(x.max_error()), _f(x.error_percentile(99.0)),
                  _f(x.max_error(whole_field=False)),
                  _f(x.max_error_within(m["central_field_deg"])),
                  _f(3 * x.random_sigma(True)), _f(3 * x.random_sigma(False)),
                  _f(x.systematic_rms()), _f(x.worst_angle_deg(), 4))
                 for name, x in r.experiments.items())
    return [Heading("The paper's experiment"),
            Paragraph(f"Calibration: the {m['n_positions']}-angle sweep, the mean of its "
                      "realizations at each angle, a piecewise-linear table per regime (whole "
                      "image; image truncated at the low or the high end), with a knot every "
                      f"{e.segment_arcmin:g}' of stage angle on the whole-image table "
                      f"({regimes} angles) and every {e.segment_arcmin / 2:g}' in the truncated "
                      "zones, each knot on a calibration angle, so that the onset of "
                      "truncation is a knot on both sides. Test: an independent noisy sweep at "
                      f"the angles between ({len(e.test_angle_deg)} positions). Without "
                      "calibration (lens model) the error reaches "
                      f"{_f(m['uncalibrated_max_error_arcsec'])}\". The image is whole from "
                      f"{_f(lo)} to {_f(hi)} deg. Errors in arcsec, for the paper's centroid, "
                      "the preset's truncation-aware reduction and the template fit:"),
            Table(("estimator", "max, whole field", "p99 of the absolute error",
                   "max, whole images", f"max, |angle| <= {m['central_field_deg']} deg",
                   "3 sigma random", "3 sigma random, whole images",
                   "systematic rms, whole field", "worst at (deg)"), rows),
            Image("error_by_estimator.png", "calibrated error over the whole field, by "
                  "estimator",
                  "One panel per estimator: the calibrated error of every realization "
                  "against the stage angle, truncated zones shaded, the paper's 2 arcsec "
                  "dashed."),
            Image("fig4_output_5arcmin.png", "output against angle over 5' (Fig. 4)",
                  "The calibrated output against the true angle over a 5 arcmin window, "
                  "every realization a point, beside the ideal line."),
            Image("fig5_output_60arcsec.png", "output against angle over 60\" (Fig. 5)",
                  "The output against the true angle over a 60 arcsec window, and below it "
                  "the residual, output minus truth."),
            Image("error_vs_angle.png", "error against angle before and after calibration",
                  "Two panels over the field: the error through the lens model, and the "
                  "error after calibration with the paper's 2 arcsec; truncation shaded.")]


def _beyond(r, m) -> list:
    px = m["pixel_angle_arcsec"]
    rows = []
    for name in dict.fromkeys(p.name for p in r.efficiency):
        pts = [p for p in r.efficiency if p.name == name]
        rows.append((name, _f(np.mean([p.sigma_px for p in pts]) * px),
                     _f(np.mean([p.crlb_px for p in pts]) * px),
                     _f(np.mean([p.efficiency for p in pts])),
                     ", ".join(_f(p.efficiency, 2) for p in pts)))
    b = m["best_estimator"]
    return [Heading("Beyond the paper: an estimator at the bound"),
            Paragraph(f"Under the preset's physical noise (shot, read, quantisation) the "
                      f"paper's centroid reaches an efficiency (bound / sigma)^2 of "
                      f"{rows[0][3]}: its threshold throws away the image's skirts and "
                      "weighs every pixel alike. `template` fits the known profile (a "
                      "least-squares spline through the calibration sweep's noise-free "
                      "strips) with the amplitude and offset free, weighted by the noise "
                      "model's variance (iteratively reweighted least squares: the maximum "
                      "likelihood estimate for Gaussian noise). Mean over the fixed angles, "
                      f"{r.efficiency[0].realizations} realizations each:"),
            Table(("estimator", "sigma (\")", "CRLB (\")", "efficiency", "per angle"),
                  tuple(rows)),
            Paragraph(f"In the experiment the template fit's largest calibrated error is "
                      f"{_f(b['calibrated_max_error_arcsec'])}\" over the whole field "
                      f"({_verdict(b['calibrated_max_error_arcsec'], 2.0)}), "
                      f"{_f(b['calibrated_max_error_untruncated_arcsec'])}\" on whole images, "
                      f"{_f(b['noise_free_max_error_arcsec'])}\" without temporal noise; random "
                      f"3 sigma {_f(b['calibrated_3sigma_arcsec'])}\"; over sensors a median "
                      f"of {_f(b['sensor_monte_carlo']['max_error_p50_arcsec'])}\" and a 95th "
                      f"percentile of {_f(b['sensor_monte_carlo']['max_error_p95_arcsec'])}\".")]


def _readings(r, m) -> list:
    rows = []
    for res in r.readings:
        d = res.scene.detector
        preset, best = res.experiments
        rows.append((res.label, f"{d.exposure_time_ms:.3g}",
                     f"{100 * res.threshold_fraction:g} %", _f(preset.max_error()),
                     _f(preset.max_error(whole_field=False)), _f(3 * preset.random_sigma(True)),
                     _f(best.max_error()), _f(3 * best.random_sigma(True))))
    return [Heading("Readings of the paper's figures"),
            Paragraph("The experiment again (same renders, same noise seeds) with the other "
                      "readings of delta and of the PRNU, and without temporal noise, to "
                      "separate what limits the accuracy. A new delta reading moves the "
                      "exposure so the peak SNR follows it. Errors in arcsec, "
                      f"`{r.preset_estimator}` and `{r.best_estimator}`:"),
            Table(("reading", "exposure (ms)", "threshold", "max, whole field",
                   "max, whole images",
                   "3 sigma random", f"{r.best_estimator}: max, whole field",
                   f"{r.best_estimator}: 3 sigma random"), tuple(rows))]


def _monte_carlo(r, m) -> list:
    rows = tuple((mc.estimator, str(len(mc.sensor_seeds)),
                  _f(mc.percentile("max_error_arcsec", 50)),
                  _f(mc.percentile("max_error_arcsec", 95)),
                  _f(float(np.max(mc.max_error_arcsec))),
                  _f(mc.percentile("max_error_untruncated_arcsec", 50)),
                  _f(mc.percentile("three_sigma_arcsec", 50)),
                  _f(mc.percentile("three_sigma_arcsec", 95))) for mc in r.monte_carlo)
    return [Heading("Distributions over sensors"),
            Paragraph("The experiment on independent sensors: each its own PRNU and dark "
                      "signal maps (sensor seeds from SeedSequence), its own temporal noise, "
                      "the same renders. Errors in arcsec:"),
            Table(("estimator", "sensors", "max error p50", "max error p95", "worst sensor",
                   "max, whole images p50", "3 sigma p50", "3 sigma p95"), rows),
            Image("sensor_monte_carlo.png", "calibrated max error and random 3 sigma over "
                  "sensors",
                  "Two histograms over independent sensors, one step line per estimator: "
                  "the calibrated max error and the random 3 sigma, the paper's figures "
                  "dashed.")]
