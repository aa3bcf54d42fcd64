"""detector.cti against arcticpy (its committed reference, and arcticpy itself where it
imports), and the readout's own properties: no traps, trail direction, charge ledger."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from detector.cti import CtiModel, Trap, Well, add_cti, cti_ledger, express_matrix

REFERENCE = json.loads((Path(__file__).parent / "data" / "arctic_reference.json").read_text())


def _model(case: dict) -> CtiModel:
    return CtiModel(traps=tuple(Trap(d, t) for d, t in case["traps"]),
                    well=Well(case["full_well_depth_e"], 0.0, case["well_fill_power"]),
                    readout_end=case["readout_end"], prescan_pixels=case["prescan_pixels"],
                    express=case["express"])


@pytest.mark.parametrize("case", REFERENCE["cases"],
                         ids=[f"{c['strip']}-x{c['express']}-{c['readout_end']}"
                              for c in REFERENCE["cases"]])
def test_trail_equals_arcticpy_reference(case):
    strip = np.array(REFERENCE["strips"][case["strip"]])
    ours = add_cti(strip, _model(case))
    ref = np.array(case["trailed_e"])
    assert np.abs(ref - strip).max() > 0.1  # the case trails visibly
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("case", [c for c in REFERENCE["cases"] if c["express"] > 0],
                         ids=[f"{c['strip']}-x{c['express']}-{c['readout_end']}"
                              for c in REFERENCE["cases"] if c["express"] > 0])
def test_batched_readout_equals_the_reference_for_every_strip(case):
    """All three reference strips read out together, each row against the one-strip loop
    and (its own) against arcticpy's reference: to the bit."""
    strips = np.array([REFERENCE["strips"][k] for k in ("rendered", "packet", "faint")])
    model = _model(case)
    batch = cti_ledger(strips, model, batched=True)
    loop = cti_ledger(strips, model, batched=False)
    for ours, theirs in zip(batch, loop, strict=True):
        assert np.array_equal(ours, theirs)
    row = ("rendered", "packet", "faint").index(case["strip"])
    assert np.array_equal(batch[0][row], np.array(case["trailed_e"]))


def test_batched_ledger_closes_with_every_transfer():
    rng = np.random.default_rng(4)
    strips = rng.exponential(2e3, (5, 40)) * (rng.random((5, 40)) < 0.5)
    model = CtiModel((Trap(3.0, 0.74), Trap(8.0, 7.7)), Well(2e4, 0.0, 0.478),
                     readout_end="first", prescan_pixels=2, express=0)
    out, restored, left = cti_ledger(strips, model, batched=True)
    assert np.array_equal(out, cti_ledger(strips, model, batched=False)[0])
    np.testing.assert_allclose(out.sum(axis=1), strips.sum(axis=1) + restored - left,
                               rtol=1e-13)


def test_trail_equals_arcticpy_when_importable():
    ac = pytest.importorskip("arcticpy")
    case = REFERENCE["cases"][0]
    strip = np.array(REFERENCE["strips"][case["strip"]])
    column = strip[::-1][:, None]
    theirs = ac.add_cti(column, parallel_traps=[ac.TrapInstantCapture(density=d,
                                                                      release_timescale=t)
                                                for d, t in case["traps"]],
                        parallel_ccd=ac.CCD(full_well_depth=case["full_well_depth_e"],
                                            well_fill_power=case["well_fill_power"]),
                        parallel_roe=ac.ROE(), parallel_express=case["express"],
                        parallel_prune_frequency=0, verbosity=0)[::-1, 0]
    np.testing.assert_allclose(add_cti(strip, _model(case)), theirs, rtol=1e-12, atol=1e-9)


def test_zero_traps_leave_the_strip_exactly():
    strip = np.array(REFERENCE["strips"]["rendered"])
    model = CtiModel((Trap(0.0, 0.74), Trap(0.0, 37.0)), Well(5e5))
    assert model.is_null
    assert np.array_equal(add_cti(strip, model), strip)


@pytest.mark.parametrize("end", ["last", "first"])
def test_trail_points_away_from_the_readout(end):
    strip = np.zeros(60)
    strip[30] = 5e4
    out = add_cti(strip, CtiModel((Trap(5.0, 4.0),), Well(5e5), readout_end=end, express=0))
    behind = slice(0, 30) if end == "last" else slice(31, 60)
    ahead = slice(31, 60) if end == "last" else slice(0, 30)
    assert out[30] < strip[30]
    assert np.all(out[ahead] == 0.0)
    assert out[behind].sum() > 0.0
    # the trail decays away from the packet
    trail = out[behind][::-1] if end == "last" else out[behind]
    assert trail[0] > trail[5] > trail[20]


def test_charge_ledger_closes_with_every_transfer():
    """express = 0: sum(out) = sum(in) + R - L exactly, R the traps' content restored at
    each pass's start (arCTIc counts it again), L what is left in them at its end (lost
    beyond the array); the readout is not charge-conserving by itself."""
    model = CtiModel(tuple(Trap(d, t) for d, t in REFERENCE["cases"][0]["traps"]), Well(5e5),
                     express=0)
    packet = np.zeros(80)
    packet[50] = 8e4
    for strip in (np.array(REFERENCE["strips"]["rendered"]), packet):
        out, restored, left = cti_ledger(strip, model)
        assert restored > 0.0 and left > 0.0
        np.testing.assert_allclose(out.sum(), strip.sum() + restored - left, rtol=1e-13)


def test_express_multipliers_count_every_transfer():
    m = express_matrix(150, 5, offset=3)
    np.testing.assert_allclose(m.sum(axis=0), np.arange(1, 151) + 3)
    assert m.shape == (5, 150)
