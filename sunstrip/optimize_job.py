"""``sunstrip optimize``: a design search on Optuna, analytic trials promoted to renders.

The study file is validated first (:func:`validation.optimize_schema.plan_optimize`). Its
Optuna studies live in ``DIR/study.db`` (SQLite): ``analytic``, the search, and
``render``, one trial per promoted analytic trial. The search asks the sampler for a
batch of ``budget.batch`` trials (its seed drawn from the study's ``seed`` and the batch's
index by :class:`numpy.random.SeedSequence`), computes them on Dask workers (the trade's
:func:`sunstrip.trade_job.compute_point`, one task per trial) and tells the results in
trial order: the trials depend on the seed and the batch size, never on the number of
workers or on the order they finish in. A rerun continues the study: trials asked but
not told (an interrupted batch) are computed with the parameters they were given, a
finished trial is never computed again, and then new batches are asked until the budget.
After the search the most promising trials (feasible, by Pareto rank) are rendered.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from validation.optimize_schema import (
    OptimizePlan,
    Parameter,
    derived_figures,
    plan_optimize,
    violations,
)
from validation.trade_schema import StudyError, point_hash

STORAGE = "study.db"
STUDIES = ("analytic", "render")


@dataclass(frozen=True)
class TrialResult:
    """One computed trial: its figures (trade figures and derived), or why it failed."""

    figures: dict[str, float] | None
    note: str


@dataclass(frozen=True)
class OptimizeRun:
    """What a run did: the two studies' trials and what this run computed.

    ``computed`` the analytic trial numbers this run computed (resumed ones included),
    ``rendered`` the analytic trial numbers it rendered.
    """

    plan: OptimizePlan
    analytic: tuple[Any, ...]   # optuna FrozenTrial, by number
    render: dict[int, Any]      # analytic trial number -> its render FrozenTrial
    computed: tuple[int, ...]
    rendered: tuple[int, ...]
    wall_s: float
    workers: int
    summary: dict[str, Any] = field(default_factory=dict)  # summary.json, once written


# ----------------------------------------------------------------------- the studies

def distributions(plan: OptimizePlan) -> dict[str, Any]:
    """Optuna's distribution of every parameter, by key."""
    from optuna.distributions import (
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )

    def one(par: Parameter):
        if par.kind == "categorical":
            return CategoricalDistribution(par.choices)
        if par.kind == "int":
            return IntDistribution(par.low, par.high, log=par.log, step=int(par.step or 1))
        return FloatDistribution(par.low, par.high, log=par.log, step=par.step)

    return {k: one(p) for k, p in plan.study.parameters.items()}


def open_studies(plan: OptimizePlan, out: Path):
    """The ``analytic`` and ``render`` Optuna studies in ``out/study.db``, created or
    loaded; StudyError when the directory holds another search (another fingerprint)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{out / STORAGE}")
    directions = [o.direction for o in plan.study.objectives]
    studies = [optuna.create_study(storage=storage, study_name=name, directions=directions,
                                   load_if_exists=True) for name in STUDIES]
    for study in studies:
        held = study.user_attrs.get("fingerprint")
        if held is None:
            study.set_user_attr("fingerprint", plan.fingerprint)
        elif held != plan.fingerprint:
            raise StudyError(f"--out: {out} holds another search ({STORAGE} was made by a "
                             "study with other parameters, objectives, constraints, seed "
                             "or settings); give this one a directory of its own")
    return studies


def batch_seed(seed: int, batch: int) -> int:
    """The sampler's seed for batch ``batch``: SeedSequence(seed, spawn_key=(batch,))."""
    return int(np.random.SeedSequence(seed, spawn_key=(batch,)).generate_state(1)[0])


def batch_sampler(plan: OptimizePlan, batch: int):
    """A fresh sampler for one batch, seeded by :func:`batch_seed` (so that a resumed
    study asks what an uninterrupted one would)."""
    import optuna

    st = plan.study
    seed = batch_seed(st.seed, batch)
    with warnings.catch_warnings():  # multivariate TPE is "experimental"
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        if st.sampler == "nsga2":
            return optuna.samplers.NSGAIISampler(population_size=max(st.budget.batch, 2),
                                                 seed=seed)
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)


# ---------------------------------------------------------------------- evaluation

def _payloads(plan: OptimizePlan, items: list[tuple[int, dict]], fidelity: str):
    """(number, payload or None, the point or the reason it was refused) per item."""
    from sunstrip.trade_job import Task, point_payload

    settings = plan.study.settings
    for number, params in items:
        try:
            point = plan.point(params, where=f"trial {number}")
        except StudyError as exc:
            yield number, None, str(exc).split(": ", 1)[-1]
            continue
        task = Task(point, fidelity, point_hash(point, fidelity, settings))
        yield number, point_payload(task, settings), point


def evaluate(client, plan: OptimizePlan, items: list[tuple[int, dict]],
             fidelity: str) -> list[tuple[int, TrialResult]]:
    """Compute trials on the cluster; the results in the order of ``items``."""
    from sunstrip.trade_job import compute_point, figure_value

    jobs = list(_payloads(plan, items, fidelity))
    futures = {number: client.submit(compute_point, payload, pure=False)
               for number, payload, _ in jobs if payload is not None}
    results = []
    for number, payload, point in jobs:
        if payload is None:
            results.append((number, TrialResult(None, f"refused: {point}")))
            continue
        try:
            record = futures[number].result()
        except Exception as exc:  # one trial's failure is recorded, not fatal
            reason = f"{type(exc).__name__}: {exc}".splitlines()[0]
            results.append((number, TrialResult(None, f"failed: {reason}")))
            continue
        figures = {k: figure_value(v) for k, v in record["figures"].items()}
        figures |= derived_figures(point.scene)
        results.append((number, TrialResult(figures, record.get("note", ""))))
    return results


def trial_attrs(plan: OptimizePlan, result: TrialResult) -> tuple[list[float] | None,
                                                                  dict[str, Any]]:
    """(objective values or None when one is undefined, the trial's user attributes)."""
    attrs: dict[str, Any] = {"note": result.note}
    if result.figures is None:
        return None, attrs
    cons = violations(result.figures, plan.study.constraints)
    from sunstrip.trade_job import plain_figure

    attrs |= {"figures": {k: plain_figure(v) for k, v in result.figures.items()},
              "constraints": cons, "feasible": all(c <= 0 for c in cons)}
    values = [result.figures[o.figure] for o in plan.study.objectives]
    return (None if any(math.isnan(v) for v in values) else values), attrs


def constraint_names(plan: OptimizePlan) -> list[str]:
    """One name per bound, in the order of :func:`validation.optimize_schema.violations`."""
    return [f"{c.figure} {op} {bound}" for c in plan.study.constraints
            for bound, op in ((c.max, "<="), (c.min, ">=")) if bound is not None]


def tell(study, trial, plan: OptimizePlan, result: TrialResult) -> None:
    """Record a computed trial: its attributes and constraints (which the samplers
    read: <= 0 is met), then its values (or FAIL)."""
    import optuna

    values, attrs = trial_attrs(plan, result)
    live = optuna.trial.Trial(study, trial._trial_id)
    for key, value in attrs.items():
        live.set_user_attr(key, value)
    for name, value in zip(constraint_names(plan), attrs.get("constraints", ()),
                           strict=False):
        live.set_constraint(name, value)
    if values is None:
        study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    else:
        study.tell(trial.number, values)


# -------------------------------------------------------------------------- search

def search(client, plan: OptimizePlan, study, *, deadline: float | None,
           on_trial: Callable[[int, str], None] | None = None) -> list[int]:
    """Finish the asked trials, then ask and compute batches until the budget."""
    import optuna

    dists = distributions(plan)
    budget = plan.study.budget
    computed: list[int] = []

    def run(trials) -> None:
        items = [(t.number, dict(t.params)) for t in trials]
        by_number = {t.number: t for t in trials}
        for number, result in evaluate(client, plan, items, "analytic"):
            tell(study, by_number[number], plan, result)
            computed.append(number)
            if on_trial:
                on_trial(number, "complete" if result.figures else "failed")

    pending = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
    if pending:
        run(sorted(pending, key=lambda t: t.number))
    while (asked := len(study.get_trials(deepcopy=False))) < budget.trials:
        if deadline is not None and time.monotonic() > deadline:
            break
        size = min(budget.batch - asked % budget.batch, budget.trials - asked)
        study.sampler = batch_sampler(plan, asked // budget.batch)
        run([study.ask(fixed_distributions=dists) for _ in range(size)])
    return computed


def promote(client, plan: OptimizePlan, analytic, render_study) -> list[int]:
    """Render the most promising analytic trials not rendered yet; their numbers."""
    import optuna

    from validation.optimize_select import promising

    done = {t.user_attrs.get("analytic_trial") for t in render_study.get_trials()}
    trials = [t for t in analytic.get_trials(deepcopy=False,
                                             states=(optuna.trial.TrialState.COMPLETE,))]
    if not trials or plan.study.promote.count == 0:
        return []
    values = signed_values(plan, [t.values for t in trials])
    cons = np.asarray([t.user_attrs.get("constraints", []) for t in trials], dtype=float)
    chosen = [trials[i] for i in promising(values, cons.reshape(len(trials), -1),
                                           plan.study.promote.count,
                                           positions=unit_positions(plan, trials),
                                           spacing=plan.study.promote.spacing)]
    todo = [t for t in chosen if t.number not in done]
    if not todo:
        return []
    dists = distributions(plan)
    for number, result in evaluate(client, plan, [(t.number, dict(t.params)) for t in todo],
                                   "render"):
        values, attrs = trial_attrs(plan, result)
        attrs["analytic_trial"] = number
        state = optuna.trial.TrialState.FAIL if values is None else \
            optuna.trial.TrialState.COMPLETE
        params = next(t.params for t in todo if t.number == number)
        cons = dict(zip(constraint_names(plan), attrs.get("constraints", ()), strict=False))
        render_study.add_trial(optuna.trial.create_trial(
            state=state, values=values, params=params, distributions=dists,
            user_attrs=attrs, constraints=cons or None))
    return [t.number for t in todo]


def unit_positions(plan: OptimizePlan, trials) -> np.ndarray:
    """Each trial's parameters scaled to [0, 1] over their bounds (log ones in log; a
    choice by its index)."""
    cols = []
    for key, par in plan.study.parameters.items():
        if par.kind == "categorical":
            x = [par.choices.index(t.params[key]) / max(len(par.choices) - 1, 1)
                 for t in trials]
        else:
            f = math.log if par.log else float
            x = [(f(t.params[key]) - f(par.low)) / (f(par.high) - f(par.low)) for t in trials]
        cols.append(x)
    return np.asarray(cols, dtype=np.float64).T.reshape(len(trials), len(cols))


def signed_values(plan: OptimizePlan, values) -> np.ndarray:
    """Objective values with maximised ones negated: smaller is better in every column."""
    sign = np.array([1.0 if o.direction == "minimize" else -1.0
                     for o in plan.study.objectives])
    return np.asarray(values, dtype=np.float64).reshape(-1, len(sign)) * sign


def run_optimize(study_path: Path | str, out: Path, *, workers: int = 2,
                 scheduler: str | None = None,
                 on_start: Callable[[int, int], None] | None = None,
                 on_trial: Callable[[int, str], None] | None = None) -> OptimizeRun:
    """Plan, search, promote, then write the results (:mod:`sunstrip.optimize_report`).

    Parameters
    ----------
    workers : local Dask worker processes (ignored with ``scheduler``)
    on_start : called with (the budget's trials, the trials already finished)
    on_trial : called with (trial number, "complete" or "failed") as each is told
    """
    from sunstrip.datasets import guard_output_dir
    from sunstrip.optimize_report import write_outputs
    from sunstrip.trade_job import cluster_client

    t0 = time.perf_counter()
    plan = plan_optimize(study_path)  # a bad study: one line, before anything is written
    out = Path(out)
    guard_output_dir(out, "optimize")
    out.mkdir(parents=True, exist_ok=True)
    analytic, render_study = open_studies(plan, out)
    finished = [t for t in analytic.get_trials(deepcopy=False) if t.state.is_finished()]
    if on_start:
        on_start(plan.study.budget.trials, len(finished))
    timeout = plan.study.budget.timeout_s
    deadline = time.monotonic() + timeout if timeout > 0 else None
    with cluster_client(workers, scheduler) as client:
        n_workers = len(client.scheduler_info().get("workers", {}))
        computed = search(client, plan, analytic, deadline=deadline, on_trial=on_trial)
        rendered = promote(client, plan, analytic, render_study)
    trials = tuple(sorted(analytic.get_trials(), key=lambda t: t.number))
    render = {t.user_attrs["analytic_trial"]: t for t in render_study.get_trials()}
    run = OptimizeRun(plan, trials, render, tuple(computed), tuple(rendered),
                      time.perf_counter() - t0, n_workers)
    return replace(run, summary=write_outputs(out, run, analytic))
