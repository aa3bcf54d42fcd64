"""An axis of the error model from a dataset's calibrated errors: pure numpy.

The input is what :func:`sunstrip.reduce_job.reduce_strips` gives for one channel, put
on the model's grid: calibrated errors ``err`` (arcsec, NaN where the strip gave no
angle) and strip flags, both shaped (distance, angle_y node, angle_x node, realization).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from centroid.estimators import TRUNCATED


@dataclass(frozen=True)
class NodeTable:
    """Per node: the mean error of the valid realizations, the flags most carry.

    Attributes
    ----------
    bias_arcsec : (D, ny, nx) NaN where the node is not valid
    flags : (D, ny, nx) uint8, each bit set where more than half the realizations have it
    valid : (D, ny, nx) more than half the realizations gave an angle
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
    step = np.diff(a)
    lo, hi = a[0] - step[0] / 2, a[-1] + step[-1] / 2
    change = np.flatnonzero(np.diff(classes) != 0)
    breaks = [lo, *((a[change] + a[change + 1]) / 2), hi]
    edges = [lo]
    for left, right in itertools.pairwise(breaks):
        parts = max(1, round((right - left) / width_deg))
        edges += list(np.linspace(left, right, parts + 1)[1:])
    return np.asarray(edges)


def binned_sigma(ss: np.ndarray, dof: np.ndarray, node_angle_deg: np.ndarray,
                 edges_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pooled sigma per distance and bin of the axis's angle: (D, m) sigma, (D, m) dof.

    ``node_angle_deg`` (ny, nx) is the axis's own angle at each node.
    """
    m = len(edges_deg) - 1
    idx = np.clip(np.searchsorted(edges_deg, node_angle_deg, side="right") - 1, 0, m - 1)
    sigma = np.full((ss.shape[0], m), np.nan)
    total = np.zeros((ss.shape[0], m), np.int64)
    for b in range(m):
        sel = idx == b
        for d in range(ss.shape[0]):
            total[d, b] = int(dof[d][sel].sum())
            sigma[d, b] = pooled_sigma(ss[d][sel], dof[d][sel])
    return sigma, total


def node_classes(table: NodeTable, d: int, row: tuple) -> np.ndarray:
    """0 invalid, 1 whole image, 2 truncated, per node of ``table``'s row (d, *row)."""
    valid, flags = table.valid[d][row], table.flags[d][row]
    return np.where(valid, np.where((flags & TRUNCATED) != 0, 2, 1), 0)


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
              angle_y_deg: np.ndarray, *, axis: str, reference: int,
              sigma_bin_deg: float, quantisation_arcsec: float) -> dict:
    """The JSON dict of one axis (:class:`sunstrip.gnc.model.Axis`).

    Parameters
    ----------
    err_arcsec, flags : (D, ny, nx, K) calibrated errors (NaN: no angle) and strip flags
    angle_x_deg, angle_y_deg : the grid's nodes
    axis : "x" (the axis measures angle_x) or "y"
    reference : the index of the reference distance
    sigma_bin_deg : target width of the sigma bins

    Notes
    -----
    The row that gives the field, the truncated zones and the sigma bins' breaks is the
    other angle's node nearest 0 at the reference distance; sigma is pooled over every
    node (all rows) whose own angle falls in a bin.
    """
    table = node_table(err_arcsec, flags)
    ss, dof = scatter_sums(err_arcsec, table.valid)
    if axis == "x":
        own, row = angle_x_deg, (int(np.argmin(np.abs(angle_y_deg))), slice(None))
        node_angle = np.broadcast_to(angle_x_deg[None, :], ss.shape[1:])
    else:
        own, row = angle_y_deg, (slice(None), int(np.argmin(np.abs(angle_x_deg))))
        node_angle = np.broadcast_to(angle_y_deg[:, None], ss.shape[1:])
    classes = node_classes(table, reference, row)
    edges = sigma_edges(own, classes, sigma_bin_deg)
    sigma, bin_dof = binned_sigma(ss, dof, node_angle, edges)
    good = classes > 0
    if not good.any():
        raise ValueError(f"axis {axis}: no node gave an angle in most realizations")
    return {"bias_arcsec": _json(table.bias_arcsec), "flags": _json(table.flags),
            "sigma": {"edges_deg": edges.tolist(), "sigma_arcsec": _json(sigma),
                      "dof": bin_dof.tolist()},
            "field_deg": [float(own[good].min()), float(own[good].max())],
            "truncated_deg": intervals(own, classes == 2),
            "noise_equivalent_angle_arcsec": pooled_sigma(ss[reference], dof[reference]),
            "quantisation_arcsec": float(quantisation_arcsec)}
