"""NASA 42's fine sun sensor, filled from an error model: the spacecraft file's FSS section.

42 (``Source/42init.c``) reads the section as: a header line starting with ``*``, the
number of sensors, then per sensor a separator line and seven lines, each a value (or
values) followed by ``!`` and a comment: sample time (s); three mounting angles (deg) and
the Euler sequence (``A2C``, body to sensor); the boresight axis; the H and V field of
view (full widths, deg); the noise-equivalent angle (deg rms); the quantisation (deg);
the flex node index. Its model (``FssModel``): with the boresight Z, H angle =
atan2(s_x, s_z), V angle = atan2(s_y, s_z); valid when both are strictly inside half the
field and s_z > 0; each angle plus NEA times a unit normal, rounded to the quantisation.
"""

from __future__ import annotations

import numpy as np

from scenes.units import ARCSEC, DEG
from sunstrip.gnc.model import ErrorModel

HEADER = "************************* Fine Sun Sensor *******************************"
SEPARATOR = "=============================== FSS {index} ==================================="
#: 42 rounds Signal / Quant to an integer count: a zero quantisation divides by zero.
#: A model without quantisation gets this step (1e-6 deg = 0.0036"), far below its NEA.
MIN_QUANT_DEG = 1e-6
COMMENT_COLUMN = 30


def _line(values: str, comment: str) -> str:
    return f"{values:<{COMMENT_COLUMN}}! {comment}"


def _g(x: float) -> str:
    return f"{x:.9g}"


def fov_sizes_deg(model: ErrorModel) -> tuple[float, float]:
    """42's H and V field sizes: twice the largest half-angle symmetric about the boresight
    inside the model's valid field (x, then y or the one-axis cross field)."""
    def size(lo_hi) -> float:
        lo, hi = lo_hi
        return 2 * max(0.0, min(-lo, hi))

    h = size(model.axes["x"].field_deg)
    v = size(model.axes["y"].field_deg if "y" in model.axes else model.cross_field_deg)
    return h, v


def fss_block(model: ErrorModel, index: int = 0, node: int = 0) -> tuple[str, list[str]]:
    """The FSS section for one sensor, and what 42 cannot represent of the model.

    Returns
    -------
    text : the section (header, count 1, the sensor's eight lines), 42's layout
    notes : one sentence each, for the reader (they cannot go into 42's file)
    """
    t = model.timing
    m = model.mounting
    h, v = fov_sizes_deg(model)
    nea_arcsec = max(a.noise_equivalent_angle_arcsec for a in model.axes.values())
    quant_deg = max(max(a.quantisation_arcsec for a in model.axes.values()) * ARCSEC / DEG,
                    MIN_QUANT_DEG)
    lines = [
        HEADER,
        _line("1", "Number of Fine Sun Sensors"),
        SEPARATOR.format(index=index),
        _line(_g(t.frame_period_ms / 1000), "Sample Time,sec"),
        _line("  ".join(_g(a) for a in m.euler_deg) + f"  {m.euler_seq}",
              "Mounting Angles (deg), Seq in Body"),
        _line("Z_AXIS", "Boresight Axis X_AXIS, Y_AXIS, or Z_AXIS"),
        _line(f"{_g(h)}  {_g(v)}", "H, V FOV Size, deg"),
        _line(_g(nea_arcsec * ARCSEC / DEG), "Noise Equivalent Angle, deg RMS"),
        _line(_g(quant_deg), "Quantization, deg"),
        _line(str(node), "Flex Node Index"),
    ]
    return "\n".join(lines) + "\n", limitations(model, quant_deg)


def limitations(model: ErrorModel, quant_deg: float) -> list[str]:
    """What the 42 block leaves out of ``model``, with the model's own figures."""
    notes = []
    for name, axis in model.axes.items():
        bias = np.asarray(axis.bias_arcsec, dtype=np.float64)
        sig = np.asarray(axis.sigma.sigma_arcsec, dtype=np.float64)
        notes.append(
            f"axis {name}: 42 has no bias table; the model's bias after calibration is up "
            f"to {np.nanmax(np.abs(bias)):.3f}\" ({np.sqrt(np.nanmean(bias**2)):.3f}\" "
            "rms over the valid nodes), a function of both angles that 42 sets to zero")
        notes.append(
            f"axis {name}: 42 has one noise-equivalent angle for both axes and all angles; "
            f"the model's sigma runs from {np.nanmin(sig):.3f}\" to {np.nanmax(sig):.3f}\" "
            f"over its bins (NEA written: the larger axis's pooled "
            f"{max(a.noise_equivalent_angle_arcsec for a in model.axes.values()):.3f}\")")
        if axis.truncated_deg:
            zones = ", ".join(f"{a:.3f}..{b:.3f}" for a, b in axis.truncated_deg)
            notes.append(f"axis {name}: the truncated zones ({zones} deg), where the image "
                         "runs off the array, are ordinary field to 42")
        lo, hi = axis.field_deg
        if not np.isclose(-lo, hi, atol=1e-9):
            notes.append(f"axis {name}: the valid field {lo:.4f}..{hi:.4f} deg is not "
                         "symmetric; 42's field is, so the block uses the smaller half")
    if len(model.axes_measured) == 1:
        notes.append("one axis: 42's sensor gives both angles; its V angle is not measured "
                     "by this sensor (V field written: the model's assumed cross field)")
    if len(model.grid.distance_au) > 1:
        notes.append("42 has no dependence on the solar distance; the block uses the "
                     f"reference distance {model.reference_distance_au:g} AU")
    t = model.timing
    notes.append(f"42 samples without latency or filter; the tracker's output is "
                 f"{t.latency_frames} frame ({t.latency_s:g} s) late, filter gain "
                 f"{t.filter_alpha:g}")
    if quant_deg == MIN_QUANT_DEG:
        notes.append(f"the model's output is not quantised; 42 needs a step (0 divides by "
                     f"zero): {MIN_QUANT_DEG:g} deg written")
    notes.append("42 rounds a count as (long)(x + 0.5), which truncates towards zero: "
                 "negative angles are biased by up to one quantisation step")
    notes.append("42 flags only a box field and eclipse: the model's node validity "
                 "(saturation, uncharacterised angles) is not represented")
    return notes
