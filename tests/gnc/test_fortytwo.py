"""The FSS block reads back as NASA 42 reads it: ``InitSpacecraft`` in ``Source/42init.c``.

:func:`read_fss` follows that function's FSS section: the same ``fscanf`` formats in the
same order on one stream (a header line that must start with '*', the count, per sensor a
separator line and seven value groups, each followed by ``" %[^\\n] %[\\n]"``, which reads
the rest of the line, the '!' comment, and drops it), then the same checks (the sample
time not below DTSIM, ``MaxCounter = (long)(SampleTime/DTSIM + 0.5)``, the boresight one
of 42's axis names, the node below body 0's node count, 1 without a node file). These are
structural facts of 42's source, not its text.
"""

import math
import re

import numpy as np
import pytest

from scenes.units import ARCSEC, DEG
from sunstrip.gnc.fortytwo import MIN_QUANT_DEG, check_sample_time, fss_block

#: C's conversions: what each one matches (after the leading white space it skips).
NUMBER = {
    "%lf": (r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?", float),
    "%ld": (r"[+-]?\d+", int),
    "%s": (r"\S+", str),
}
REST = " %[^\n] %[\n]"       # 42's tail after every value group: the comment, the newline
AXES = ("X_AXIS", "Y_AXIS", "Z_AXIS")    # DecodeString, after toupper


class Stream:
    """A FILE* for :meth:`scanf`: a C ``fscanf`` of the directives 42's reader uses."""

    def __init__(self, text: str):
        self.text, self.pos = text, 0

    def scanf(self, fmt: str) -> list:
        """The values ``fscanf(stream, fmt, ...)`` stores, as C does: a directive that
        does not match ends the call, the rest unread (42 never checks the count). Keeps
        where each stored value began in ``self.starts``."""
        out, self.starts = [], []
        for d in re.findall(r"%\[\^\\n\]|%\[\\n\]|%lf|%ld|%s|\s+", fmt.replace("\n", r"\n")):
            if d.isspace():                                  # any white space, newlines too
                self.pos = re.compile(r"\s*").match(self.text, self.pos).end()
                continue
            if d in NUMBER:
                self.pos = re.compile(r"\s*").match(self.text, self.pos).end()
                pattern, kind = NUMBER[d]
            else:                                            # scansets skip nothing
                pattern, kind = (r"[^\n]+", str) if d == r"%[^\n]" else (r"\n+", str)
            hit = re.compile(pattern).match(self.text, self.pos)
            if not hit:
                break
            self.starts.append(self.pos)
            self.pos = hit.end()
            out.append(kind(hit.group()))
        return out

    def group(self, formats: str) -> list:
        """One of 42's reads, ``formats`` + :data:`REST`: every value and then the rest of
        the line read (the comment, whatever it says) on the values' own line. The trailing
        ``%[\\n]`` never stores (the space before it has eaten the newline), as in C."""
        n = len(formats.split())
        got = self.scanf(formats + REST)
        assert len(got) >= n + 1, f"fscanf {formats!r}{REST!r} stored only {got!r}"
        *values, comment = got[:n + 1]
        first, rest = self.starts[0], self.starts[n]
        assert "\n" not in self.text[first:rest], (values, comment)    # not on their line
        return values


def read_fss(text: str, dtsim_s: float, num_nodes: int = 1) -> list[dict]:
    """``InitSpacecraft``'s Fine Sun Sensor section on ``text``: per sensor, what it keeps."""
    f = Stream(text)
    (header, *_) = f.scanf("%[^\n] %[\n]")
    assert header[0] == "*"                          # "Malformed SC input file before ..."
    (count,) = f.group("%ld")
    assert count >= 1                                # 0: 42 skips eight lines instead
    sensors = []
    for _ in range(count):
        f.scanf("%[^\n] %[\n]")                      # the "=== FSS i ===" separator
        fss = {}
        (fss["sample_time"],) = f.group("%lf")
        fss["max_counter"] = int(fss["sample_time"] / dtsim_s + 0.5)   # (long)(x + 0.5)
        assert fss["sample_time"] >= dtsim_s         # else 42 exits: smaller than DTSIM
        *fss["angles"], fss["seq"] = f.group("%lf %lf %lf %ld")
        (bore,) = f.group("%s")
        assert bore.upper() in AXES, bore            # else "Bogus input" and exit
        fss["bore"] = bore.upper()
        fss["fov"] = f.group("%lf %lf")
        (fss["nea"],) = f.group("%lf")
        (fss["quant"],) = f.group("%lf")
        (fss["node"],) = f.group("%ld")
        assert fss["node"] < num_nodes               # else "Node out of range" and exit
        sensors.append(fss)
    assert f.pos == len(f.text)                      # the next section (Star Tracker) follows
    return sensors


def with_frame_period(model, frame_period_ms: float):
    return model.model_copy(update={"timing": model.timing.model_copy(
        update={"frame_period_ms": frame_period_ms, "update_rate_hz": 1000 / frame_period_ms})})


@pytest.mark.parametrize("two_axis", [False, True])
def test_42s_reader_gets_every_field_of_the_model_back(synthetic, two_axis):
    model = synthetic(two_axis)
    text, notes = fss_block(model)
    (fss,) = read_fss(text, 0.1)
    assert fss["sample_time"] == 0.1 and fss["max_counter"] == 1     # 10 ms frames: 1 step
    assert fss["angles"] == list(model.mounting.euler_deg) == [0.0, 0.0, 0.0]
    assert fss["seq"] == model.mounting.euler_seq == 123
    assert fss["bore"] == "Z_AXIS" and fss["node"] == 0
    lo, hi = model.axes["x"].field_deg
    assert fss["fov"][0] == pytest.approx(2 * min(-lo, hi))
    v = model.axes["y"].field_deg if two_axis else model.cross_field_deg
    assert fss["fov"][1] == pytest.approx(2 * min(-v[0], v[1]))
    want = max(a.noise_equivalent_angle_arcsec for a in model.axes.values()) * ARCSEC / DEG
    assert fss["nea"] == pytest.approx(want, rel=1e-8)
    assert fss["quant"] == MIN_QUANT_DEG      # the model is not quantised; 42 needs a step
    assert any("bias table" in n for n in notes)
    assert any("truncated zones" in n for n in notes)
    assert any("one axis" in n for n in notes) != two_axis


def test_a_quantised_model_gives_42_its_step_and_the_node_asked_for(synthetic):
    model = synthetic(False, quantisation_arcsec=0.5)
    (fss,) = read_fss(fss_block(model, node=2)[0], 0.1, num_nodes=3)
    assert fss["quant"] == pytest.approx(0.5 * ARCSEC / DEG, rel=1e-8)
    assert fss["node"] == 2


@pytest.mark.parametrize(("frame_ms", "dtsim", "steps", "sample"), [
    (10.0, 0.1, 1, 0.1),          # 42's example step: one step, above the frame period
    (9.76, 0.1, 1, 0.1),
    (9.76, 0.005, 2, 0.01),       # 1.95 steps: rounded up to 2
    (10.0, 0.01, 1, 0.01),        # the step equal to the frame period: exactly it
    (9.76, 0.00976, 1, 0.00976),
    (10.0, 0.003, 4, 0.012),      # 3.33 steps: 4, slower than the sensor
    (10.0, 0.001, 10, 0.01),
    (10.0, 0.1 / 3, 1, 0.1 / 3),  # 9 digits would read back below the step: written exact
])
def test_the_sample_time_is_whole_42_steps(synthetic, frame_ms, dtsim, steps, sample):
    model = with_frame_period(synthetic(True), frame_ms)
    text, notes = fss_block(model, dtsim_s=dtsim)
    (fss,) = read_fss(text, dtsim)
    assert fss["sample_time"] == pytest.approx(sample, rel=1e-12)
    assert fss["max_counter"] == steps == check_sample_time(fss["sample_time"], dtsim)
    assert fss["sample_time"] == pytest.approx(steps * dtsim, rel=1e-12)   # what 42 uses
    assert fss["sample_time"] >= frame_ms / 1000 - 1e-12      # never faster than frames
    rate = next(n for n in notes if n.startswith("42 samples the sensor every"))
    assert f"every {steps} step" in rate and f"Sample Time {sample:g} s" in rate
    assert any("up to one sample period" in n and f"({sample:g} s)" in n for n in notes)
    assert any("one frame's" in n and "sqrt(m)" in n for n in notes)
    assert any("frames in between are not seen" in n for n in notes) == (
        sample > frame_ms / 1000 * (1 + 1e-9))


def test_the_nea_note_gives_the_averaging_figure_and_keeps_the_nea(synthetic):
    model = synthetic(True)
    nea = max(a.noise_equivalent_angle_arcsec for a in model.axes.values())
    text, notes = fss_block(model, dtsim_s=0.1)          # 10 frames per sample
    (note,) = [n for n in notes if "sqrt(m)" in n]
    assert "m = 10" in note and f"{nea / math.sqrt(10):.3f}\"" in note
    assert read_fss(text, 0.1)[0]["nea"] == pytest.approx(nea * ARCSEC / DEG, rel=1e-8)


def test_check_sample_time_refuses_below_the_step_as_42_does():
    with pytest.raises(ValueError, match=r"^FSS SampleTime 0\.00976 s smaller than DTSIM "
                                         r"0\.1 s") as err:
        check_sample_time(0.00976, 0.1)
    assert "\n" not in str(err.value)
    assert check_sample_time(0.1, 0.1) == 1
    assert check_sample_time(0.25, 0.1) == 3          # 42 rounds 2.5 steps to 3
    assert check_sample_time(0.24, 0.1) == 2
    with pytest.raises(ValueError, match="SampleTime"):
        check_sample_time(math.nan, 0.1)


@pytest.mark.parametrize("dtsim", [0.0, -0.1, math.nan, math.inf])
def test_fss_block_refuses_a_step_that_is_not_positive(synthetic, dtsim):
    with pytest.raises(ValueError, match=r"^--dtsim: ") as err:
        fss_block(synthetic(False), dtsim_s=dtsim)
    assert "\n" not in str(err.value)


def test_every_line_has_a_space_before_its_comment(synthetic):
    model = synthetic(True)
    long_angles = model.mounting.model_copy(
        update={"euler_deg": [123.456789012, -98.7654321, 45.6789012345]})
    text, _ = fss_block(model.model_copy(update={"mounting": long_angles}))
    lines = text.splitlines()
    for line in lines[1:2] + lines[3:]:
        values, bang, _ = line.partition("!")
        assert bang and values.endswith(" ") and values.strip(), line
    assert len(lines[4].partition("!")[0]) > 30                 # past the comment column
    assert lines[-1].split("!", 1)[1].strip() == "Node"         # 42's example files' word
    (fss,) = read_fss(text, 0.1)
    assert fss["angles"] == pytest.approx([123.456789012, -98.7654321, 45.6789012345])


def test_the_reader_is_strict_where_42_is():
    """A token run into its '!' is one %s word to 42 (DecodeString exits on it), and a
    line without a comment makes " %[^\\n]" read the next line as the comment."""
    good = (
        "* FSS\n1 ! n\n=== FSS 0 ===\n0.1 ! t\n0 0 0 123 ! a\nZ_AXIS ! b\n2 2 ! f\n"
        "0.001 ! e\n0.0001 ! q\n0 ! n\n")
    assert read_fss(good, 0.1)[0]["bore"] == "Z_AXIS"
    assert read_fss(re.sub(r"! .*", "! whatever", good), 0.1) == read_fss(good, 0.1)
    with pytest.raises(AssertionError, match="Z_AXIS!"):
        read_fss(good.replace("Z_AXIS ! b", "Z_AXIS! b"), 0.1)
    with pytest.raises(AssertionError):
        read_fss(good.replace("0.1 ! t", "0.1"), 0.1)
    with pytest.raises(AssertionError):
        read_fss(good.replace("0.1 ! t", "0.05 ! t"), 0.1)   # below DTSIM


def test_42s_model_on_the_block_flags_the_field_like_the_model(synthetic):
    """42's FssModel validity (|H|, |V| < half field, s_z > 0) on our field's nodes."""
    model = synthetic(True)
    (fss,) = read_fss(fss_block(model)[0], 0.1)
    half = np.deg2rad(np.asarray(fss["fov"]) / 2)
    x = np.deg2rad(np.asarray(model.grid.angle_x_deg))
    flags = np.asarray(model.axes["x"].flags)[0, 0, 0, 5]
    inside_42 = np.abs(x) < half[0]
    whole = flags == 0
    assert inside_42[whole].all()            # 42 accepts every node the model calls whole
    assert not inside_42[(flags & 1) != 0].any()    # and none without the Sun
