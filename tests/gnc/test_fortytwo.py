"""The FSS block parses as NASA 42 reads it (Source/42init.c, InOut/SC_Simple.txt).

The layout below is the structural facts of 42's example file and parser, not their text:
the section header line (42 checks only that it starts with '*'), the count, a separator
line per sensor, then seven lines each read by one fscanf format before the '!' comment.
"""

import numpy as np
import pytest

from scenes.units import ARCSEC, DEG
from sunstrip.gnc.fortytwo import MIN_QUANT_DEG, fss_block

#: (the example file's comment on the line, the parser's fscanf conversions)
LAYOUT = (
    ("Sample Time,sec", "lf"),
    ("Mounting Angles (deg), Seq in Body", "lf lf lf ld"),
    ("Boresight Axis X_AXIS, Y_AXIS, or Z_AXIS", "s"),
    ("H, V FOV Size, deg", "lf lf"),
    ("Noise Equivalent Angle, deg RMS", "lf"),
    ("Quantization, deg", "lf"),
    ("Flex Node Index", "ld"),
)
CONVERT = {"lf": float, "ld": int, "s": str}


def scan(line: str, formats: str) -> list:
    """fscanf(line, "<formats> %[^\\n]"): the values before the comment, typed."""
    values = line.partition("!")[0]
    words = values.split()
    kinds = formats.split()
    assert len(words) == len(kinds), (line, formats)
    out = []
    for w, k in zip(words, kinds, strict=True):
        if k == "ld":
            assert w.lstrip("-").isdigit(), w          # %ld stops at a '.'
        out.append(CONVERT[k](w))
    return out


def parse(text: str) -> list[list]:
    lines = text.splitlines()
    assert lines[0].startswith("*") and "Fine Sun Sensor" in lines[0]
    (count,) = scan(lines[1], "ld")
    assert "Number of Fine Sun Sensors" in lines[1] and count == 1
    assert lines[2].startswith("=") and "FSS 0" in lines[2]
    assert len(lines) == 3 + len(LAYOUT)
    fields = []
    for line, (comment, formats) in zip(lines[3:], LAYOUT, strict=True):
        assert line.split("!", 1)[1].strip() == comment
        fields.append(scan(line, formats))
    return fields


@pytest.mark.parametrize("two_axis", [False, True])
def test_the_block_is_42s_layout_filled_from_the_model(synthetic, two_axis):
    model = synthetic(two_axis)
    text, notes = fss_block(model)
    sample, mounting, bore, fov, nea, quant, node = parse(text)
    assert sample == [pytest.approx(model.timing.frame_period_ms / 1000)]
    assert mounting == [0.0, 0.0, 0.0, 123] and bore == ["Z_AXIS"] and node == [0]
    lo, hi = model.axes["x"].field_deg
    assert fov[0] == pytest.approx(2 * min(-lo, hi))
    v = model.axes["y"].field_deg if two_axis else model.cross_field_deg
    assert fov[1] == pytest.approx(2 * min(-v[0], v[1]))
    want = max(a.noise_equivalent_angle_arcsec for a in model.axes.values()) * ARCSEC / DEG
    assert nea == [pytest.approx(want, rel=1e-8)]
    assert quant == [MIN_QUANT_DEG]          # the model is not quantised; 42 needs a step
    assert any("bias table" in n for n in notes)
    assert any("truncated zones" in n for n in notes)
    assert any("one axis" in n for n in notes) != two_axis


def test_42s_model_on_the_block_flags_the_field_like_the_model(synthetic):
    """42's FssModel validity (|H|, |V| < half field, s_z > 0) on our field's nodes."""
    model = synthetic(True)
    _, _, _, fov, *_ = parse(fss_block(model)[0])
    half = np.deg2rad(np.asarray(fov) / 2)
    x = np.deg2rad(np.asarray(model.grid.angle_x_deg))
    flags = np.asarray(model.axes["x"].flags)[0, 5]
    inside_42 = np.abs(x) < half[0]
    whole = flags == 0
    assert inside_42[whole].all()            # 42 accepts every node the model calls whole
    assert not inside_42[(flags & 1) != 0].any()    # and none without the Sun
