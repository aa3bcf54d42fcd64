"""NASA 42's fine sun sensor, filled from an error model: the spacecraft file's FSS section.

42 reads the section in ``InitSpacecraft`` (``Source/42init.c``): a header line that must
start with ``*``, the number of sensors, then per sensor a separator line and seven lines,
each read by one ``fscanf`` of the values followed by ``" %[^\\n] %[\\n]"``: whatever
follows the values on the line (here ``!`` and a comment) is read and dropped, so every
line needs a comment and a token needs a space before it. In order: sample time (s);
three mounting angles (deg) and the Euler sequence (``A2C``, body to sensor); the
boresight axis; the H and V field of view (full widths, deg); the noise-equivalent angle
(deg rms); the quantisation (deg); the node (of body 0; 0 is its mass centre when it has
no node file). 42 exits if the sample time is below its step DTSIM (``Inp_Sim.txt``) and
otherwise samples every ``(long)(SampleTime/DTSIM + 0.5)`` steps; :func:`fss_block` writes
a whole number of steps, which that rounding returns unchanged.

Its model (``FssModel``, ``Source/42sensors.c``), once per sample: with the boresight Z,
H angle = atan2(s_x, s_z), V angle = atan2(s_y, s_z); valid when both are strictly inside
half the field and s_z > 0 (and not in eclipse); each angle plus NEA times a unit normal,
rounded to the quantisation; the result is held until the next sample.
"""

from __future__ import annotations

import math

import numpy as np

from scenes.units import ARCSEC, DEG
from sunstrip.gnc.model import ErrorModel

HEADER = "************************* Fine Sun Sensor *******************************"
SEPARATOR = "=============================== FSS {index} ==================================="
#: 42 rounds Signal / Quant to an integer count: a zero quantisation divides by zero.
#: A model without quantisation gets this step (1e-6 deg = 0.0036"), far below its NEA.
MIN_QUANT_DEG = 1e-6
#: The column of the ``!`` (later when the values are longer; always a space before it).
COMMENT_COLUMN = 30
#: 42's example step (``Inp_Sim.txt``: "Sim Duration, Step Size [sec]").
DTSIM_S = 0.1


def _line(values: str, comment: str) -> str:
    return f"{values:<{COMMENT_COLUMN - 1}} ! {comment}"


def _g(x: float) -> str:
    return f"{x:.9g}"


def _dtsim(dtsim_s: float) -> float:
    try:
        dt = float(dtsim_s)
    except (TypeError, ValueError):
        dt = math.nan
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"--dtsim: 42's simulation step (Inp_Sim.txt, Step Size) must be "
                         f"a finite number of seconds > 0, got {dtsim_s!r}")
    return dt


def check_sample_time(sample_time_s: float, dtsim_s: float) -> int:
    """The number of DTSIM steps 42 samples the sensor at, as ``InitSpacecraft`` counts
    them (``MaxCounter = (long)(SampleTime/DTSIM + 0.5)``); ValueError where 42 exits
    (a sample time below DTSIM)."""
    dt = _dtsim(dtsim_s)
    st = float(sample_time_s)
    if not math.isfinite(st):
        raise ValueError(f"FSS SampleTime: must be a finite number of seconds, got {st!r}")
    if st < dt:
        raise ValueError(f"FSS SampleTime {st!r} s smaller than DTSIM {dt!r} s "
                         "(42 exits; write at least one step)")
    return int(st / dt + 0.5)


def sample_steps(frame_period_s: float, dtsim_s: float) -> int:
    """Whole DTSIM steps per 42 sample: the fewest that are not shorter than the frame
    period (42 samples no faster than the sensor makes frames), at least one."""
    return max(1, math.ceil(frame_period_s / _dtsim(dtsim_s) - 1e-9))


def _sample_time_text(steps: int, dt: float) -> str:
    """``steps * dt`` as written: short where that reads back as the same steps, else exact."""
    st = steps * dt
    for text in (_g(st), repr(st)):
        if float(text) >= dt and int(float(text) / dt + 0.5) == steps:
            return text
    raise AssertionError((steps, dt))   # repr(st) reads back as st itself


def fov_sizes_deg(model: ErrorModel) -> tuple[float, float]:
    """42's H and V field sizes: twice the largest half-angle symmetric about the boresight
    inside the model's valid field (x, then y or the one-axis cross field)."""
    def size(lo_hi) -> float:
        lo, hi = lo_hi
        return 2 * max(0.0, min(-lo, hi))

    h = size(model.axes["x"].field_deg)
    v = size(model.axes["y"].field_deg if "y" in model.axes else model.cross_field_deg)
    return h, v


def fss_block(model: ErrorModel, index: int = 0, node: int = 0,
              dtsim_s: float = DTSIM_S) -> tuple[str, list[str]]:
    """The FSS section for one sensor, and what 42 cannot represent of the model.

    ``dtsim_s`` is 42's simulation step (``Inp_Sim.txt``); the sample time is written as
    :func:`sample_steps` whole steps, the frame period rounded up (ValueError
    ``--dtsim: ...`` unless it is finite and > 0).

    Returns
    -------
    text : the section (header, count 1, the sensor's eight lines), 42's layout
    notes : one sentence each, for the reader (they cannot go into 42's file)
    """
    dt = _dtsim(dtsim_s)
    t = model.timing
    m = model.mounting
    steps = sample_steps(t.frame_period_ms / 1000, dt)
    sample_time = _sample_time_text(steps, dt)
    check_sample_time(float(sample_time), dt)
    h, v = fov_sizes_deg(model)
    nea_arcsec = max(a.noise_equivalent_angle_arcsec for a in model.axes.values())
    quant_deg = max(max(a.quantisation_arcsec for a in model.axes.values()) * ARCSEC / DEG,
                    MIN_QUANT_DEG)
    lines = [
        HEADER,
        _line("1", "Number of Fine Sun Sensors"),
        SEPARATOR.format(index=index),
        _line(sample_time, "Sample Time,sec"),
        _line("  ".join(_g(a) for a in m.euler_deg) + f"  {m.euler_seq}",
              "Mounting Angles (deg), Seq in Body"),
        _line("Z_AXIS", "Boresight Axis X_AXIS, Y_AXIS, or Z_AXIS"),
        _line(f"{_g(h)}  {_g(v)}", "H, V FOV Size, deg"),
        _line(_g(nea_arcsec * ARCSEC / DEG), "Noise Equivalent Angle, deg RMS"),
        _line(_g(quant_deg), "Quantization, deg"),
        _line(str(node), "Node"),
    ]
    notes = limitations(model, quant_deg) + sampling(model, steps, dt)
    return "\n".join(lines) + "\n", notes


def sampling(model: ErrorModel, steps: int, dtsim_s: float) -> list[str]:
    """What sampling every ``steps`` steps of ``dtsim_s`` does to rate, noise and latency."""
    t = model.timing
    frame = t.frame_period_ms / 1000
    period = steps * dtsim_s
    per_sample = period / frame
    nea = max(a.noise_equivalent_angle_arcsec for a in model.axes.values())
    plural = "s" if steps > 1 else ""
    rounded = (", the frame period rounded up to whole steps"
               if period > frame * (1 + 1e-9) else "")
    notes = [
        f"42 samples the sensor every {steps} step{plural} of DTSIM {dtsim_s:g} s "
        f"(Inp_Sim.txt): Sample Time {period:g} s, {1 / period:.4g} Hz against the "
        f"sensor's {t.update_rate_hz:.4g} Hz (frame period {frame:g} s); 42 exits on a "
        f"sample time below DTSIM and rounds it to whole steps, so the block writes whole "
        f"steps{rounded}"]
    if per_sample > 1 + 1e-9:
        notes.append(
            f"the sensor's frames in between are not seen: {per_sample:.3g} frames per 42 "
            f"sample, one of them used")
    m = math.floor(per_sample + 1e-9)
    example = (f"m = {m}, the frames of one sample period: {nea / math.sqrt(m):.3f}\""
               if m > 1 else "here a sample period spans one frame: m = 1")
    notes.append(
        f"the NEA written ({nea:.3f}\") is one frame's: 42 draws it afresh at each sample "
        f"and averages nothing; flight software that averages m of the sensor's frames "
        f"would see it fall by sqrt(m) ({example}), a choice for the user: the block keeps "
        f"one frame's NEA")
    grid = (f"0 to {steps - 1} steps, 0 to {(steps - 1) * dtsim_s:g} s, on 42's grid"
            if steps > 1 else "taken at the step it is read, 0 s, on 42's grid")
    notes.append(
        f"42 holds each sample until the next: the value the flight software reads is up "
        f"to one sample period ({period:g} s) old ({grid}), on top of the sensor's own "
        f"latency ({t.latency_s:g} s, not in 42) and the flight software's own sample time")
    return notes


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
    if len(model.grid.temperature_c) > 1:
        notes.append("42 has no dependence on the temperature; the block uses the "
                     f"reference temperature {model.reference_temperature_c:g} C (the "
                     "thermal error, in the model's bias, is dropped with it)")
    if model.sensors > 1:
        notes.append(f"42 flies one sensor; the model holds {model.sensors} (their bias "
                     "differs, and is dropped; the NEA is pooled over them)")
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
