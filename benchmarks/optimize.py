"""Benchmark: a design search against a product grid of as many analytic points.

The study (default ``examples/optimize_wide_field.toml``: six continuous parameters, the
smallest head with <= 2" over >= +-1.5 deg, which the paper's design does not meet) runs
on ``sunstrip optimize``; then a product grid of the same parameters over the same bounds,
with at least as many points as the search's analytic trials (3 levels for the first
three parameters, 2 for the rest, every choice of a categorical one: 648 points for the
example's six and its estimator), runs on ``sunstrip trade`` with the
same settings; the grid's best feasible point (if any) is rendered too. Both in the same
run, from empty directories, printed side by side.

Usage: python benchmarks/optimize.py [--study FILE] [--workers 2]
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

# benchmarks/centroid.py is named like the package: keep this folder off the import path
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).parent]
import numpy as np  # noqa: E402

from sunstrip.optimize_job import run_optimize  # noqa: E402
from sunstrip.trade_job import figure_value, run_trade  # noqa: E402
from validation.optimize_schema import derived_figures, plan_optimize, violations  # noqa: E402
from validation.trade_schema import plan_study  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LEVELS = (3, 3, 3, 2, 2, 2)


def _toml(v) -> str:
    return json.dumps(v)


def grid_axes(plan, levels: tuple[int, ...]) -> dict[str, list]:
    """Each searched key's grid values: ``levels`` points over its bounds (linspace)."""
    axes = {}
    for (key, par), k in zip(plan.study.parameters.items(),
                             itertools.chain(levels, itertools.repeat(2)), strict=False):
        if par.kind == "categorical":
            axes[key] = list(par.choices)
        elif par.kind == "int":
            axes[key] = sorted({round(float(v)) for v in np.linspace(par.low, par.high, k)})
        else:
            axes[key] = [float(v) for v in np.linspace(par.low, par.high, k)]
    return axes


def grid_study(plan, axes: dict[str, list]) -> str:
    """The trade study of the product of ``axes`` (the search's base, fixed, settings)."""
    st = plan.study
    near = plan.source.parent / st.base
    lines = [f"base = {_toml(str(near.resolve()) if near.is_file() else st.base)}",
             'combine = "product"', "[vary]"]
    lines += [f"{_toml(k)} = {_toml(v)}" for k, v in axes.items()]
    if st.fixed:
        lines.append("[fixed]")
        lines += [f"{_toml(k)} = {_toml(v)}" for k, v in st.fixed.items()]
    lines.append("[settings]")
    lines += [f"{k} = {_toml(v)}" for k, v in st.settings.model_dump().items()]
    return "\n".join(lines) + "\n"


def grid_best(plan, trade_plan, out: Path, fidelity: str = "analytic"):
    """(feasible points, the best feasible: (objective, point index, figures) or None)."""
    with open(out / "results.csv", newline="") as f:
        rows = {(int(r["point"]), r["fidelity"]): r for r in csv.DictReader(f)}
    obj = plan.study.objectives[0]
    sign = 1 if obj.direction == "minimize" else -1
    feasible = []
    for point in trade_plan.points:
        row = rows.get((point.index + 1, fidelity))
        if row is None or row["error"]:
            continue
        figs = {k: figure_value(None if row[k] == "nan" else row[k])
                for k in row if k not in ("point", "role", "fidelity", "hash", "error", "note")
                and k not in trade_plan.keys}
        figs |= derived_figures(point.scene)
        if all(c <= 0 for c in violations(figs, plan.study.constraints)):
            feasible.append((sign * figs[obj.figure], point.index, figs))
    return len(feasible), (min(feasible, key=lambda f: f[:2]) if feasible else None)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--study", type=Path, default=ROOT / "examples" / "optimize_wide_field.toml")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    plan = plan_optimize(args.study)
    obj = plan.study.objectives[0].figure
    tmp = Path(tempfile.mkdtemp(prefix="sunstrip-optimize-"))
    try:
        t0 = time.perf_counter()
        run = run_optimize(args.study, tmp / "search", workers=args.workers)
        search_s = time.perf_counter() - t0
        summary = run.summary
        best = summary["best"]
        with open(tmp / "search" / "trials.csv", newline="") as f:
            rendered = [r for r in csv.DictReader(f) if r["promoted"] == "True"]
        best_row = next((r for r in rendered if best and r["trial"] == str(best["trial"])),
                        None)
        grid_path = tmp / "grid.toml"
        grid_path.write_text(grid_study(plan, grid_axes(plan, LEVELS)))
        trade_plan = plan_study(grid_path)
        t0 = time.perf_counter()
        run_trade(grid_path, tmp / "grid", workers=args.workers)
        grid_s = time.perf_counter() - t0
        n_feasible, g_best = grid_best(plan, trade_plan, tmp / "grid")
        g_render = None
        if g_best is not None:  # render the grid's best, as the search's are
            one = tmp / "grid_best.toml"
            point = trade_plan.points[g_best[1]]
            one.write_text(grid_study(plan, {k: [v] for k, v in point.params.items()}))
            run_trade(one, tmp / "grid_render", fidelities=("render",), workers=args.workers)
            _, g_render = grid_best(plan, plan_study(one), tmp / "grid_render", "render")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"optimize benchmark: {args.study.name}, {len(plan.keys)} parameters, "
          f"{args.workers} workers, same run")
    print(f"{'':<44}{'optimize':>14}{'product grid':>14}")
    print(f"{'analytic points':<44}{summary['trials']:>14}{len(trade_plan.points):>14}")
    print(f"{'feasible analytic points':<44}{summary['feasible_analytic']:>14}{n_feasible:>14}")
    promoted = f"{summary['promoted']} ({summary['feasible_render']})"
    grid_rendered = f"1 ({int(g_render is not None)})" if g_best else "0"
    print(f"{'rendered points (feasible)':<44}{promoted:>14}{grid_rendered:>14}")
    a = float(best_row[f"analytic_{obj}"]) if best_row else float("nan")
    r = float(best_row[f"render_{obj}"]) if best_row else float("nan")
    ga = g_best[2][obj] if g_best else float("nan")
    gr = g_render[2][obj] if g_render else float("nan")
    print(f"{'best feasible ' + obj + ', analytic':<44}{a:>14.2f}{ga:>14.2f}")
    print(f"{'the same design rendered (render-verified)':<44}"
          f"{(f'{r:.2f}' if best else 'none'):>14}"
          f"{(f'{gr:.2f}' if g_render else 'none'):>14}")
    if best_row:
        for c in plan.study.constraints:
            print(f"{'  its ' + c.figure + ', render':<44}"
                  f"{float(best_row['render_' + c.figure]):>14.3f}"
                  f"{(f'{g_render[2][c.figure]:.3f}' if g_render else ''):>14}")
    print(f"{'wall time (s)':<44}{search_s:>14.1f}{grid_s:>14.1f}")
    figures = [obj, *dict.fromkeys(c.figure for c in plan.study.constraints)]
    print("the search's rendered trials, analytic -> render: "
          + ", ".join(figures) + ", feasible (render)")
    for row in sorted(rendered, key=lambda r: int(r["trial"])):
        print(f"  trial {row['trial']:>4}: " + ", ".join(
            f"{float(row['analytic_' + k]):.3f} -> {float(row['render_' + k]):.3f}"
            for k in figures) + f", {row['feasible_render']}")
    if best:
        print("best design: " + ", ".join(f"{k} = {v:.4g}" if isinstance(v, float) else
                                          f"{k} = {v}" for k, v in best["params"].items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
