"""The tolerance Monte Carlo's runner: render, calibrate and score drawn instruments.

Instrument j of :func:`validation.tolerance_mc.draw_instruments` gets its calibration
sweep (the scene's start and stop, ``cal_count`` angles) and its test sweep (``test_count``
angles between the calibration angles' first and last midpoints: the midpoints themselves
for ``cal_count - 1``), each rendered once per config hash through
:func:`sunstrip.reproduce_plan.cached_run` (``CACHE/tol<j>-calibration-<hash12>``). It is
scored, and scored again with the sensor of instrument (j + 1) mod n (the pick-freeze
sample), and its result is written to ``CACHE/tolerance-mc/<key>.json``, keyed by the
hash of everything that determines it: a rerun renders and computes nothing. Instruments
run in this process (one worker, no scheduler) or as one Dask task each; the result is the
same bit for bit either way.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from centroid.registry import EstimatorSpec
from scenes.load import config_hash, detector_hash, replace, scene_from_dict, scene_inputs
from scenes.schema import Scene
from sunstrip.datasets import DatasetError, atomic_write_json, read_json
from validation.tolerance_mc import (
    DEFAULT_SPEC,
    Instrument,
    InstrumentScore,
    ToleranceMonteCarlo,
    draw_instrument,
    partner_scene,
    score_instrument,
    tolerance_monte_carlo,
)

#: Bump when the scoring changes: every cached instrument result is computed again.
TOLERANCE_VERSION = 1
RESULTS = "tolerance-mc"
SCORE_FIELDS = ("max_error_arcsec", "three_sigma_arcsec", "max_error_untruncated_arcsec")


def sweep_scenes(scene: Scene, inst: Instrument, cal_count: int,
                 test_count: int) -> tuple[Scene, Scene]:
    """The instrument's calibration and test sweeps (the test one with render seed + 1,
    like ``reproduce``'s)."""
    if cal_count < 3 or test_count < 2:
        raise ValueError(f"cal_count {cal_count} (>= 3) / test_count {test_count} (>= 2)")
    sw = scene.sweep
    sc = inst.scene(scene)
    half = (sw.stop_deg - sw.start_deg) / (cal_count - 1) / 2
    one_axis = {"sweep.cross_count": 1, "sweep.cross_start_deg": 0.0,
                "sweep.cross_stop_deg": 0.0}
    cal = replace(sc, {"sweep.count": cal_count, **one_axis}, source="tolerance calibration")
    test = replace(sc, {"sweep.start_deg": sw.start_deg + half,
                        "sweep.stop_deg": sw.stop_deg - half, "sweep.count": test_count,
                        "render.seed": sc.render.seed + 1, **one_axis},
                   source="tolerance test")
    return cal, test


def instrument_key(cal: Scene, test: Scene, inst: Instrument, partner: Instrument, *,
                   realizations: int, spec: EstimatorSpec) -> str:
    """SHA-256 (hex) of everything that determines an instrument's two scores."""
    data = {"calibration": config_hash(cal), "test": config_hash(test),
            "detector": detector_hash(cal), "partner_sensor_seed": partner.sensor_seed,
            "noise_seeds": list(inst.noise_seeds),
            "partner_noise_seeds": list(partner.noise_seeds), "realizations": realizations,
            "estimator": spec.to_dict(), "version": TOLERANCE_VERSION}
    blob = json.dumps(data, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()


def _plain(score: InstrumentScore) -> dict:
    return {k: (v if math.isfinite(v := getattr(score, k)) else None) for k in SCORE_FIELDS}


def _score(d: dict) -> InstrumentScore:
    return InstrumentScore(*(math.nan if d[k] is None else float(d[k]) for k in SCORE_FIELDS))


def _read(sc: Scene, cache: Path, label: str) -> tuple[np.ndarray, np.ndarray, bool]:
    from sunstrip.datasets import Dataset, rendered_hash
    from sunstrip.reproduce_plan import cached_run, run_dir

    hit = rendered_hash(run_dir(sc, cache, label)) == config_hash(sc)
    with Dataset.open(cached_run(sc, cache, label)) as ds:
        frames = np.array(ds.frames()["irradiance"])
        angles = np.deg2rad(np.asarray(ds.manifest.stage_angle_deg, np.float64))
    return frames, angles, hit


def compute_instrument(payload: dict) -> dict:
    """Render (or read) instrument j's sweeps and score it twice; return its record.

    ``payload``: the base scene's inputs, ``index``, ``instruments`` (n), ``cal_count``,
    ``test_count``, ``realizations``, ``estimator`` and ``cache`` (a path).
    """
    t0 = time.perf_counter()
    scene = scene_from_dict(payload["scene"], source="tolerance Monte Carlo")
    spec = EstimatorSpec(**payload["estimator"])
    j, n = payload["index"], payload["instruments"]
    inst, partner = draw_instrument(scene, j), draw_instrument(scene, (j + 1) % n)
    cal, test = sweep_scenes(scene, inst, payload["cal_count"], payload["test_count"])
    cache = Path(payload["cache"])
    cal_irr, cal_rad, hit_cal = _read(cal, cache, f"tol{j}-calibration")
    test_irr, test_rad, hit_test = _read(test, cache, f"tol{j}-test")
    t1 = time.perf_counter()
    r = payload["realizations"]
    own = score_instrument(cal_irr, cal_rad, test_irr, test_rad, cal, realizations=r,
                           noise_seeds=inst.noise_seeds, spec=spec)
    other = score_instrument(cal_irr, cal_rad, test_irr, test_rad, partner_scene(cal, partner),
                             realizations=r, noise_seeds=partner.noise_seeds, spec=spec)
    t2 = time.perf_counter()
    return {"index": j, "updates": inst.updates, "z": list(inst.z),
            "score": _plain(own), "partner_score": _plain(other),
            "meta": {"render_s": round(t1 - t0, 3), "score_s": round(t2 - t1, 3),
                     "rendered": not (hit_cal and hit_test), "pid": os.getpid()}}


def worker_instrument(payload: dict) -> dict:
    """Dask task: :func:`compute_instrument` in a worker process (one render thread)."""
    from render.workers import init_worker
    from sunstrip.trade_job import THREAD_ENV

    for key, value in THREAD_ENV.items():
        os.environ.setdefault(key, value)
    init_worker()
    return compute_instrument(payload)


def _read_record(path: Path) -> dict | None:
    """A cached instrument result, or None (missing or damaged: computed again)."""
    try:
        data = read_json(path)
    except DatasetError:
        return None
    return data if isinstance(data, dict) and "score" in data else None


def _result_paths(scene: Scene, cache: Path, insts: tuple[Instrument, ...], base: dict,
                  spec: EstimatorSpec) -> list[Path]:
    """Where each instrument's result is cached (:func:`instrument_key`)."""
    paths = []
    for j, inst in enumerate(insts):
        cal, test = sweep_scenes(scene, inst, base["cal_count"], base["test_count"])
        key = instrument_key(cal, test, inst, insts[(j + 1) % len(insts)],
                             realizations=base["realizations"], spec=spec)
        paths.append(cache / RESULTS / f"{key}.json")
    return paths


def run_tolerance_monte_carlo(scene: Scene, cache: Path, *, instruments: int, cal_count: int,
                              test_count: int, realizations: int, workers: int = 1,
                              scheduler: str | None = None,
                              spec: EstimatorSpec = DEFAULT_SPEC,
                              progress: Callable[[int, int], None] | None = None
                              ) -> ToleranceMonteCarlo:
    """Draw, render, calibrate and score ``instruments`` instruments of ``scene``.

    Parameters
    ----------
    cache : renders and instrument results (``cache/tolerance-mc/<key>.json``)
    cal_count, test_count : angles of each instrument's calibration and test sweeps
    realizations : noisy exposures of each sweep
    workers, scheduler : one worker and no scheduler: in this process; otherwise one Dask
        task per instrument (:func:`sunstrip.trade_job.cluster_client`; a remote
        scheduler's workers must see ``cache``)
    progress : called with (instruments done, instruments) as each finishes

    Raises
    ------
    ValueError
        Fewer than 1 instrument or 2 realizations, fewer than 3 / 2 sweep angles.
    """
    if instruments < 1 or realizations < 2:
        raise ValueError(f"instruments {instruments} (>= 1) / realizations {realizations} "
                         "(>= 2: the random sigma needs two)")
    cache = Path(cache)
    insts = tuple(draw_instrument(scene, j) for j in range(instruments))
    base = {"scene": scene_inputs(scene), "instruments": instruments, "cal_count": cal_count,
            "test_count": test_count, "realizations": realizations,
            "estimator": spec.to_dict(), "cache": str(cache)}
    paths = _result_paths(scene, cache, insts, base, spec)
    (cache / RESULTS).mkdir(parents=True, exist_ok=True)
    records = {j: r for j, p in enumerate(paths) if (r := _read_record(p))}
    todo = [j for j in range(instruments) if j not in records]

    def finished(j: int, record: dict) -> None:
        atomic_write_json(paths[j], record)
        records[j] = _read_record(paths[j])  # as a rerun will read it
        if progress:
            progress(len(records), instruments)

    if todo and workers == 1 and not scheduler:
        for j in todo:
            finished(j, compute_instrument(base | {"index": j}))
    elif todo:
        from distributed import as_completed

        from sunstrip.trade_job import cluster_client

        with cluster_client(workers, scheduler) as client:
            futures = {client.submit(worker_instrument, base | {"index": j}, pure=False,
                                     key=f"tolerance-{paths[j].stem[:24]}"): j for j in todo}
            for fut in as_completed(futures):
                finished(futures[fut], fut.result())
    rows = [records[j] for j in range(instruments)]
    mc = tolerance_monte_carlo(insts, tuple(_score(r["score"]) for r in rows),
                               tuple(_score(r["partner_score"]) for r in rows),
                               estimator=spec.name)
    own_s = sum(r.get("meta", {}).get("render_s", 0.0) + r.get("meta", {}).get("score_s", 0.0)
                for r in rows)
    return dataclasses.replace(mc, compute_s=float(own_s))
