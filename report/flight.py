"""The report's lab-to-flight section: transfer, thermal sweep, tolerance Monte Carlo.

The figures and the text, from the results of :mod:`validation.flight` and
:mod:`validation.tolerance_mc` and their ``summary.json`` entries
(:func:`validation.flight.summary`); no number is typed here.
"""

from __future__ import annotations

from matplotlib.figure import Figure

from report.document import Heading, Image, Paragraph, Table
from report.figures import monte_carlo_histogram


def _f(v, digits=3) -> str:
    return f"{v:.{digits}g}"


def thermal_figure(th) -> Figure:
    """The error over the field at each temperature, and the max error against T."""
    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    ax_e, ax_t = fig.subplots(1, 2)
    for k, t in enumerate(th.temperatures_c):
        ax_e.plot(th.angle_deg, th.error_arcsec[k], lw=0.8, color=f"C{k}", label=f"{t:g} C")
    ax_e.set(xlabel="stage angle [deg]", ylabel="error, mean over realizations [arcsec]",
             title=f"table of {th.calibration_c[len(th.calibration_c) // 2]:g} C at each T")
    ax_e.legend(fontsize=8)
    ax_t.plot(th.temperatures_c, th.max_error_arcsec, "o-", label="one table")
    ax_t.plot(th.temperatures_c, th.compensated_max_error_arcsec, "s-",
              label="compensated (tables at " + ", ".join(f"{c:g}" for c in th.calibration_c)
              + " C)")
    ax_t.set(xlabel="temperature [C]", ylabel="max error, whole field [arcsec]",
             title="thermal sweep")
    ax_t.legend(fontsize=8)
    for ax in (ax_e, ax_t):
        ax.grid(alpha=0.3)
    return fig


def figures(fr) -> dict:
    figs = {"thermal_sweep.png": thermal_figure(fr.thermal)}
    if fr.tolerance_monte_carlo is not None:
        figs["tolerance_monte_carlo.png"] = monte_carlo_histogram((fr.tolerance_monte_carlo,),
                                                                  "instruments")
    return figs


def blocks(fr, m: dict) -> list:
    """The section's headings, text and tables."""
    return [Heading("From the lab bench to orbit"), *_transfer(fr, m), *_thermal(fr),
            *_tolerances(fr, m)]


def _transfer(fr, m) -> list:
    t, lab = m["transfer"], fr.transfer[0]
    src = t["lab_source"]
    rows = tuple((tr.label, *(_f(v) for v in tr.max_error_arcsec),
                  *(_f(v) for v in tr.untruncated_arcsec)) for tr in fr.transfer)
    rows += (("the flight's own calibration (the Sun, in vacuum)",
              *(_f(v) for v in lab.self_max_error_arcsec),
              *(_f(v) for v in lab.self_untruncated_arcsec)),)
    o = fr.optics["lab"]
    text = (f"Calibrated on a lab sweep of a collimator (a {src['profile']} disc the size of "
            f"the Sun at 1 AU, a {src['lamp_temperature_k']:g} K lamp) in the lab's air, "
            "then applied to the Sun in vacuum at 1 AU and at the year's extremes: the "
            f"transfer error is {_f(t['max_error_arcsec'])}\" over the whole field "
            f"({_f(t['untruncated_max_error_arcsec'])}\" over whole images), against "
            f"{_f(t['self_max_error_arcsec'])}\" for the flight's own calibration. Each part "
            "of the lab source alone shows which matters. The air lengthens the focal "
            f"length by {_f(o['focal_length_change_um'])} um (the CCD is then "
            f"{_f(-o['focus_error_um'])} um inside the focus), but the image scale, set by "
            "where the CCD sits, changes by "
            f"{_f(o['plate_scale_change_ppm'], 2)} ppm: the air barely shows. The source's "
            "profile changes the shape of every truncated image, and the fit made on it: "
            "that is the transfer error.")
    remedy = next((tr for tr in fr.transfer if tr.label.startswith("the remedy")), None)
    if remedy is not None:
        text += (" A collimator with the Sun's limb darkening and size, in the same air, "
                 f"transfers at {_f(max(remedy.max_error_arcsec))}\" (in a monochrome render "
                 "it is the Sun's disc, and the lamp's spectrum does not enter; the band "
                 "transfer below is the uniform collimator's).")
    out = [Heading("Calibration transfer: collimator in air to the Sun in vacuum", 3),
           Paragraph(text),
           Table(("calibrated on", *(f"max error, {x} (\")" for x in lab.tests),
                  *(f"untruncated, {x} (\")" for x in lab.tests)), rows)]
    if fr.band_transfer is not None:
        b = fr.band_transfer
        out.append(Paragraph(
            f"In a band render (450-1000 nm, the lamp's spectrum against the Sun's): "
            f"{_f(max(b.max_error_arcsec))}\" transferred, "
            f"{_f(max(b.self_max_error_arcsec))}\" self-calibrated, at 1 AU."))
    return out


def _thermal(fr) -> list:
    th = fr.thermal
    rows = tuple((f"{t:g}", _f(a), _f(b), _f(c), _f(d)) for t, a, b, c, d in zip(
        th.temperatures_c, th.max_error_arcsec, th.compensated_max_error_arcsec,
        th.untruncated_arcsec, th.compensated_untruncated_arcsec, strict=True))
    nodes = ", ".join(f"{c:g}" for c in th.calibration_c)
    o = fr.optics["thermal"]
    ends = (th.temperatures_c[0], th.temperatures_c[-1])
    shifts = " and ".join(f"{o[t]['focus_error_um']:+.0f} um of defocus, "
                          f"{o[t]['pixel_scale_change_ppm']:+.0f} ppm of image scale in "
                          f"pixels at {t:g} C" for t in ends)
    return [Heading("Thermal sweep", 3),
            Paragraph("The sensor calibrated at its build temperature, then operated at "
                      "others: the housing moves the CCD, the lens grows and its index "
                      "moves (Schott's dn/dT for N-BK7), the CCD's die and its pitch grow, "
                      f"the dark current follows Janesick's law ({shifts}: the scale, from "
                      "the housing less the die's own growth, is what the table sees). "
                      f"The compensated table has calibrations at {nodes} C and is linear "
                      "in temperature between them (a thermistor on the head gives T)."),
            Table(("temperature (C)", "max error, one table (\")", "compensated (\")",
                   "untruncated, one table (\")", "untruncated, compensated (\")"), rows),
            Image("thermal_sweep.png",
                  "Left: the error over the field at each temperature, with the table of "
                  f"{th.calibration_c[len(th.calibration_c) // 2]:g} C. Right: the largest "
                  "error over the whole field against the temperature, with that one table "
                  f"and with the compensated table (calibrations at {nodes} C).",
                  "Two plots: the calibrated error against the stage angle, one curve per "
                  "temperature; and the maximum error against the temperature for one "
                  "calibration table and for the temperature-compensated table.")]


def _tolerances(fr, m) -> list:
    mc = fr.tolerance_monte_carlo
    if mc is None:
        return []
    t = m["tolerance_monte_carlo"]
    shares = sorted(((k, v) for k, v in mc.shares.items() if k != "remainder"),
                    key=lambda kv: -kv[1])
    sigma = fr.tolerance_sigma or {}
    rows = tuple((name, f"{sigma[name]:g}" if name in sigma else "its own PRNU map and noise",
                  _f(share, 2)) for name, share in shares)
    rows += (("remainder (interactions, and the estimators' noise)", "",
              _f(mc.shares["remainder"], 2)),)
    n = t["instruments"]
    return [Heading("Assembly tolerances as distributions", 3),
            Paragraph(f"{n} instruments, each drawn from the 1-sigma tolerances of the "
                      "scene's [tolerances] table (the head's misalignments and defocus; "
                      "the lens's radius, glass melt and centre thickness, its focal length "
                      "following from the radius and the melt, its CCD at its own best "
                      "focus), rendered, calibrated on its own sweep "
                      "and scored on an independent one like the paper's experiment: max "
                      f"error p50 {_f(t['max_error_p50_arcsec'])}\", p95 "
                      f"{_f(t['max_error_p95_arcsec'])}\"; random 3 sigma p50 "
                      f"{_f(t['three_sigma_p50_arcsec'])}\", p95 "
                      f"{_f(t['three_sigma_p95_arcsec'])}\". Each tolerance's share of the "
                      "max error's variance is its first-order Sobol' index (given-data "
                      "bins for the geometric ones, a pick-freeze re-exposure for the sensor: "
                      "docs/flight.md); at this population they carry noise of order "
                      f"{1 / n ** 0.5:.1g}. The largest: {t['dominant']}. A calibration made "
                      "on the instrument as built absorbs most of what its assembly errors "
                      "do to the image; what is left varies with its sensor and its noise."),
            Table(("draw", "1 sigma", "share of the variance (first-order)"), rows),
            Image("tolerance_monte_carlo.png",
                  f"Over {n} instruments drawn from the assembly tolerances: the "
                  "calibrated max error over the whole field (the paper's 2\" dashed) and "
                  "the random 3 sigma (the paper's 1.2\" dashed).",
                  f"Two histograms over {n} instruments: the calibrated maximum error and "
                  "the random 3 sigma, each with the paper's figure as a dashed line.")]
