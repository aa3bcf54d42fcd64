"""An axis of the error model from a dataset's calibrated errors: pure numpy.

The input is what :func:`sunstrip.reduce_job.reduce_strips` gives for one channel, put
on the model's grid: calibrated errors ``err`` (arcsec, NaN where the strip gave no
angle) and strip flags, both shaped (sensor, temperature, distance, angle_y node,
angle_x node, realization). The bias between nodes is :mod:`sunstrip.gnc.bias`'s.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from centroid.estimators import TRUNCATED
from sunstrip.gnc.bias import TABLE, BiasVariant, Unresolved, fit_harmonics, knots_deg


@dataclass(frozen=True)
class NodeTable:
    """Per node: the mean error of the valid realizations, the flags most carry.

    Attributes
    ----------
    bias_arcsec : (S, T, D, ny, nx) NaN where the node is not valid
    flags : (S, T, D, ny, nx) uint8, each bit set where more than half the realizations
        have it
    valid : (S, T, D, ny, nx) more than half the realizations gave an angle
    """

    bias_arcsec: np.ndarray
    flags: np.ndarray
    valid: np.ndarray


def node_table(err_arcsec: np.ndarray, flags: np.ndarray) -> NodeTable:
    """The bias table and the node flags of one axis (majority over realizations).

    Notes
    -----
    With K realizations of which k_v gave an angle, a node is valid when 2 k_v > K, and
    its bias is the mean of those k_v errors; a flag bit is set when more than K / 2 of
    the realizations carry it.
    """
    err = np.asarray(err_arcsec, np.float64)
    k = err.shape[-1]
    ok = np.isfinite(err)
    valid = 2 * ok.sum(axis=-1) > k
    with np.errstate(invalid="ignore"):
        mean = np.where(ok, err, 0.0).sum(axis=-1) / np.maximum(ok.sum(axis=-1), 1)
    bits = np.zeros(err.shape[:-1], np.uint8)
    for b in range(8):
        bit = np.uint8(1 << b)
        bits |= np.where(2 * ((flags & bit) != 0).sum(axis=-1) > k, bit, 0).astype(np.uint8)
    return NodeTable(np.where(valid, mean, np.nan), bits, valid)


def scatter_sums(err_arcsec: np.ndarray, valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per node: the sum of squared deviations from the node's mean and its dof.

    Only valid nodes count (the dof of a node is its valid realizations less one).
    """
    err = np.asarray(err_arcsec, np.float64)
    ok = np.isfinite(err) & valid[..., None]
    n = ok.sum(axis=-1)
    mean = np.where(ok, err, 0.0).sum(axis=-1) / np.maximum(n, 1)
    ss = np.where(ok, (np.where(ok, err, 0.0) - mean[..., None]) ** 2, 0.0).sum(axis=-1)
    return ss, np.maximum(n - 1, 0)


def pooled_sigma(ss: np.ndarray, dof: np.ndarray) -> float:
    """sqrt(sum ss / sum dof), NaN without dof."""
    d = float(np.sum(dof))
    return float(np.sqrt(np.sum(ss) / d)) if d > 0 else float("nan")


#: The most sigma bins an axis may have (a bin holds nodes; more bins than this is no
#: model, and their tables would fill the memory: ``--sigma-bin-deg 1e-9``).
MAX_SIGMA_BINS = 100_000


def sigma_edges(angle_deg: np.ndarray, classes: np.ndarray, width_deg: float) -> np.ndarray:
    """Bin edges over a row of nodes: a break wherever the node's class changes, then
    bins of about ``width_deg`` inside each run.

    Parameters
    ----------
    angle_deg : (n,) increasing node angles of the axis
    classes : (n,) a class per node (invalid, whole, truncated): bins do not mix them
    width_deg : the bins' target width
    """
    a = np.asarray(angle_deg, np.float64)
    if len(a) < 2:
        raise ValueError(f"{len(a)} node angle(s) of the axis: the sigma bins need at "
                         "least 2 (a sweep of more stage angles)")
    step = np.diff(a)
    lo, hi = a[0] - step[0] / 2, a[-1] + step[-1] / 2
    change = np.flatnonzero(np.diff(classes) != 0)
    breaks = [lo, *((a[change] + a[change + 1]) / 2), hi]
    parts = [max(1, round((right - left) / width_deg))
             for left, right in itertools.pairwise(breaks)]
    if sum(parts) > MAX_SIGMA_BINS:  # counted before anything is allocated
        raise ValueError(f"--sigma-bin-deg: {width_deg:g} deg makes {sum(parts):.3g} sigma "
                         f"bins over {hi - lo:.4g} deg (at most {MAX_SIGMA_BINS}); give "
                         f"at least {(hi - lo) / MAX_SIGMA_BINS:.3g} deg")
    edges = [lo]
    for (left, right), n in zip(itertools.pairwise(breaks), parts, strict=True):
        edges += list(np.linspace(left, right, n + 1)[1:])
    return np.asarray(edges)


def binned_sigma(ss: np.ndarray, dof: np.ndarray, node_angle_deg: np.ndarray,
                 edges_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pooled sigma per temperature, distance and bin of the axis's angle, over the
    sensors: (T, D, m) sigma and dof from (S, T, D, ny, nx) sums.

    ``node_angle_deg`` (ny, nx) is the axis's own angle at each node.
    """
    m = len(edges_deg) - 1
    idx = np.clip(np.searchsorted(edges_deg, node_angle_deg, side="right") - 1, 0, m - 1)
    n_t, n_d = ss.shape[1:3]
    sigma = np.full((n_t, n_d, m), np.nan)
    total = np.zeros((n_t, n_d, m), np.int64)
    for b, t, d in itertools.product(range(m), range(n_t), range(n_d)):
        sel = idx == b
        total[t, d, b] = int(dof[:, t, d][:, sel].sum())
        sigma[t, d, b] = pooled_sigma(ss[:, t, d][:, sel], dof[:, t, d][:, sel])
    return sigma, total


def classes_of(valid: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """0 invalid, 1 whole image, 2 truncated, per node."""
    return np.where(valid, np.where((flags & TRUNCATED) != 0, 2, 1), 0)


def node_classes(table: NodeTable, index: tuple) -> np.ndarray:
    """0 invalid, 1 whole image, 2 truncated, per node of ``table``'s row ``index``."""
    return classes_of(table.valid[index], table.flags[index])


def harmonic_coefficients(table: NodeTable, own_deg: np.ndarray, axis: str,
                          variant: BiasVariant, pixels_per_tan: float,
                          knots: np.ndarray) -> np.ndarray | None:
    """(S, T, D, lines, knots, 1 + 2 H) coefficients of every line along the axis's own
    angle, or None where some line with whole images does not resolve the variant."""
    bias = table.bias_arcsec if axis == "x" else np.swapaxes(table.bias_arcsec, -1, -2)
    valid = table.valid if axis == "x" else np.swapaxes(table.valid, -1, -2)
    flags = table.flags if axis == "x" else np.swapaxes(table.flags, -1, -2)
    out = np.zeros((*bias.shape[:-1], len(knots), 1 + 2 * variant.harmonics))
    for index in np.ndindex(*bias.shape[:-1]):
        classes = classes_of(valid[index], flags[index])
        if not (classes == 1).any():
            continue
        coef = fit_harmonics(own_deg, bias[index], classes, pixels_per_tan, variant, knots)
        if coef is None:
            return None
        out[index] = coef
    return out


def intervals(angle_deg: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    """[first, last] node angles of each run of True in ``mask``."""
    out, start = [], None
    for i, m in enumerate(np.append(mask, False)):
        if m and start is None:
            start = i
        elif not m and start is not None:
            out.append([float(angle_deg[start]), float(angle_deg[i - 1])])
            start = None
    return out


def _json(a: np.ndarray):
    """An array as nested lists, NaN as None."""
    return np.where(np.isfinite(a), a, None).tolist() if a.dtype.kind == "f" else a.tolist()


def make_axis(err_arcsec: np.ndarray, flags: np.ndarray, angle_x_deg: np.ndarray,
              angle_y_deg: np.ndarray, *, axis: str, reference: tuple[int, int],
              sigma_bin_deg: float, quantisation_arcsec: float,
              variant: BiasVariant = TABLE, pixels_per_tan: float = 1.0) -> dict:
    """The JSON dict of one axis (:class:`sunstrip.gnc.model.Axis`).

    Parameters
    ----------
    err_arcsec, flags : (S, T, D, ny, nx, K) calibrated errors (NaN: no angle) and
        strip flags
    angle_x_deg, angle_y_deg : the grid's nodes
    axis : "x" (the axis measures angle_x) or "y"
    reference : the indices of the reference temperature and distance
    sigma_bin_deg : target width of the sigma bins
    variant : how the bias is carried between nodes (harmonics need ``pixels_per_tan``)

    Raises
    ------
    ValueError
        No node gave an angle; :class:`~sunstrip.gnc.bias.Unresolved`: the nodes do not
        resolve ``variant``'s harmonics.

    Notes
    -----
    The row that gives the field, the truncated zones, the sigma bins' breaks and the
    harmonics' knots is the other angle's node nearest 0 of the first sensor at the
    reference temperature and distance; sigma is pooled over every sensor and every
    node (all rows) whose own angle falls in a bin.
    """
    table = node_table(err_arcsec, flags)
    ss, dof = scatter_sums(err_arcsec, table.valid)
    t_ref, d_ref = reference
    if axis == "x":
        own, row = angle_x_deg, (0, t_ref, d_ref, int(np.argmin(np.abs(angle_y_deg))),
                                 slice(None))
        node_angle = np.broadcast_to(angle_x_deg[None, :], ss.shape[3:])
    else:
        own, row = angle_y_deg, (0, t_ref, d_ref, slice(None),
                                 int(np.argmin(np.abs(angle_x_deg))))
        node_angle = np.broadcast_to(angle_y_deg[:, None], ss.shape[3:])
    classes = node_classes(table, row)
    edges = sigma_edges(own, classes, sigma_bin_deg)
    sigma, bin_dof = binned_sigma(ss, dof, node_angle, edges)
    good = classes > 0
    if not good.any():
        raise ValueError(f"axis {axis}: no node gave an angle in most realizations")
    knots = knots_deg(float(own[good].min()), float(own[good].max()),
                      variant.knot_spacing_deg)
    coef = None
    if variant.harmonics:
        coef = harmonic_coefficients(table, own, axis, variant, pixels_per_tan, knots)
        if coef is None:
            raise Unresolved(f"axis {axis}: the nodes do not resolve {variant.name}")
    return {"bias_arcsec": _json(table.bias_arcsec), "flags": _json(table.flags),
            "bias_model": {"interpolation": variant.interpolation,
                           "harmonics": variant.harmonics,
                           "knot_spacing_deg": variant.knot_spacing_deg,
                           "pixels_per_tan": float(pixels_per_tan),
                           "knots_deg": knots.tolist(),
                           "coefficients": None if coef is None else coef.tolist()},
            "sigma": {"edges_deg": edges.tolist(), "sigma_arcsec": _json(sigma),
                      "dof": bin_dof.tolist()},
            "field_deg": [float(own[good].min()), float(own[good].max())],
            "truncated_deg": intervals(own, classes == 2),
            "noise_equivalent_angle_arcsec": pooled_sigma(ss[:, t_ref, d_ref],
                                                          dof[:, t_ref, d_ref]),
            "quantisation_arcsec": float(quantisation_arcsec)}
