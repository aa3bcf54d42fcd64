"""The unknowns' runner: each level rendered once for all its points, the summary's keys,
the same numbers on a rerun, the report's pieces."""

from __future__ import annotations

import dataclasses
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

import sunstrip.reproduce_plan as plan
from centroid.registry import EstimatorSpec
from report import unknowns as unknowns_report
from scenes.load import load_scene
from sunstrip.reproduce_unknowns import FULL, QUICK, UnknownsPlan, level_label, run_unknowns
from validation.experiment import reference_from_frames
from validation.sensors import sensor_monte_carlo
from validation.unknowns_score import HEADLINE, ROW_NAMES
from validation.unknowns_summary import annotate, summary

TINY = UnknownsPlan("tiny", 4, 41, 40, (("focal_length_fraction", (-0.005, 0.005)),
                                        ("solar_distance_au", (1.0,)),
                                        ("source_spectrum", ("sun", "lamp_2856k"))))
SIZES = dataclasses.replace(plan.QUICK, sensors=2)


def _run(scene, cache):
    pre = plan.execute([plan.calibration_request("calibration", scene.sweep, 41),
                        plan.test_request("test", scene.sweep, 41)], scene, SIZES, cache,
                       lambda m: None)
    cal, test = pre["calibration"], pre["test"]
    ref = reference_from_frames(cal.x)
    res = run_unknowns(scene, SIZES, cache, plan=TINY,
                       preset_sweeps=(cal.x, cal.stage_rad, test.x, test.stage_rad),
                       peak_irradiance=float(cal.x.max()), reference=ref, central_deg=0.8)
    return res, (cal, test, ref)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    cache = tmp_path_factory.mktemp("unknowns")
    scene = load_scene("feng1987_mono")
    rendered = Counter()
    real = plan.run_render

    def counting(sc, out, **kw):
        rendered[out.name.rsplit("-", 1)[0]] += 1
        return real(sc, out, **kw)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(plan, "run_render", counting)
        res, preset = _run(scene, cache)
    return scene, cache, res, preset, rendered


def test_each_level_is_rendered_once_for_all_its_points(tiny):
    _, _, res, _, rendered = tiny
    # one wavelength: no band for a lamp to weigh, so the spectrum keeps the Sun alone
    assert res.levels["source_spectrum"] == ("sun",)
    by_level = Counter(p.level for p in res.points)
    assert len(by_level) == 2 and set(by_level.values()) == {2}
    ours = {k: v for k, v in rendered.items() if k.startswith("unknowns-")}
    assert ours == {f"{level_label(lv)}-{kind}": 1 for lv in by_level
                    for kind in ("calibration", "test")}
    assert res.renders == 4 and res.cal_count == 41 and res.test_count == 40


def test_the_rows_are_finite_and_the_summary_has_its_keys(tiny):
    _, _, res, _, _ = tiny
    for name in ROW_NAMES:
        assert res.rows[name].shape == (4,) and np.all(np.isfinite(res.rows[name])), name
    assert np.all(res.rows["max_error_untruncated_arcsec"] <= res.rows[HEADLINE])
    assert np.all(res.rows["p99_error_arcsec"] <= res.rows[HEADLINE])
    assert np.all(res.rows["subdivision_max_error"]
                  == pytest.approx(res.pixel_arcsec / res.rows[HEADLINE]))
    s = summary(res)
    assert {"points", "parameters", "rows", "shares"} <= set(s)
    assert s["n_points"] == len(s["points"]) == 4
    assert {p["name"] for p in s["parameters"]} >= {"threshold_fraction", "full_well_e"}
    assert all(p["reason"] for p in s["parameters"])
    for name, row in s["rows"].items():
        assert {"median", "p5", "p95", "holds_fraction"} <= set(row), name
        assert row["p5"] <= row["median"] <= row["p95"]
    h = s["rows"][HEADLINE]["holds_fraction"]
    assert h == np.mean(res.rows[HEADLINE] <= 2.0)
    assert "remainder" in s["shares"] and "source_spectrum" not in s["shares"]


def test_the_population_at_the_preset_threshold_is_the_sensor_monte_carlo(tiny):
    scene, _, res, (cal, test, ref), _ = tiny
    pop = res.population
    mc = sensor_monte_carlo(cal.x, cal.stage_rad, test.x, test.stage_rad, scene,
                            sensors=2, realizations=SIZES.sweep_realizations,
                            specs=(EstimatorSpec(name="truncation_aware"),), reference=ref)[0]
    k = pop.thresholds.index(0.10)
    assert np.array_equal(pop.max_error_arcsec[0, :, k], mc.max_error_arcsec)


def test_a_rerun_renders_nothing_and_gives_the_same_numbers(tiny, monkeypatch):
    scene, cache, res, _, _ = tiny

    def fail(*args, **kwargs):
        raise AssertionError("rendered again")

    monkeypatch.setattr(plan, "run_render", fail)
    again, _ = _run(scene, cache)
    for name in ROW_NAMES:
        assert np.array_equal(again.rows[name], res.rows[name]), name
    assert np.array_equal(again.population.max_error_arcsec, res.population.max_error_arcsec)


def test_the_report_pieces(tiny):
    scene, _, res, _, _ = tiny
    u = summary(res)
    table = [{"key": "calibrated_max_error_arcsec"}, {"key": "fov_deg"}]
    annotate(table, u)
    assert table[1]["unknowns"] is None
    spread, holds = unknowns_report.cells(table[0])
    assert spread.startswith(f"{u['rows'][HEADLINE]['median']:.3g} (")
    assert holds.endswith("%")
    m = {"unknowns": u, "calibrated_max_error_arcsec": float(res.rows[HEADLINE][0])}
    blocks = unknowns_report.section(SimpleNamespace(scene=scene), m)
    text = " ".join(getattr(b, "text", "") for b in blocks)
    assert f"holds in {100 * u['rows'][HEADLINE]['holds_fraction']:.0f} %" in text
    assert "The preset is one point" in text
    figs = unknowns_report.figures(m)
    assert set(figs) == {"unknowns_threshold.png", "unknowns_shares.png"}
    assert all(isinstance(f, Figure) and f.axes for f in figs.values())


def test_the_plans_sizes():
    assert FULL.points >= 64 and QUICK.points >= 16
    assert (FULL.cal_count, FULL.test_count, QUICK.cal_count, QUICK.test_count) == \
        (301, 451, 91, 121)
    assert all(len(lv) == 2 for name, lv in QUICK.levels if name != "source_spectrum")
