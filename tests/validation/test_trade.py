"""Trade studies, the pure parts: study files, the grid, hashes, the analytic strips, a point."""

import math
from pathlib import Path

import numpy as np
import pytest

from centroid.registry import EstimatorSpec
from scenes import sun as sunlib
from scenes.load import load_scene, replace
from validation.profile import centroid_px, projected_disc
from validation.trade import FIGURES, analytic_strips, evaluate_point, pareto_front
from validation.trade_schema import Settings, StudyError, plan_study, point_hash

ROOT = Path(__file__).resolve().parents[2]
TINY = Settings(sweep_count=61, fixed_spp=1, s_curve_spp=1, sweep_spp=1, realizations=40)


def _study(tmp_path, text: str) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("angle_deg", [0.0, 0.37, -1.1])
def test_analytic_strips_are_the_exact_pixel_average_of_the_ideal_lens(angle_deg):
    scene = load_scene("feng1987_mono")
    angle = math.radians(angle_deg)
    radius = sunlib.semidiameter_rad(scene.sun.au)
    coeffs = scene.sun.limb_coefficients
    # the same pixel averages by a 4096-point midpoint rule of the projection itself
    f, p, n = scene.lens.focal_length_mm, scene.ccd.pitch_um * 1e-3, scene.ccd.n_pixels
    x = ((np.arange(n) - n / 2)[:, None] + (np.arange(4096) + 0.5)[None, :] / 4096) * p
    l0 = sunlib.central_radiance(scene.sun.spectral_irradiance_w_m2_nm, radius, coeffs)
    ref = scene.lens_transmittance * scene.lens.aperture_mm * l0 / f * projected_disc(
        (x - f * math.tan(angle)) / f, radius, coeffs).mean(axis=1)
    strip = analytic_strips(scene, np.array([angle]))[0]
    assert np.abs(strip - ref).max() <= 1e-5 * ref.max()


def test_analytic_band_power_is_the_transmitted_sunlight():
    scene = load_scene("feng1987_mono")
    strip = analytic_strips(scene, np.zeros(1))[0]
    power = strip.sum() * scene.ccd.pitch_um * 1e-3
    incident = scene.sun.spectral_irradiance_w_m2_nm * scene.lens.aperture_mm
    assert power / incident == pytest.approx(scene.lens_transmittance, rel=1e-4)
    assert centroid_px(strip[None])[0] == pytest.approx((scene.ccd.n_pixels - 1) / 2, abs=1e-6)


def test_product_and_zip_grids(tmp_path):
    plan = plan_study(_study(tmp_path, """
[vary]
"ccd.pitch_um" = [13.5, 27.0]
lens.focal_length_mm = [80.0, 96.43, 120.0]
"estimator.name" = ["centroid", "windowed"]
"""))
    assert len(plan.points) == 12
    assert plan.keys == ("ccd.pitch_um", "lens.focal_length_mm", "estimator.name")
    p = plan.points[-1]
    assert (p.scene.ccd.pitch_um, p.scene.lens.focal_length_mm, p.spec.name) \
        == (27.0, 120.0, "windowed")
    assert plan.base_design.scene == load_scene("feng1987")
    zipped = plan_study(_study(tmp_path, """
combine = "zip"
[fixed]
"detector.noise_model" = "paper"
[vary]
"detector.paper_delta" = [0.005, 0.02]
"estimator.threshold_fraction" = [0.2, 0.3]
"""))
    assert [(p.scene.detector.paper_delta, p.spec.threshold_fraction) for p in zipped.points] \
        == [(0.005, 0.2), (0.02, 0.3)]
    assert all(p.scene.detector.noise_model == "paper" for p in zipped.points)


@pytest.mark.parametrize("name", ["pitch_focal", "noise_threshold"])
def test_shipped_studies_plan(name):
    plan = plan_study(ROOT / "scenes" / "trades" / f"{name}.toml")
    assert len(plan.points) == {"pitch_focal": 20, "noise_threshold": 48}[name]


@pytest.mark.parametrize(("text", "needle"), [
    ('[vary]\n"ccd.pitch_mm" = [1.0]', "vary.ccd.pitch_mm: unknown key"),
    ('[vary]\n"optics.f" = [1.0]', "vary.optics.f: unknown key"),
    ('[vary]\n"estimator.colour" = ["red"]', "vary.estimator.colour: unknown key"),
    ('[vary]\n"ccd" = [1]', "vary.ccd: a section"),
    ('[vary]\n"render.spp" = [4]', "vary.render.spp: cannot be varied"),
    ('[vary]\n"detector.prnu_fraction" = [0.1, 0.9]', "detector.prnu_fraction"),
    ('[vary]\n"estimator.threshold_fraction" = [0.1, 1.5]', "threshold_fraction: 1.5"),
    ('[vary]\n"ccd.pitch_um" = []', "vary.ccd.pitch_um: empty list"),
    ("[vary]\n", "empty grid"),
    ('combine = "zip"\n[vary]\n"ccd.pitch_um" = [1.0, 2.0]\n"ccd.n_pixels" = [100]',
     "equal length"),
    ('combine = "cross"\n[vary]\n"ccd.pitch_um" = [1.0]', "combine"),
    ('colour = 1\n[vary]\n"ccd.pitch_um" = [1.0]', "colour: unknown key"),
    ('[settings]\nsweep_count = 3\n[vary]\n"ccd.pitch_um" = [1.0]', "sweep_count"),
])
def test_bad_studies_are_refused_with_one_line(tmp_path, text, needle):
    with pytest.raises(StudyError) as err:
        plan_study(_study(tmp_path, text))
    message = str(err.value)
    assert needle in message and "\n" not in message


def test_out_of_range_names_the_key_and_the_value(tmp_path):
    with pytest.raises(StudyError, match=r"point 2 of 2.*prnu_fraction.*0\.9"):
        plan_study(_study(tmp_path, '[vary]\n"detector.prnu_fraction" = [0.1, 0.9]'))


def test_point_hash_follows_everything_that_changes_the_figures(tmp_path):
    plan = plan_study(_study(tmp_path, '[vary]\n"estimator.threshold_fraction" = [0.1, 0.2]'))
    a, b = plan.points
    s = Settings()
    assert point_hash(a, "analytic", s) == point_hash(a, "analytic", Settings())
    assert point_hash(a, "analytic", s) == point_hash(plan.base_design, "analytic", s)
    hashes = {point_hash(a, "analytic", s), point_hash(b, "analytic", s),
              point_hash(a, "render", s), point_hash(a, "analytic", Settings(seed=1))}
    assert len(hashes) == 4


def test_analytic_point_figures_are_finite_and_repeatable():
    scene = load_scene("feng1987_mono")
    figs = evaluate_point(scene, EstimatorSpec(), TINY, analytic_strips)
    assert tuple(figs) == FIGURES
    assert figs == evaluate_point(scene, EstimatorSpec(), TINY, analytic_strips)
    assert figs["pixel_angle_arcsec"] == pytest.approx(57.75, abs=0.01)
    assert figs["fov_deg"] == pytest.approx(2.406, abs=1e-3)
    assert 30 <= figs["pixels_covered"] <= 35
    assert figs["crlb_sigma_arcsec"] <= figs["centroid_sigma_arcsec"]
    assert figs["centroid_sigma_arcsec"] == pytest.approx(figs["a6_sigma_arcsec"], rel=0.25)
    assert 0 < figs["peak_fill"] < 1
    assert all(math.isfinite(v) for v in figs.values())


def test_a_longer_focal_length_narrows_the_field_and_the_pixel_angle():
    scene = load_scene("feng1987_mono")
    long = replace(scene, {"lens.focal_length_mm": 150.0})
    a = evaluate_point(scene, EstimatorSpec(), TINY, analytic_strips)
    b = evaluate_point(long, EstimatorSpec(), TINY, analytic_strips)
    assert b["fov_deg"] < a["fov_deg"] and b["pixel_angle_arcsec"] < a["pixel_angle_arcsec"]
    assert b["pixels_covered"] > a["pixels_covered"]


def test_a_saturating_design_gives_nan_calibrated_figures_not_a_failure():
    scene = replace(load_scene("feng1987_mono"), {"detector.attenuation_od": 4.0})
    figs = evaluate_point(scene, EstimatorSpec(), TINY, analytic_strips)
    assert figs["peak_fill"] > 1 and math.isnan(figs["calibrated_max_error_arcsec"])


def test_pareto_front_keeps_the_undominated_points():
    fov = np.array([1.0, 2.0, 2.0, 3.0, 1.5, np.nan])
    err = np.array([1.0, 2.0, 3.0, 5.0, 4.0, 0.1])
    assert pareto_front(fov, err).tolist() == [0, 1, 3]


def test_lab_keys_calibrate_on_the_lab_and_test_on_the_flight(tmp_path):
    from validation.trade import analytic_strips, evaluate_point
    from validation.trade_schema import Settings, plan_study

    study = tmp_path / "lab.toml"
    study.write_text('base = "feng1987_mono"\n[fixed]\n"lab.source.kind" = "collimator"\n'
                     '[vary]\n"lab.source.profile" = ["solar", "uniform"]\n'
                     '"lab.source.medium" = ["vacuum"]\n')
    plan = plan_study(study)
    assert [p.lab_scene.source.profile for p in plan.points] == ["solar", "uniform"]
    assert all(p.scene.source.kind == "sun" for p in plan.points)
    st = Settings(sweep_count=121, realizations=20)
    own = evaluate_point(plan.points[0].scene, plan.points[0].spec, st, analytic_strips)
    solar = evaluate_point(plan.points[0].scene, plan.points[0].spec, st, analytic_strips,
                           plan.points[0].lab_scene)
    uniform = evaluate_point(plan.points[1].scene, plan.points[1].spec, st, analytic_strips,
                             plan.points[1].lab_scene)
    # a collimator with the Sun's size and profile is the Sun: the transfer loses nothing
    assert solar["calibrated_max_error_arcsec"] == pytest.approx(
        own["calibrated_max_error_arcsec"], rel=1e-6)
    assert uniform["calibrated_max_error_arcsec"] > own["calibrated_max_error_arcsec"]


def test_a_lab_key_outside_the_source_and_temperature_is_refused(tmp_path):
    from validation.trade_schema import StudyError, plan_study

    study = tmp_path / "lab.toml"
    study.write_text('base = "feng1987_mono"\n[vary]\n"lab.ccd.pitch_um" = [13.5]\n')
    with pytest.raises(StudyError, match=r"vary\.lab\.ccd\.pitch_um: a lab key sets"):
        plan_study(study)


def test_the_pareto_front_does_not_run_through_a_lucky_maximum():
    """Two designs of one field whose max errors differ by less than their noise: both
    stay on the front; one beyond the noise is beaten (issue 22: a front through a single
    noisy maximum per point)."""
    from validation.trade import pareto_front

    fov, err = np.array([2.4, 2.4, 2.4]), np.array([2.0, 2.2, 3.5])
    assert list(pareto_front(fov, err)) == [0]  # without the noise: the lucky one alone
    assert sorted(pareto_front(fov, err, np.array([0.3, 0.3, 0.3]))) == [0, 1]
    assert list(pareto_front(fov, err, np.array([np.nan] * 3))) == [0]


def test_the_max_error_spread_is_half_the_range_of_the_realizations_maxima():
    from validation.experiment import Experiment

    cal = np.array([[1.0, -3.0], [2.0, 0.5], [np.nan, 0.1]])
    exp = Experiment(np.zeros(3), cal, cal, np.zeros(cal.shape, bool), 5.0, 3)
    assert exp.max_error() == 3.0 and exp.max_error_spread() == 0.5  # (3 - 2) / 2
    one = Experiment(np.zeros(3), cal[:, :1], cal[:, :1], np.zeros((3, 1), bool), 5.0, 3)
    assert np.isnan(one.max_error_spread())


@pytest.mark.parametrize("name", ["truncation_aware", "template"])
def test_the_estimators_that_fit_a_template_are_offered_and_take_the_points_own(name):
    """A trade point makes their template from its own noise-free calibration strips, as
    reproduce does; on the paper's design they calibrate the truncated ends the centroid
    cannot (a design search that cannot choose them misses designs that meet 2")."""
    scene = load_scene("feng1987_mono")
    base = evaluate_point(scene, EstimatorSpec(), TINY, analytic_strips)
    figs = evaluate_point(scene, EstimatorSpec(name=name), TINY, analytic_strips)
    assert all(math.isfinite(figs[k]) for k in ("calibrated_max_error_arcsec",
                                               "s_curve_pp_arcsec", "calibrated_3sigma_arcsec"))
    assert figs["calibrated_max_error_arcsec"] < base["calibrated_max_error_arcsec"]
