"""The unknowns' space as ``summary.json`` has it: ``unknowns``, and the first table's
statistics over the space.

Built from a :class:`validation.unknowns_score.UnknownsResult`; the paper's intervals are
:func:`validation.summary.paper_interval`'s (one rule for the preset point and the space).
No number is typed here. The report's section on it: :mod:`report.unknowns`.
"""

from __future__ import annotations

import math

import numpy as np

from validation.unknowns import UNKNOWNS
from validation.unknowns_score import (
    HEADLINE,
    ROWS,
    aliases,
    conditional_holds,
    first_order_shares,
)
from validation.unknowns_score import row_statistics as _stats

#: Equal parts of a continuous unknown's range in the "where it holds" table.
CONDITIONAL_BINS = {True: 4, False: 2}   # 32 points or more: quarters; fewer: halves


def _plain(v):
    """JSON-ready: numpy scalars to Python, NaN and infinities to None."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    return v.item() if isinstance(v, np.generic) else v


def _interval(row, pixel_arcsec: np.ndarray):
    """(as stated, low, high) of a row's paper figure, low and high one per point."""
    from validation.summary import paper_interval

    if row.paper_key is None:
        return None, None, None
    got = [paper_interval(row.paper_key, float(p)) for p in pixel_arcsec]
    return got[0][0], np.array([g[1] for g in got]), np.array([g[2] for g in got])


def holds(res, name: str = HEADLINE) -> np.ndarray:
    """(n,) where the paper's statement of row ``name`` holds at each point."""
    row = next(r for r in ROWS if r.name == name)
    _, lo, hi = _interval(row, res.pixel_arcsec)
    v = res.rows[name]
    return np.isfinite(v) & (lo <= v) & (v <= hi)


def summary(res) -> dict:
    """``summary.json``'s ``unknowns``: points, parameters, rows, shares, conditional."""
    rows = {}
    for row in ROWS:
        stated, lo, hi = _interval(row, res.pixel_arcsec)
        rows[row.name] = {"table_key": row.table_key, "paper": stated, "what": row.what,
                          **_stats(res.rows[row.name], lo, hi)}
    y = res.rows[HEADLINE]
    pop = res.population
    return _plain({
        "plan": res.plan, "n_points": len(res.points), "estimator": res.estimator,
        "design": f"scrambled Sobol', {len(res.points)} points; render unknowns at their "
                  "levels by the coordinate's bin; each point its own sensor",
        "sizes": {"cal_count": res.cal_count, "test_count": res.test_count,
                  "realizations": res.realizations, "renders": res.renders},
        "parameters": [{"name": u.name, "range": None if u.low is None else [u.low, u.high],
                        "levels": list(u.levels) or None,
                        "levels_used": list(res.levels[u.name]) if u.name in res.levels
                        else None, "reason": u.reason, "key": u.key, "render": u.render}
                       for u in UNKNOWNS],
        "points": [{"index": p.index, "values": p.values, "sensor_seed": p.sensor_seed,
                    **{name: res.rows[name][p.index] for name in res.rows}}
                   for p in res.points],
        "rows": rows,
        "shares": first_order_shares(res.u, y, res.levels),
        "conditional": conditional_holds(res.u, y, holds(res), res.levels,
                                         CONDITIONAL_BINS[len(y) >= 32]),
        "aliased": aliases(res.u, res.levels, CONDITIONAL_BINS[len(y) >= 32]),
        "threshold_population": {
            "thresholds": list(pop.thresholds), "sensors": pop.max_error_arcsec.shape[1],
            "estimators": {e: {"median": list(pop.percentile(e, 50)),
                               "p5": list(pop.percentile(e, 5)),
                               "p95": list(pop.percentile(e, 95))} for e in pop.estimators}},
        "compute_s": round(res.compute_s, 2)})


def annotate(table: list[dict], u: dict | None) -> None:
    """Give each table row the unknowns' statistics of the figure it shows (or None)."""
    by_key = {} if u is None else {v["table_key"]: v for v in u["rows"].values()}
    for row in table:
        got = by_key.get(row.get("key"))
        row["unknowns"] = None if got is None else {k: got[k] for k in (
            "median", "p5", "p95", "holds_fraction")}
