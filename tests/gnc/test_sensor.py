"""SunSensorModel on synthetic models: reproducible draws, consistent with its tables."""

import numpy as np
import pytest
from scipy import stats

from centroid.angles import two_axis_direction
from centroid.estimators import NO_SUN
from scenes.units import ARCSEC
from sunstrip.datasets import DatasetError
from sunstrip.gnc import (
    NOT_MEASURED,
    OUTSIDE_TABLE,
    PARTIAL_SUN,
    OutputStage,
    SunSensorModel,
    dcm_from_euler,
    parse_model,
)


def vectors(ax_deg, ay_deg):
    return two_axis_direction(np.deg2rad(ax_deg), np.deg2rad(ay_deg))


def test_same_seed_same_draws_and_another_seed_others(synthetic):
    sm = SunSensorModel(synthetic())
    v = vectors(np.linspace(-0.9, 0.9, 500), np.zeros(500))
    a = sm.measure(v, np.random.default_rng(np.random.SeedSequence(11)))
    b = sm.measure(v, np.random.default_rng(np.random.SeedSequence(11)))
    c = sm.measure(v, np.random.default_rng(np.random.SeedSequence(12)))
    assert np.array_equal(a.angle_rad, b.angle_rad, equal_nan=True)
    assert np.array_equal(a.flags, b.flags) and np.array_equal(a.valid, b.valid)
    assert not np.allclose(a.angle_rad[:, 0], c.angle_rad[:, 0])
    # one call of N vectors draws what N calls of one vector draw, in order
    rng = np.random.default_rng(np.random.SeedSequence(11))
    one = np.concatenate([sm.measure(v[i:i + 1], rng).angle_rad for i in range(len(v))])
    assert np.array_equal(one, a.angle_rad, equal_nan=True)


@pytest.mark.parametrize("two_axis", [False, True])
def test_measure_is_consistent_with_the_tables(synthetic, two_axis):
    """The standardised errors are N(0, 1); at the nodes the mean error is the table's."""
    model = synthetic(two_axis)
    sm = SunSensorModel(model)
    rng = np.random.default_rng(3)
    n = 40_000
    # inside the supported field: both axes between valid nodes (the y nodes are 0.2 deg
    # apart, the last valid at 0.8 deg)
    ax, ay = rng.uniform(-0.9, 0.9, n), rng.uniform(-0.8, 0.8, n) if two_axis else np.zeros(n)
    v = vectors(ax, ay)
    m = sm.measure(v, np.random.default_rng(4))
    e = sm.expected(v)
    for col in range(2 if two_axis else 1):
        ok = m.valid[:, col]
        assert ok.mean() > 0.95
        z = (m.angle_rad[ok, col] - e.true_angle_rad[ok, col] - e.bias_rad[ok, col]) \
            / e.sigma_rad[ok, col]
        assert abs(z.mean()) < 4 / np.sqrt(ok.sum())
        assert abs(z.std() - 1) < 0.02
        assert stats.kstest(z, "norm").pvalue > 1e-3
    # at nodes, the mean of many draws is the table's bias (within 4 standard errors)
    nodes = np.array([10, 30, 50, 70, 90])
    axis = model.axes["x"]
    row = 5 if two_axis else 0
    bias = np.asarray(axis.bias_arcsec, dtype=float)[0, 0, 0, row, nodes]
    grid = np.asarray(model.grid.angle_x_deg)[nodes]
    draws = np.stack([sm.measure(vectors(grid, np.zeros(len(grid))), rng).angle_rad[:, 0]
                      for _ in range(2000)])
    mean = (draws.mean(axis=0) - np.deg2rad(grid)) / ARCSEC
    sigma = e.sigma_rad[0, 0] / ARCSEC
    assert np.all(np.abs(mean - bias) < 4 * 0.5 / np.sqrt(2000)), (mean, bias, sigma)


def test_between_nodes_the_bias_is_interpolated(synthetic):
    model = synthetic(two_axis=True)
    sm = SunSensorModel(model)
    gx, gy = np.asarray(model.grid.angle_x_deg), np.asarray(model.grid.angle_y_deg)
    table = np.asarray(model.axes["x"].bias_arcsec, dtype=float)[0, 0, 0]
    i, j = 40, 6
    mid = sm.expected(vectors([(gx[i] + gx[i + 1]) / 2], [(gy[j] + gy[j + 1]) / 2]))
    want = table[j:j + 2, i:i + 2].mean()
    # the Sun's projected angles are the grid's only to first order off the axes: 1e-4"
    assert mid.bias_rad[0, 0] / ARCSEC == pytest.approx(want, abs=1e-3)


def test_flags_outside_the_field_and_behind(synthetic):
    sm = SunSensorModel(synthetic())
    v = np.vstack([vectors([0.0, 0.85, 0.97, 1.5, 0.0], [0.0, 0.0, 0.0, 0.0, 1.0]),
                   [[0.0, 0.0, -1.0]]])
    m = sm.measure(v, np.random.default_rng(0))
    assert m.valid[:, 0].tolist() == [True, True, False, False, False, False]
    assert m.flags[:, 0].tolist() == [0, 2, 1, OUTSIDE_TABLE, OUTSIDE_TABLE, 1]
    assert (m.flags[:, 1] == NOT_MEASURED).all() and np.isnan(m.angle_rad[:, 1]).all()


def test_the_mounting_rotates_the_body_vectors(synthetic):
    model = synthetic(two_axis=True)
    c = dcm_from_euler([10.0, -20.0, 30.0], 123)
    mounted, plain = SunSensorModel(model, mounting=c), SunSensorModel(model)
    v_s = vectors(np.linspace(-0.5, 0.5, 50), np.linspace(0.4, -0.4, 50))
    v_b = v_s @ c                       # s_B = C^T s_S
    a = mounted.measure(v_b, np.random.default_rng(1))
    b = plain.measure(v_s, np.random.default_rng(1))
    np.testing.assert_allclose(a.angle_rad, b.angle_rad, atol=1e-12)
    with pytest.raises(ValueError, match="rotation"):
        SunSensorModel(model, mounting=np.diag([1.0, 1.0, -1.0]))


def test_euler_angles_follow_42s_a2c():
    """42's A2C: the simple rotation about 1, and the 123 sequence's closed form."""
    t = np.deg2rad([25.0, -40.0, 70.0])
    s, c = np.sin(t), np.cos(t)
    r1 = dcm_from_euler([25.0, 0, 0], 1)
    np.testing.assert_allclose(r1, [[1, 0, 0], [0, c[0], s[0]], [0, -s[0], c[0]]], atol=1e-15)
    m = dcm_from_euler(np.rad2deg(t), 123)
    np.testing.assert_allclose([m[0, 0], m[1, 0], m[2, 0], m[2, 1], m[2, 2], m[0, 1]],
                               [c[1] * c[2], -c[1] * s[2], s[1], -s[0] * c[1], c[0] * c[1],
                                s[0] * s[1] * c[2] + s[2] * c[0]], atol=1e-15)
    with pytest.raises(ValueError, match="euler_seq"):
        dcm_from_euler([0, 0, 0], 114)


def test_quantisation_rounds_the_output(synthetic):
    sm = SunSensorModel(synthetic(quantisation_arcsec=1.0))
    m = sm.measure(vectors(np.linspace(-0.5, 0.5, 100), np.zeros(100)),
                   np.random.default_rng(2))
    counts = m.angle_rad[:, 0] / ARCSEC
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)


def test_the_output_stage_is_late_and_filters():
    stage = OutputStage(latency_frames=1, alpha=0.5)
    ok, no = np.array([True, False]), np.array([False, False])
    outs = [stage.push(np.array([x, np.nan]), v, np.zeros(2, np.uint8))
            for x, v in ((1.0, ok), (3.0, ok), (5.0, ok), (7.0, no), (9.0, ok), (11.0, ok))]
    got = [o[0][0] if o[1][0] else None for o in outs]
    # one frame late; y = y + 0.5 (x - y), restarted after the invalid frame
    assert got == [None, 1.0, 2.0, 3.5, None, 9.0]


def test_a_malformed_model_is_one_line(synthetic):
    data = synthetic().to_dict()
    data["axes"]["x"]["bias_arcsec"] = [[[[[0.0]]]]]
    with pytest.raises(DatasetError, match=r"axes\.x\.bias_arcsec: shape"):
        parse_model(data, "m.json")
    with pytest.raises(DatasetError, match="format"):
        parse_model({"format": "x"}, "m.json")
    data = synthetic().to_dict()
    del data["timing"]["latency_s"]
    with pytest.raises(DatasetError, match=r"timing\.latency_s: required key is missing"):
        parse_model(data, "m.json")


def test_a_shadow_gives_no_sun_and_a_penumbra_its_own_flag(synthetic):
    """Basilisk's eclipse shadow factor: 1 lit, 0 umbra (no Sun), between: a partly
    occulted disc, which the model was never made from (invalid, PARTIAL_SUN)."""
    sm = SunSensorModel(synthetic(True))
    v = two_axis_direction(np.deg2rad([0.1, 0.1, 0.1]), np.zeros(3))
    shadow = np.array([1.0, 0.0, 0.4])
    m = sm.measure(v, np.random.default_rng(1), shadow_factor=shadow)
    assert m.valid[0].all() and not m.valid[1:].any()
    assert (m.flags[1] == NO_SUN).all() and (m.flags[2] == PARTIAL_SUN).all()
    lit = sm.measure(v, np.random.default_rng(1))
    np.testing.assert_array_equal(m.angle_rad[0], lit.angle_rad[0])   # same stream
    with pytest.raises(ValueError, match="shadow_factor"):
        sm.expected(v, shadow_factor=1.5)


@pytest.mark.parametrize(("call", "needle"), [
    (lambda sm, v, g: sm.measure(v * 2, g), "row 0 has norm 2"),
    (lambda sm, v, g: sm.measure(np.full((1, 3), np.nan), g), "norm nan"),
    (lambda sm, v, g: sm.measure("abc", g), "sun_unit_vectors_body"),
    (lambda sm, v, g: sm.measure(v, g, distance_au=np.nan), "distance_au"),
    (lambda sm, v, g: sm.measure(v, g, distance_au=-1.0), "distance_au"),
    (lambda sm, v, g: sm.measure(v, g, distance_au=1e300), "distance_au"),
    (lambda sm, v, g: sm.measure(v, g, temperature_c="hot"), "temperature_c"),
    (lambda sm, v, g: sm.measure(v, g, sensor=0.5), "sensor"),
    (lambda sm, v, g: sm.measure(v, 42), "rng"),
])
def test_bad_input_to_measure_is_one_line_naming_it(synthetic, call, needle):
    sm = SunSensorModel(synthetic())
    v = vectors([0.1], [0.0])
    with pytest.raises((ValueError, TypeError), match=needle):
        call(sm, v, np.random.default_rng(0))


def test_a_reflection_mounting_is_not_a_model(synthetic):
    data = synthetic().to_dict()
    data["mounting"]["dcm_sensor_from_body"] = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]]
    with pytest.raises(DatasetError, match="proper rotation"):
        parse_model(data, "m.json")
