"""``sunstrip trade``: a trade study, one Dask task per point, cached by the point's hash.

The study is planned and every point validated first (:func:`validation.trade_schema.plan_study`);
points whose ``DIR/points/<hash>.json`` exists are read, the others are submitted to a
Dask cluster (a local one of worker processes, one thread each, or an existing one) and
each finished point is written, atomically and by this process, as soon as it completes:
an interrupted or extended study computes only what is new. Figures depend only on the
point (fixed seeds), never on the number of workers or on the order they finish in.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenes.load import scene_from_dict, scene_inputs
from sunstrip.datasets import (
    DatasetError,
    atomic_write_bytes,
    atomic_write_json,
    guard_output_dir,
    read_json,
)
from validation.trade_schema import Plan, Point, Settings, plan_study, point_hash

#: Worker processes: one BLAS / OpenMP thread each (Dr.Jit is capped in render.workers).
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
RESULTS = "results.csv"
PARQUET = "results.parquet"
POINTS = "points"
META_COLUMNS = ("point", "role", "fidelity", "hash")


class ClusterError(RuntimeError):
    """The Dask scheduler cannot be reached or the cluster cannot start."""


@dataclass(frozen=True)
class Task:
    point: Point
    fidelity: str
    hash: str


@dataclass(frozen=True)
class TradeRun:
    """What a run did: its rows, and which points it computed or read from the cache.

    ``computed`` lists the hashes computed by this run in completion order; ``failed``
    (hash, one-line reason) the points whose computation raised (not cached).
    """

    plan: Plan
    rows: tuple[dict[str, Any], ...]
    computed: tuple[str, ...]
    cached: tuple[str, ...]
    failed: tuple[tuple[str, str], ...]
    wall_s: float
    workers: int


# ------------------------------------------------------------------------- worker side

def compute_point(payload: dict) -> dict:
    """Worker task: the figures of one point (payload: scene inputs, estimator, settings)."""
    from centroid.registry import EstimatorSpec
    from validation.trade import analytic_strips, evaluate_point, point_note

    t0 = time.perf_counter()
    for key, value in THREAD_ENV.items():
        os.environ.setdefault(key, value)
    scene = scene_from_dict(payload["scene"], source="trade point")
    spec = EstimatorSpec(**payload["estimator"])
    settings = Settings(**payload["settings"])
    if payload["fidelity"] == "render":
        from render.workers import init_worker, render_strips

        init_worker()
        strips = render_strips
    else:
        strips = analytic_strips
    lab = payload.get("lab")
    lab = None if lab is None else scene_from_dict(lab, source="trade point (lab)")
    figures = evaluate_point(scene, spec, settings, strips, lab)
    return {"figures": {k: plain_figure(v) for k, v in figures.items()},
            "note": point_note(figures),
            "meta": {"wall_s": round(time.perf_counter() - t0, 3), "pid": os.getpid()}}


def plain_figure(v):
    """A figure for JSON: a number, "inf" / "-inf", or None for NaN."""
    if isinstance(v, int | bool) or v is None:
        return v
    f = float(v)
    if math.isinf(f):
        return "inf" if f > 0 else "-inf"
    return f if math.isfinite(f) else None


def figure_value(v) -> float:
    """Inverse of :func:`plain_figure` (None is NaN)."""
    return math.nan if v is None else float(v)


# ------------------------------------------------------------------------- parent side

def _lookup(data: dict, dotted: str):
    node = data
    for part in dotted.split("."):
        node = node[part]
    return node


def base_params(point: Point, keys: tuple[str, ...]) -> dict[str, Any]:
    """The values a point has for each of the study's keys (scene or estimator)."""
    inputs = scene_inputs(point.scene)
    lab = scene_inputs(point.lab_scene) if point.lab_scene is not None else inputs
    spec = point.spec.to_dict()

    def value(k):
        section, _, rest = k.partition(".")
        if section == "estimator":
            return spec[rest]
        return _lookup(lab, rest) if section == "lab" else _lookup(inputs, k)

    return {k: value(k) for k in keys}


def build_tasks(plan: Plan, fidelities: tuple[str, ...]) -> list[Task]:
    """One task per (point, fidelity), the base design last unless it is a grid point."""
    settings = plan.study.settings
    tasks, seen = [], set()
    for fid in fidelities:
        for point in (*plan.points, plan.base_design):
            h = point_hash(point, fid, settings)
            if h not in seen:
                seen.add(h)
                tasks.append(Task(point, fid, h))
    return tasks


def point_payload(task: Task, settings: Settings) -> dict:
    """What :func:`compute_point` needs of a task: plain data, shipped to a worker."""
    lab = task.point.lab_scene
    return {"scene": scene_inputs(task.point.scene), "estimator": task.point.spec.to_dict(),
            "settings": settings.model_dump(mode="json"), "fidelity": task.fidelity,
            "lab": None if lab is None else scene_inputs(lab)}


def _read_cache(path: Path) -> dict | None:
    """A point's cached record, or None (computed again, and the entry rewritten) when
    it is absent, unreadable or not what :func:`compute_point` writes: a figure that is
    not a number, "inf", "-inf" or null, a note that is not text, another point's hash."""
    from validation.trade import FIGURES

    if not os.path.lexists(path):
        return None
    try:
        data = read_json(path)
    except DatasetError:
        return None
    if not isinstance(data, dict) or data.get("hash", path.stem) != path.stem:
        return None
    figures, note = data.get("figures"), data.get("note", "")
    if not isinstance(figures, dict) or not isinstance(note, str) or \
            not all(k in figures and _is_figure(figures[k]) for k in FIGURES):
        return None
    return data


def _is_figure(v) -> bool:
    """A figure as :func:`plain_figure` writes it: a finite number, "inf", "-inf" or None."""
    if v is None or isinstance(v, str):
        return v in (None, "inf", "-inf")
    return isinstance(v, int | float) and math.isfinite(v)


@contextlib.contextmanager
def cluster_client(workers: int, scheduler: str | None) -> Iterator[Any]:
    """A ``distributed.Client``: on ``scheduler``, or on a new local cluster of processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"--scheduler: cannot reach {scheduler} ({exc})") from exc
        with client:
            yield client
        return
    import dask

    with dask.config.set(local_worker_config()), warnings.catch_warnings():
        # the scheduler's HTTP server (health, metrics: no dashboard) takes port 8787 or,
        # where another cluster has it, any other, with a warning on the user's terminal
        warnings.filterwarnings("ignore", message="Port .* is already in use")
        try:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.CRITICAL,
                                   env=THREAD_ENV)
        except (RuntimeError, OSError) as exc:  # no temporary directory, process, port
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise ClusterError(f"--workers: cannot start {workers} local Dask worker(s) "
                               f"({reason})") from exc
        with cluster, Client(cluster) as client:
            yield client


def local_worker_config() -> dict[str, Any]:
    """What the local workers change in Dask's defaults (docs/benchmarks.md, "Dask
    workers"): no ``MALLOC_TRIM_THRESHOLD_`` (the nanny sets 64 KiB, so that glibc hands
    memory back at nearly every free: a render in a worker took 1.7-2x the time it takes
    in a plain process) and no statistical profiler (it samples every worker thread's
    stack every 10 ms)."""
    import dask
    import distributed  # noqa: F401 - registers the distributed.* defaults

    env = dict(dask.config.get("distributed.nanny.pre-spawn-environ", default={}))
    env.pop("MALLOC_TRIM_THRESHOLD_", None)
    return {"distributed.nanny.pre-spawn-environ": env,
            "distributed.worker.profile.enabled": False}


def run_trade(study_path: Path | str, out: Path, *, fidelities: tuple[str, ...] = ("analytic",),
              workers: int = 2, scheduler: str | None = None,
              on_start: Callable[[int, int], None] | None = None,
              on_done: Callable[[str, bool], None] | None = None) -> TradeRun:
    """Plan, compute what is not cached, write results.csv / .parquet, the study, the report.

    Parameters
    ----------
    fidelities : "analytic" and / or "render"
    workers : local worker processes (ignored with ``scheduler``)
    on_start : called with (tasks in the study, tasks already cached) before the work
    on_done : called with (hash, succeeded) as each point finishes
    """
    from distributed import as_completed

    t0 = time.perf_counter()
    plan = plan_study(study_path)  # every point validated before anything is written
    guard_output_dir(out, "trade")
    settings = plan.study.settings
    tasks = build_tasks(plan, fidelities)
    cache = out / POINTS
    cache.mkdir(parents=True, exist_ok=True)
    records = {t.hash: r for t in tasks if (r := _read_cache(cache / f"{t.hash}.json"))}
    cached = tuple(records)
    todo = [t for t in tasks if t.hash not in records]
    if on_start:
        on_start(len(tasks), len(cached))
    computed, failed, n_workers = [], [], 0
    if todo:
        with cluster_client(workers, scheduler) as client:
            n_workers = len(client.scheduler_info().get("workers", {}))
            futures = {client.submit(compute_point, point_payload(t, settings),
                                     key=f"trade-{t.fidelity}-{t.hash[:24]}", pure=False): t
                       for t in todo}
            for fut in as_completed(futures):
                t = futures[fut]
                try:
                    result = fut.result()
                except Exception as exc:  # one point's failure is reported
                    failed.append((t.hash, f"{type(exc).__name__}: {exc}".splitlines()[0]))
                    if on_done:
                        on_done(t.hash, False)
                    continue
                record = {"hash": t.hash, "fidelity": t.fidelity, "params": t.point.params,
                          "role": t.point.role, **result}
                atomic_write_json(cache / f"{t.hash}.json", record)
                records[t.hash] = record
                computed.append(t.hash)
                if on_done:
                    on_done(t.hash, True)
    rows = tuple(_rows(plan, tasks, records, dict(failed)))
    write_results(out, plan.keys, rows)
    atomic_write_bytes(out / plan.source.name, plan.source.read_bytes())
    # the other fidelity's points, where an earlier run cached them: the report compares
    other = [t for t in build_tasks(plan, tuple(f for f in ("analytic", "render")
                                                if f not in fidelities))
             if (cache / f"{t.hash}.json").exists()]
    extra = tuple(_rows(plan, other, {t.hash: r for t in other
                                      if (r := _read_cache(cache / f"{t.hash}.json"))}))
    run = TradeRun(plan, rows, tuple(computed), cached, tuple(failed),
                   time.perf_counter() - t0, n_workers)
    from report.trade import build_report

    markdown, html = build_report(out, plan, rows + extra, computed=len(computed),
                                  cached=len(cached), failed=len(failed), wall_s=run.wall_s)
    atomic_write_bytes(out / "report.md", markdown.encode())
    atomic_write_bytes(out / "report.html", html.encode())
    return run


def _rows(plan: Plan, tasks: list[Task], records: dict[str, dict],
          failed: dict[str, str] | None = None) -> Iterator[dict]:
    from validation.trade import FIGURES

    base_hashes = {point_hash(plan.base_design, f, plan.study.settings)
                   for f in ("analytic", "render")}
    for t in tasks:
        record = records.get(t.hash)
        is_base = t.hash in base_hashes
        role = "base design" if t.point.role != "grid" else (
            "grid, base design" if is_base else "grid")
        row = {"point": t.point.index + 1, "role": role, "fidelity": t.fidelity,
               "hash": t.hash[:16], **base_params(t.point, plan.keys)}
        figures = record["figures"] if record else {}
        row |= {k: figure_value(figures.get(k)) for k in FIGURES}
        reason = (failed or {}).get(t.hash, "failed in an earlier run")
        row["error"] = "" if record else f"{reason} (not cached; rerun to retry)"
        row["note"] = record.get("note", "") if record else ""
        yield row


def _cell(v) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    return str(v)


def write_results(out: Path, keys: tuple[str, ...], rows: tuple[dict, ...]) -> None:
    """``results.csv`` (full-precision floats) and ``results.parquet``, atomically."""
    import csv

    from validation.trade import FIGURES

    columns = [*META_COLUMNS, *keys, *FIGURES, "error", "note"]
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in columns])
    atomic_write_bytes(out / RESULTS, text.getvalue().encode())
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - pyarrow is a dependency
        return
    data = {}
    for c in columns:
        values = [row[c] for row in rows]
        kinds = {type(v) for v in values}
        mixed = len(kinds - {int, float}) > 0 and len(kinds) > 1
        data[c] = [str(v) for v in values] if mixed else values
    from sunstrip import __version__
    from sunstrip.datasets.conventions import with_cf_metadata

    table = with_cf_metadata(pa.table(data), f"sunstrip trade: {out.name}", "sunstrip trade",
                             sunstrip_version=__version__)
    buf = pa.BufferOutputStream()
    pq.write_table(table, buf)
    atomic_write_bytes(out / PARQUET, buf.getvalue().to_pybytes())
