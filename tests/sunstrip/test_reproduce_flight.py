"""sunstrip.reproduce_flight on closed-form strips: every case of the plan, band included."""

import dataclasses

import numpy as np

from scenes.load import load_scene
from sunstrip.reproduce_flight import flight_results
from sunstrip.reproduce_job import PRESET_SPEC
from sunstrip.reproduce_plan import QUICK, Render, flight_requests
from validation.trade import analytic_strips


def test_flight_results_cover_transfer_band_and_thermal():
    scene = load_scene("feng1987_mono")
    sizes = dataclasses.replace(QUICK, band_transfer=True, flight_count=121)
    r = {}
    for req in flight_requests(scene, sizes):
        sc = req.scene(scene, sizes)
        angles = sc.sweep.angles_rad()
        r[req.label] = Render(sc, {"x": analytic_strips(sc, angles)}, angles, 0.0, False)
    fr = flight_results(r, sizes, PRESET_SPEC)
    assert fr.transfer[0].label.startswith("the lab")
    assert fr.band_transfer is not None and len(fr.band_transfer.tests) == 1
    assert fr.thermal.temperatures_c == (-20.0, 0.0, 20.0, 40.0, 60.0)
    assert np.isfinite(fr.thermal.max_error_arcsec).all()
    # the analytic strips are an ideal lens: the medium alone changes nothing
    medium = fr.transfer[1]
    assert medium.max_error_arcsec == medium.self_max_error_arcsec
    assert fr.optics["lab"]["focal_length_change_um"] > 0
