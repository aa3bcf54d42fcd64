"""What ``sunstrip optimize`` writes: the trials table, the front, the best design, the report.

Every file is written atomically (temp file + rename). The front is the render-verified
one: the promoted trials whose render meets every constraint, none dominated by another
(:func:`validation.optimize_select.front`); the best design is the front's best in the
first objective (ties: the next objectives), written as a scene file that
:func:`scenes.load.load_scene` reads and ``sunstrip reproduce`` runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from scenes.load import scene_inputs
from sunstrip.datasets import atomic_write_bytes, atomic_write_json
from sunstrip.optimize_job import OptimizeRun, signed_values
from sunstrip.trade_job import figure_value
from validation.optimize_schema import OBJECTIVE_FIGURES
from validation.optimize_select import front

TRIALS = "trials.csv"
PARQUET = "trials.parquet"
BEST = "best_design.toml"
REPORT = "report.md"
FIGURES = ("pareto.png", "history.png")


# ------------------------------------------------------------------------- the table

def _figures(trial) -> dict[str, float]:
    got = (trial.user_attrs.get("figures") or {}) if trial is not None else {}
    return {k: figure_value(got.get(k)) for k in OBJECTIVE_FIGURES}


def verified_front(run: OptimizeRun) -> list[int]:
    """Analytic trial numbers of the render-verified front, best first (first objective)."""
    done = [(n, t) for n, t in sorted(run.render.items())
            if t.state.name == "COMPLETE" and t.values is not None]
    if not done:
        return []
    values = signed_values(run.plan, [t.values for _, t in done])
    ok = np.array([bool(t.user_attrs.get("feasible")) for _, t in done])
    idx = front(values, ok)
    order = sorted(idx, key=lambda i: (*values[i], done[i][0]))
    return [done[i][0] for i in order]


def trial_rows(run: OptimizeRun) -> list[dict[str, Any]]:
    """One row per analytic trial: state, feasibility, params, both fidelities' figures."""
    on_front = verified_front(run)
    best = on_front[0] if on_front else None
    rows = []
    for t in run.analytic:
        r = run.render.get(t.number)
        row = {"trial": t.number, "state": t.state.name.lower(),
               "feasible_analytic": t.user_attrs.get("feasible", False),
               "promoted": r is not None,
               "feasible_render": bool(r is not None and r.user_attrs.get("feasible")),
               "render_front": t.number in on_front, "best": t.number == best,
               **{k: t.params.get(k) for k in run.plan.keys}}
        row |= {f"analytic_{k}": v for k, v in _figures(t).items()}
        row |= {f"render_{k}": v for k, v in _figures(r).items()}
        row["note"] = t.user_attrs.get("note", "")
        row["render_note"] = r.user_attrs.get("note", "") if r is not None else ""
        rows.append(row)
    return rows


def _cell(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return "" if v is None else str(v)


def write_table(out: Path, rows: list[dict]) -> None:
    """``trials.csv`` (full-precision floats) and ``trials.parquet``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = list(rows[0]) if rows else ["trial"]
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in columns])
    atomic_write_bytes(out / TRIALS, text.getvalue().encode())
    data = {}
    for c in columns:
        values = [row[c] for row in rows]
        kinds = {type(v) for v in values if v is not None}
        data[c] = [None if v is None else str(v) for v in values] \
            if len(kinds - {int, float}) and len(kinds) > 1 else values
    from sunstrip import __version__
    from sunstrip.datasets.conventions import with_cf_metadata

    table = with_cf_metadata(pa.table(data), f"sunstrip optimize: {out.name}",
                             "sunstrip optimize", sunstrip_version=__version__)
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic_write_bytes(out / PARQUET, buf.getvalue().to_pybytes())


# ------------------------------------------------------------------ the best design

def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") \
            if math.isinf(v) else repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v))


def scene_toml(data: dict[str, Any], header: list[str]) -> str:
    """A scene's inputs as a TOML scene file (``None`` values left out: their defaults)."""
    lines = [f"# {h}" for h in header]

    def table(node: dict, name: str) -> None:
        plain = {k: v for k, v in node.items() if not isinstance(v, dict) and v is not None}
        if name:
            lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in plain.items())
        for k, v in node.items():
            if isinstance(v, dict):
                table(v, f"{name}.{k}" if name else k)

    table(data, "")
    return "\n".join(lines) + "\n"


def write_best(out: Path, run: OptimizeRun, number: int) -> dict[str, Any]:
    """``best_design.toml``: the design's whole scene (estimator and lab keys as comments)."""
    trial = next(t for t in run.analytic if t.number == number)
    point = run.plan.point(dict(trial.params), where=f"trial {number}")
    data = scene_inputs(point.scene)
    data["name"] = f"{run.plan.source.stem}_best"
    data["description"] = f"the best render-verified design of {run.plan.source.name}, " \
                          f"trial {number}"
    header = [f"sunstrip optimize {run.plan.source.name}: trial {number}, render-verified",
              f"estimator: {json.dumps(point.spec.to_dict())}"]
    if point.lab_scene is not None:
        lab = {k: v for k, v in (run.plan.study.fixed | dict(trial.params)).items()
               if k.startswith("lab.")}
        header.append(f"calibrated on the lab: {json.dumps(lab, default=str)}")
    atomic_write_bytes(out / BEST, scene_toml(data, header).encode())
    return {"trial": number, "params": dict(trial.params), "estimator": point.spec.to_dict()}


# ------------------------------------------------------------------------ the figures

def _save(fig, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    atomic_write_bytes(path, buf.getvalue())


def pareto_figure(run: OptimizeRun, rows: list[dict], path: Path) -> None:
    """The first two objectives (one objective: against the first constraint's figure,
    else the trial): analytic trials, feasible or not, the rendered ones joined to their
    render, the verified front."""
    from matplotlib.figure import Figure

    objs = [o.figure for o in run.plan.study.objectives]
    cons = [c.figure for c in run.plan.study.constraints if c.figure != objs[0]]
    x_key, y_key = (objs[0], objs[1]) if len(objs) > 1 else \
        (objs[0], cons[0]) if cons else ("trial", objs[0])

    def get(row, fid, key):
        return float(row[key]) if key == "trial" else row[f"{fid}_{key}"]

    fig = Figure(figsize=(6.4, 4.6), layout="constrained")
    ax = fig.add_subplot()
    for feas, style in ((False, dict(c="0.7", marker="x", s=14, label="analytic, infeasible")),
                        (True, dict(c="tab:blue", marker="o", s=14, label="analytic, feasible"))):
        pts = [(get(r, "analytic", x_key), get(r, "analytic", y_key)) for r in rows
               if r["state"] == "complete" and r["feasible_analytic"] == feas]
        if pts:
            ax.scatter(*zip(*pts, strict=True), **style)
    for r in rows:
        if r["promoted"]:
            a = (get(r, "analytic", x_key), get(r, "analytic", y_key))
            b = (get(r, "render", x_key), get(r, "render", y_key))
            ax.plot([a[0], b[0]], [a[1], b[1]], c="tab:red", lw=0.6)
            ax.scatter(*b, c="tab:red" if r["feasible_render"] else "none",
                       edgecolors="tab:red", marker="s", s=30)
    ax.scatter([], [], c="tab:red", marker="s", label="render (hollow: infeasible)")
    front_pts = sorted((get(r, "render", x_key), get(r, "render", y_key)) for r in rows
                       if r["render_front"])
    if front_pts:
        ax.plot(*zip(*front_pts, strict=True), c="k", lw=1.2, label="render-verified front")
    ax.set_xlabel(x_key)
    ax.set_ylabel(y_key)
    ax.legend(fontsize=7)
    ax.set_title(f"{run.plan.source.name}: {len(rows)} trials", fontsize=9)
    _save(fig, path)


def history_figure(run: OptimizeRun, rows: list[dict], path: Path) -> None:
    """Each objective against the trial number, with the best feasible value so far."""
    from matplotlib.figure import Figure

    objs = run.plan.study.objectives
    fig = Figure(figsize=(6.4, 2.6 * len(objs)), layout="constrained")
    for i, obj in enumerate(objs):
        ax = fig.add_subplot(len(objs), 1, i + 1)
        done = [r for r in rows if r["state"] == "complete"]
        n = [r["trial"] for r in done]
        v = [r[f"analytic_{obj.figure}"] for r in done]
        ax.scatter(n, v, s=8, c=["tab:blue" if r["feasible_analytic"] else "0.7"
                                 for r in done])
        best, line = math.inf, []
        sign = 1 if obj.direction == "minimize" else -1
        for r in done:
            if r["feasible_analytic"]:
                best = min(best, sign * r[f"analytic_{obj.figure}"])
            line.append(sign * best if math.isfinite(best) else math.nan)
        ax.step(n, line, where="post", c="k", lw=1, label="best feasible so far")
        ax.set_ylabel(obj.figure, fontsize=8)
        ax.legend(fontsize=7)
    ax.set_xlabel("trial")
    _save(fig, path)


def importances(run: OptimizeRun, study) -> dict[str, dict[str, float]]:
    """Optuna's parameter importances per objective (its default evaluator, PED-ANOVA:
    which parameters set the best trials apart), over the analytic trials; a maximised
    objective negated (the evaluator looks for low targets); empty where too few
    trials finished."""
    import optuna

    out = {}
    for i, obj in enumerate(run.plan.study.objectives):
        sign = 1.0 if obj.direction == "minimize" else -1.0
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                imp = optuna.importance.get_param_importances(
                    study, target=lambda t, i=i, s=sign: s * t.values[i])
            out[obj.figure] = {k: float(v) for k, v in imp.items()}
        except (ValueError, RuntimeError, ZeroDivisionError):
            out[obj.figure] = {}
    return out


# ------------------------------------------------------------------------- the report

def write_outputs(out: Path, run: OptimizeRun, study) -> dict[str, Any]:
    """Everything a designer reads, from the two studies' trials; the summary."""
    rows = trial_rows(run)
    write_table(out, rows)
    on_front = verified_front(run)
    best = write_best(out, run, on_front[0]) if on_front else None
    if best is None and (out / BEST).exists():
        (out / BEST).unlink()  # a best design from another budget would mislead
    imps = importances(run, study)
    pareto_figure(run, rows, out / FIGURES[0])
    history_figure(run, rows, out / FIGURES[1])
    summary = {"trials": len(rows), "complete": sum(r["state"] == "complete" for r in rows),
               "feasible_analytic": sum(bool(r["feasible_analytic"]) for r in rows),
               "promoted": len(run.render),
               "feasible_render": sum(r["feasible_render"] for r in rows),
               "front": on_front, "best": best, "importances": imps,
               "computed_this_run": len(run.computed), "rendered_this_run": len(run.rendered),
               "wall_s": round(run.wall_s, 2), "workers": run.workers}
    atomic_write_json(out / "summary.json", summary)
    atomic_write_bytes(out / run.plan.source.name, run.plan.source.read_bytes())
    atomic_write_bytes(out / REPORT, report_markdown(run, rows, summary).encode())
    return summary


def _f(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.4g}"
    return str(v)


def report_markdown(run: OptimizeRun, rows: list[dict], summary: dict) -> str:
    """The short report: the search, the best design, the front, the importances."""
    st = run.plan.study
    objs = [o.figure for o in st.objectives]
    cons = [f"{c.figure} {'>= ' + _f(c.min) if c.min is not None else ''}"
            f"{' and ' if c.min is not None and c.max is not None else ''}"
            f"{'<= ' + _f(c.max) if c.max is not None else ''}" for c in st.constraints]
    lines = [f"# Design search: {run.plan.source.name}", "",
             st.description or "", "",
             f"Base `{st.base}`, sampler {st.sampler} (seed {st.seed}, batches of "
             f"{st.budget.batch}), {summary['trials']} analytic trials "
             f"({summary['complete']} complete, {summary['feasible_analytic']} feasible), "
             f"{summary['promoted']} rendered ({summary['feasible_render']} feasible). This "
             f"run computed {summary['computed_this_run']} trials and rendered "
             f"{summary['rendered_this_run']} in {run.wall_s:.1f} s on {run.workers} "
             "worker(s).", "",
             "Objectives: " + ", ".join(f"{o.direction} {o.figure}" for o in st.objectives)
             + ". Constraints: " + ("; ".join(cons) or "none") + ".", ""]
    keys = list(run.plan.keys)
    if summary["best"]:
        b = summary["best"]
        r = next(x for x in rows if x["trial"] == b["trial"])
        lines += ["## The best render-verified design", "",
                  f"Trial {b['trial']}, written as `{BEST}` (`sunstrip reproduce {BEST}`): "
                  + ", ".join(f"`{k}` = {_f(v)}" for k, v in b["params"].items()) + ".", "",
                  "| figure | analytic | render |", "|---|---|---|"]
        for k in dict.fromkeys(objs + [c.figure for c in st.constraints]):
            lines.append(f"| {k} | {_f(r[f'analytic_{k}'])} | {_f(r[f'render_{k}'])} |")
        lines.append("")
    else:
        lines += ["## No render-verified design meets the constraints", "",
                  "No rendered trial met every constraint: extend the budget or the "
                  "promotion, or relax the constraints. No best design is written.", ""]
    lines += ["## The rendered trials", "",
              "Every promoted trial with both fidelities' objective values "
              "(front: on the render-verified front).", "",
              "| trial | " + " | ".join(keys) + " | " + " | ".join(
                  f"{o} analytic | {o} render" for o in objs) + " | feasible (render) | front |",
              "|" + "---|" * (1 + len(keys) + 2 * len(objs) + 2)]
    for r in rows:
        if r["promoted"]:
            lines.append(f"| {r['trial']} | " + " | ".join(_f(r[k]) for k in keys) + " | "
                         + " | ".join(f"{_f(r[f'analytic_{o}'])} | {_f(r[f'render_{o}'])}"
                                      for o in objs)
                         + f" | {'yes' if r['feasible_render'] else 'no'} | "
                         f"{'yes' if r['render_front'] else ''} |")
    lines += ["", "## Parameter importances (Optuna's PED-ANOVA, analytic trials)", ""]
    for obj, imp in summary["importances"].items():
        shown = ", ".join(f"`{k}` {v:.2f}" for k, v in imp.items()) or "too few trials"
        lines.append(f"- {obj}: {shown}")
    lines += ["", "![Pareto front](pareto.png)", "", "![history](history.png)", "",
              f"Every trial: `{TRIALS}` / `{PARQUET}`; the Optuna studies: `study.db` "
              "(studies `analytic` and `render`).", ""]
    return "\n".join(lines)
