"""The bias between nodes (sunstrip.gnc.bias): pixel-phase harmonics and the rest."""

import numpy as np
import pytest

from sunstrip.gnc.bias import (
    BiasVariant,
    cubic_coefficients,
    evaluate_piecewise,
    fit_harmonics,
    harmonic_part,
    knots_deg,
)

P = 3571.48                      # f / pitch of the preset: a pixel is 57.75"


def s_curve(a_deg):
    """A pixel-periodic residual, slowly modulated along the field, plus a slow part."""
    phi = P * np.tan(np.deg2rad(a_deg))
    return ((1 + 0.3 * a_deg) * np.sin(2 * np.pi * phi + 0.4)
            + 0.4 * np.cos(4 * np.pi * phi - 1.0) + 0.2 * a_deg)


def carried(nodes, variant, query):
    """The variant fitted on the nodes, evaluated at ``query``."""
    b = s_curve(nodes)
    classes = np.ones(len(nodes), np.int64)
    h_nodes, h_query = np.zeros_like(nodes), np.zeros_like(query)
    if variant.harmonics:
        knots = knots_deg(nodes[0], nodes[-1], variant.knot_spacing_deg)
        coef = fit_harmonics(nodes, b, classes, P, variant, knots)
        if coef is None:
            return None
        h_nodes, h_query = (harmonic_part(x, P, knots, coef) for x in (nodes, query))
    poly = cubic_coefficients(nodes, b - h_nodes, classes, variant.interpolation)
    i = np.clip(np.searchsorted(nodes, query) - 1, 0, len(nodes) - 2)
    return h_query + evaluate_piecewise(poly[i], nodes, i, query)


def test_harmonics_carry_the_s_curve_between_nodes_a_table_aliases():
    nodes = np.arange(-0.9, 0.9 + 1e-9, 24 / 3600)          # 0.42 pixel apart
    mid = (nodes[1:] + nodes[:-1]) / 2
    truth = s_curve(mid)
    table = carried(nodes, BiasVariant("linear"), mid)
    harm = carried(nodes, BiasVariant("cubic", 2, None), mid)
    assert np.sqrt(np.mean((table - truth) ** 2)) > 0.3       # the table is wrong there
    assert np.max(np.abs(harm - truth)) < 0.02                # the harmonics are not
    # at the nodes every variant is the table (the rest takes up what the harmonics leave)
    np.testing.assert_allclose(carried(nodes, BiasVariant("cubic", 2, None), nodes[1:-1]),
                               s_curve(nodes[1:-1]), atol=1e-9)


def test_nodes_one_pixel_apart_do_not_resolve_a_harmonic():
    """Every node at the same pixel phase: the design is singular, the variant refused."""
    step = np.rad2deg(np.arctan(1 / P))
    nodes = np.arctan(np.arange(-40, 41) / P) * 180 / np.pi
    assert np.allclose(np.diff(nodes), step, rtol=1e-3)
    assert carried(nodes, BiasVariant("cubic", 1, None), nodes) is None


def test_a_spline_never_crosses_a_class_change():
    nodes = np.linspace(-1, 1, 21)
    values = np.where(nodes > 0.35, 5.0, 0.0)
    classes = np.where(nodes > 0.35, 2, 1)
    poly = cubic_coefficients(nodes, values, classes, "cubic")
    i = np.flatnonzero((nodes[:-1] <= 0.35) & (nodes[1:] > 0.35))
    assert np.isnan(poly[i]).all() and np.isfinite(np.delete(poly, i, axis=0)).all()
    inside = np.linspace(-0.95, 0.25, 30)
    j = np.clip(np.searchsorted(nodes, inside) - 1, 0, len(nodes) - 2)
    assert np.allclose(evaluate_piecewise(poly[j], nodes, j, inside), 0.0)


@pytest.mark.parametrize("spacing", [None, 0.3])
def test_knots_cover_the_field(spacing):
    k = knots_deg(-1.2, 1.2, spacing)
    assert k[0] == -1.2 and k[-1] == 1.2 and len(k) == (2 if spacing is None else 9)
