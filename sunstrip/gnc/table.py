"""One axis of an error model, evaluated anywhere: its bias, sigma and node flags.

The tables of an axis (:class:`sunstrip.gnc.model.Axis`) are indexed (sensor,
temperature, distance, angle_y node, angle_x node). Along the axis's own angle the bias
is its :class:`~sunstrip.gnc.bias.BiasVariant` (harmonic part plus the rest through
per-interval polynomials); across the other angle, the temperature and the distance it
is linear. Pure numpy; angles in radians.
"""

from __future__ import annotations

import itertools

import numpy as np

from scenes.units import ARCSEC
from sunstrip.gnc.bias import (
    BiasVariant,
    cubic_coefficients,
    evaluate_piecewise,
    harmonic_design,
    harmonic_part,
)
from sunstrip.gnc.build import classes_of
from sunstrip.gnc.model import Axis, Grid

#: A point this close to a node (as a fraction of the step) is at the node: its validity
#: is that node's (angles come back from radians with rounding).
NODE_TOLERANCE = 1e-6


def bracket(nodes: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower index and weight of the upper node (clamped at the ends)."""
    if len(nodes) == 1:
        return np.zeros(np.shape(x), np.int64), np.zeros(np.shape(x))
    i = np.clip(np.searchsorted(nodes, x) - 1, 0, len(nodes) - 2)
    t = np.clip((x - nodes[i]) / (nodes[i + 1] - nodes[i]), 0.0, 1.0)
    return i, t


def nearest(nodes: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Index of the nearest node."""
    if len(nodes) == 1:
        return np.zeros(np.shape(x), np.int64)
    i = np.clip(np.searchsorted(nodes, x), 1, len(nodes) - 1)
    return np.where(np.abs(x - nodes[i - 1]) <= np.abs(nodes[i] - x), i - 1, i)


class AxisTable:
    """The evaluable tables of one measured axis.

    Parameters
    ----------
    name : "x" or "y" (the axis's own angle is angle_x or angle_y)
    axis : the model's record of it
    grid : the model's grid
    """

    def __init__(self, name: str, axis: Axis, grid: Grid):
        self.name = name
        self.own_deg = np.asarray(grid.angle_x_deg if name == "x" else grid.angle_y_deg)
        self.temperature_c = np.asarray(grid.temperature_c, np.float64)
        self.distance_au = np.asarray(grid.distance_au, np.float64)
        self.other_deg = np.asarray(grid.angle_y_deg if name == "x" else grid.angle_x_deg)
        bias = np.asarray(axis.bias_arcsec, dtype=np.float64)   # None -> NaN
        flags = np.asarray(axis.flags, np.uint8)
        if name == "y":                                          # lines along the own angle
            bias, flags = np.swapaxes(bias, -1, -2), np.swapaxes(flags, -1, -2)
        self.bias_arcsec, self.flags = bias, flags
        classes = classes_of(np.isfinite(bias), flags)
        b = axis.bias_model
        self.variant = BiasVariant(b.interpolation, b.harmonics, b.knot_spacing_deg)
        self.pixels_per_tan = b.pixels_per_tan
        self.knots = np.asarray(b.knots_deg)
        self.coef = None if b.coefficients is None else np.asarray(b.coefficients)
        # the whole-image intervals carry the harmonic part; the rest is the table less it
        self.whole = (classes[..., :-1] == 1) & (classes[..., 1:] == 1)
        rest = bias.copy()
        if self.coef is not None:
            for index in np.ndindex(*bias.shape[:-1]):
                h = harmonic_part(self.own_deg, self.pixels_per_tan, self.knots,
                                  self.coef[index])
                rest[index] -= np.where(classes[index] == 1, h, 0.0)
        self.poly = np.full((*bias.shape[:-1], bias.shape[-1] - 1, 4), np.nan)
        for index in np.ndindex(*bias.shape[:-1]):
            self.poly[index] = cubic_coefficients(self.own_deg, rest[index], classes[index],
                                                  b.interpolation)
        self.sigma_edges = np.deg2rad(np.asarray(axis.sigma.edges_deg))
        self.sigma_rad = np.asarray(axis.sigma.sigma_arcsec, dtype=np.float64) * ARCSEC
        self.quantisation_rad = axis.quantisation_arcsec * ARCSEC

    def _along(self, index: tuple, own_deg: np.ndarray) -> np.ndarray:
        """The bias (arcsec) along the lines ``index`` (each (N,)) at ``own_deg``."""
        a = np.clip(own_deg, self.own_deg[0], self.own_deg[-1])
        i, _ = bracket(self.own_deg, a)
        value = evaluate_piecewise(self.poly[(*index, i)], self.own_deg, i, a)
        if self.coef is not None:
            design = harmonic_design(a, self.pixels_per_tan, self.variant.harmonics,
                                     self.knots)
            h = np.sum(design * self.coef[index].reshape(len(a), -1), axis=1)
            value = value + np.where(self.whole[(*index, i)], h, 0.0)
        return value

    def bias_arcsec_at(self, sensor: np.ndarray, temperature_c: np.ndarray,
                       distance_au: np.ndarray, own_rad: np.ndarray,
                       other_rad: np.ndarray) -> np.ndarray:
        """The bias (arcsec): the variant along the own angle, linear in the other angle,
        the temperature and the distance; the nearest node's value where a corner with
        weight is not valid (a class change, an invalid node)."""
        own, other = np.rad2deg(own_rad), np.rad2deg(other_rad)
        brackets = [bracket(self.temperature_c, temperature_c),
                    bracket(self.distance_au, distance_au), bracket(self.other_deg, other)]
        sizes = (len(self.temperature_c), len(self.distance_au), len(self.other_deg))
        total = np.zeros(own.shape)
        weight = np.zeros(own.shape)
        for corner in itertools.product((0, 1), repeat=3):
            w = np.ones(own.shape)
            index = [sensor]
            for (i, t), c, n in zip(brackets, corner, sizes, strict=True):
                w = w * (t if c else 1 - t)
                index.append(np.minimum(i + c, n - 1))
            v = self._along(tuple(index), own)
            bad = (w > 0) & ~np.isfinite(v)
            total += np.where(bad | (w == 0), 0.0, w * np.nan_to_num(v))
            weight += np.where(bad, np.inf, w)
        near = self.nearest_index(sensor, temperature_c, distance_au, own_rad, other_rad)
        ok = np.isfinite(weight)
        return np.where(ok, total / np.where(ok, weight, 1.0), self.bias_arcsec[near])

    def nearest_index(self, sensor, temperature_c, distance_au, own_rad, other_rad) -> tuple:
        """The nearest node of each point, as an index into the (line-major) tables."""
        return (sensor, nearest(self.temperature_c, temperature_c),
                nearest(self.distance_au, distance_au),
                nearest(self.other_deg, np.rad2deg(other_rad)),
                nearest(self.own_deg, np.rad2deg(own_rad)))

    def supported(self, sensor, temperature_c, distance_au, own_rad, other_rad) -> np.ndarray:
        """The own angle lies between two valid nodes of the nearest line: the bias is
        interpolated there, never extrapolated from one node (the field's ends, where the
        image leaves the array and the error grows by tens of arcsec within a node
        step, are not claimed)."""
        own = np.rad2deg(own_rad)
        i, w = bracket(self.own_deg, own)
        _, t, d, line, _ = self.nearest_index(sensor, temperature_c, distance_au, own_rad,
                                              other_rad)
        lower = np.isfinite(self.bias_arcsec[sensor, t, d, line, i])
        upper = np.isfinite(self.bias_arcsec[sensor, t, d, line, np.minimum(
            i + 1, len(self.own_deg) - 1)])
        at_node = NODE_TOLERANCE
        ok = np.where(w < at_node, lower, np.where(w > 1 - at_node, upper, lower & upper))
        span = self.own_deg[-1] - self.own_deg[0]
        return ok & (own >= self.own_deg[0] - at_node * span) \
            & (own <= self.own_deg[-1] + at_node * span)

    def sigma_rad_at(self, temperature_c: np.ndarray, distance_au: np.ndarray,
                     own_rad: np.ndarray) -> np.ndarray:
        """The sigma of the own angle's bin, bilinear in temperature and distance."""
        b = np.clip(np.searchsorted(self.sigma_edges, own_rad, side="right") - 1, 0,
                    self.sigma_rad.shape[-1] - 1)
        (it, tt), (idd, td) = (bracket(self.temperature_c, temperature_c),
                               bracket(self.distance_au, distance_au))
        nt, nd = len(self.temperature_c) - 1, len(self.distance_au) - 1
        out = np.zeros(own_rad.shape)
        for ct, cd in itertools.product((0, 1), repeat=2):
            w = (tt if ct else 1 - tt) * (td if cd else 1 - td)
            v = self.sigma_rad[np.minimum(it + ct, nt), np.minimum(idd + cd, nd), b]
            out += np.where(w > 0, w * v, 0.0)
        return out
