"""The ``mission`` job: the sensor along its orbit, with the ground calibration applied.

For each step of the mission (``mission.step_s``) the orbit, the Sun and the attitude give
the Sun's stage angles in the head's frame and the Earth's limb against the disc
(:mod:`scenes.orbit`). What is rendered, through the same tracer as ``sunstrip render``:

- every step with the Sun in the field and whole: one tracer, the steps' own (a, b);
- every step in the penumbra, and the first eclipse's entry and exit again at
  ``mission.penumbra_step_s``: one tracer per step, its disc cut by the limb at that
  step's geometry (:func:`render.sun.occulted`); a tracer costs ~0.1 s, so only these
  transitions are rendered one by one, never the whole orbit on a grid;
- the calibration's field at beginning of life (a sweep of the scene's field).

Each strip is exposed (the scene's detector, ``mission.realizations``, seeds from
``mission.noise_seed``) and reduced by the calibration's reduction and tables, the same
calls ``sunstrip reduce`` makes. The end-of-life field (radiation ageing) is not here:
the ageing model (``detector/ageing.py``) is the hook, see docs/mission.md.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from centroid.estimators import NO_SUN, TRUNCATED
from detector.model import conversion
from detector.noise import expose_frames
from scenes.load import SceneError, replace, resolved_dict
from scenes.mission import Mission, load_mission
from scenes.orbit import (
    AU_KM,
    Occultation,
    contact_times,
    occultation,
    satellite_teme_km,
    stage_angles_rad,
    sun_teme_km,
    sun_track,
    to_head,
    visible_fraction,
)
from scenes.schema import Scene
from scenes.units import ARCSEC
from sunstrip import __version__
from sunstrip.datasets import DatasetError, atomic_write_json
from sunstrip.datasets.files import atomic_write_bytes
from sunstrip.datasets.run_dir import guard_output_dir, guard_outputs
from sunstrip.reduce_job import check_belongs, load_calibration
from validation.mission import bias_shift_arcsec, error_stats, penumbra_table

#: What ``mission --out`` holds.
OUTPUTS = ("summary.json", "series.csv", "penumbra.csv", "field.csv", "report.md",
           "error_series.png", "penumbra.png", "field.png")
#: Stage angles of the beginning-of-life field sweep.
FIELD_ANGLES = 121


class Timeline:
    """The geometry at times ``t_s`` (s after the epoch): stage angles, limb, fraction."""

    def __init__(self, scene: Scene, mission: Mission, t_s: np.ndarray):
        self.t_s = np.asarray(t_s, dtype=float)
        r, v = satellite_teme_km(mission, self.t_s)
        sun = sun_teme_km(mission, self.t_s)
        self.sun_km = sun
        head = to_head(mission, self.t_s, r, v, sun, sun - r)
        self.earth_head = to_head(mission, self.t_s, r, v, sun, -r)
        self.stage_rad, self.cross_rad = stage_angles_rad(head / np.linalg.norm(
            head, axis=1, keepdims=True))
        self.occ: Occultation = occultation(mission, r, sun)
        self.fraction = visible_fraction(self.occ.edge, self.occ.radius,
                                         scene.sun.limb_coefficients)
        half = np.deg2rad(scene.half_field_deg)
        self.in_field = (head[:, 2] > 0) & (np.abs(self.stage_rad) <= half) \
            & (np.abs(self.cross_rad) <= np.deg2rad(mission.max_cross_deg))


def _seed(mission: Mission, k: int) -> int:
    """Stream k's noise seed, from ``SeedSequence(noise_seed, spawn_key=(k,))``."""
    seq = np.random.SeedSequence(mission.noise_seed, spawn_key=(k,))
    return int(seq.generate_state(1, np.uint64)[0] >> 1)


def _render_whole(scene: Scene, a, b, say) -> np.ndarray:
    from render.sweep import render_batches

    out = np.empty((len(a), scene.ccd.n_pixels), np.float32)
    if not len(a):
        return out
    n_b = -(-len(a) // scene.render.batch_frames)
    for k, strips in render_batches(scene, a, cross_angle_rad=b):
        sl = slice(k * scene.render.batch_frames, (k + 1) * scene.render.batch_frames)
        out[sl] = strips
        if k % 10 == 0 or k == n_b - 1:
            say(f"rendered {min(sl.stop, len(a))}/{len(a)} steps with the whole Sun")
    return out


def _render_cut(scene: Scene, tl: Timeline, idx: np.ndarray, say, label: str) -> np.ndarray:
    """Strips of steps in the penumbra: one tracer per step, the disc cut by the limb."""
    from render.sun import earth_position, sun_frames
    from render.sweep import make_tracer

    out = np.zeros((len(idx), scene.ccd.n_pixels), np.float32)
    frames = sun_frames(tl.stage_rad[idx], tl.cross_rad[idx])
    where = earth_position(frames, tl.earth_head[idx])
    for row, k in enumerate(idx):
        if tl.fraction[k] <= 0:
            continue                                  # totality: no light
        centre = (tl.occ.edge[k] + tl.occ.radius[k]) * where[row]
        tracer = make_tracer(scene, (tuple(centre), float(tl.occ.radius[k])))
        out[row] = tracer.render(tl.stage_rad[k:k + 1], np.array([k]),
                                 tl.cross_rad[k:k + 1])[0]
        if row % 20 == 0:
            say(f"rendered {row + 1}/{len(idx)} {label} steps in the penumbra")
    return out


def _reduce(scene: Scene, cal, strips: np.ndarray, truth_rad: np.ndarray, seed: int,
            realizations: int) -> tuple[np.ndarray, np.ndarray]:
    """Exposed, reduced with the calibration: errors (n, K) arcsec (NaN: no angle), flags."""
    n = len(strips)
    if not n:
        return np.zeros((0, realizations)), np.zeros((0, realizations), np.uint8)
    conv = conversion(scene.detector, scene.ccd, scene.sun.wavelength_nm)
    dn, pix = expose_frames(strips, conv, noise_seed=seed, realizations=realizations)
    scale = scene.source_semidiameter_arcsec / (cal.meta.get("semidiameter_arcsec")
                                                or scene.source_semidiameter_arcsec)
    est = cal.reduction.for_disc(scale).positions(dn.astype(np.float32), pix)
    angle = cal(est)
    bad = (est.flag & ~np.uint8(TRUNCATED)) > 0           # all but "truncated" refuse
    return np.where(bad, np.nan, (angle - truth_rad[:, None]) / ARCSEC), est.flag


def _csv(path: Path, names: tuple[str, ...], columns) -> None:
    rows = np.column_stack([np.asarray(c, dtype=float) for c in columns])
    text = ",".join(names) + "\n" + "\n".join(",".join(f"{x:.9g}" for x in r) for r in rows)
    atomic_write_bytes(path, (text + "\n").encode())


def _transitions(contacts, step_s: float) -> list[tuple[str, float, float]]:
    """The first eclipse's entry (penumbra to umbra) and exit (umbra to penumbra), padded."""
    kinds = dict.fromkeys(("penumbra_entry", "umbra_entry", "umbra_exit", "penumbra_exit"))
    for kind, t in contacts:
        if kinds[kind] is None:
            kinds[kind] = t
    out = []
    for name, lo, hi in (("entry", "penumbra_entry", "umbra_entry"),
                         ("exit", "umbra_exit", "penumbra_exit")):
        if kinds[lo] is not None and kinds[hi] is not None and kinds[hi] > kinds[lo]:
            out.append((name, kinds[lo] - step_s, kinds[hi] + step_s))
    return out


def run_mission(scene_path: Path, out: Path, cal_path: Path, *, force: bool = False,
                say: Callable[[str], None] = print) -> dict:
    """Run the mission of ``scene_path``'s ``[mission]`` into ``out``; returns the summary.

    Raises
    ------
    SceneError, DatasetError
        One line: the scene's or the mission's key, the calibration, the output path.
    """
    t_start = time.monotonic()
    scene, mission = load_mission(scene_path)
    guard_output_dir(out, "mission")
    out.mkdir(parents=True, exist_ok=True)
    guard_outputs([out / name for name in OUTPUTS], inputs=[(cal_path, f"the calibration "
                                                              f"it reads ({cal_path})")])
    cal = load_calibration(cal_path)
    check_belongs(f"--cal: {cal_path}", {"n_pixels": cal.n_pixels} | {
        k: cal.meta.get(k) for k in ("pitch_um", "focal_length_mm", "source")},
        scene=scene, run=scene_path, source="exposed", force=force)
    t = np.arange(0.0, mission.duration_s + 1e-9, mission.step_s)
    try:
        mean_au = float(np.mean(np.linalg.norm(sun_teme_km(mission, t[::60]), axis=1))) / AU_KM
        scene = replace(scene, {"sun.distance_au": mean_au, "sun.date": None},
                        source=f"{scene_path}: sun.distance_au")
        tl = Timeline(scene, mission, t)
    except ValueError as exc:
        if isinstance(exc, SceneError):
            raise
        raise SceneError(f"{scene_path}: {exc}") from exc
    say(f"orbit: {len(t)} steps of {mission.step_s:g} s; the Sun in the field at "
        f"{int(tl.in_field.sum())}")

    track = sun_track(mission, t)

    def edge_of(times):
        r, _ = satellite_teme_km(mission, times)
        return occultation(mission, r, track(times)).edge

    contacts = contact_times(edge_of, t, tl.occ.edge)
    say(f"eclipses: {sum(k == 'umbra_entry' for k, _ in contacts)} umbra entries")
    whole = tl.in_field & (tl.fraction >= 1.0)
    cut = tl.in_field & (tl.fraction > 0) & (tl.fraction < 1.0)
    series_err = np.full((len(t), mission.realizations), np.nan)
    series_flag = np.full((len(t), mission.realizations), NO_SUN, np.uint8)
    iw, ic = np.flatnonzero(whole), np.flatnonzero(cut)
    strips = _render_whole(scene, tl.stage_rad[iw], tl.cross_rad[iw], say)
    series_err[iw], series_flag[iw] = _reduce(scene, cal, strips, tl.stage_rad[iw],
                                              _seed(mission, 0), mission.realizations)
    strips = _render_cut(scene, tl, ic, say, "orbit")
    series_err[ic], series_flag[ic] = _reduce(scene, cal, strips, tl.stage_rad[ic],
                                              _seed(mission, 1), mission.realizations)

    pen = {"t": [], "fraction": [], "error": [], "transition": []}
    for k, (name, lo, hi) in enumerate(_transitions(contacts, mission.penumbra_step_s)):
        tp = np.arange(lo, hi, mission.penumbra_step_s)
        tlp = Timeline(scene, mission, tp)
        idx = np.flatnonzero(tlp.in_field & (tlp.fraction > 0) & (tlp.fraction < 1))
        strips = _render_cut(scene, tlp, idx, say, name)
        err, _ = _reduce(scene, cal, strips, tlp.stage_rad[idx], _seed(mission, 2 + k),
                         mission.realizations)
        pen["t"].append(tp[idx])
        pen["fraction"].append(tlp.fraction[idx])
        pen["error"].append(err)
        pen["transition"].append(np.full(len(idx), k))
    pen = {key: np.concatenate(v) if v else np.zeros((0, mission.realizations)
                                                       if key == "error" else 0)
           for key, v in pen.items()}

    field_rad = np.deg2rad(np.linspace(-scene.half_field_deg, scene.half_field_deg,
                                       FIELD_ANGLES))
    strips = _render_whole(scene, field_rad, np.zeros_like(field_rad), say)
    field_err, _ = _reduce(scene, cal, strips, field_rad, _seed(mission, 9), 4)

    whole_stats = error_stats(series_err[iw])
    summary = {
        "sunstrip_version": __version__, "scene": scene.name,
        "epoch_utc": mission.epoch_utc.isoformat(), "steps": len(t),
        "step_s": mission.step_s, "sun_distance_au": scene.sun.distance_au,
        "in_field_steps": int(tl.in_field.sum()), "penumbra_steps": len(ic),
        "contacts_s": [{"kind": k, "t_s": v} for k, v in contacts],
        "whole_sun": whole_stats,
        "penumbra": {name: penumbra_table(pen["fraction"][pen["transition"] == k],
                                          pen["error"][pen["transition"] == k])
                     for k, name in enumerate(("entry", "exit"))},
        "field_bol": error_stats(field_err), "field_eol": None,
        "estimator": cal.reduction.spec.name,
        "wall_s": None, "mission": mission.model_dump(mode="json"),
        "scene_resolved": resolved_dict(scene)}
    shift = bias_shift_arcsec(pen["fraction"], pen["error"], whole_stats["mean_arcsec"])
    _csv(out / "series.csv", ("t_s", "stage_angle_deg", "cross_angle_deg", "visible_fraction",
                              "in_field", "error_arcsec", "flag"),
         (t, np.rad2deg(tl.stage_rad), np.rad2deg(tl.cross_rad), tl.fraction, tl.in_field,
          series_err[:, 0], series_flag[:, 0]))
    _csv(out / "penumbra.csv", ("transition", "t_s", "visible_fraction", "error_arcsec",
                                "bias_shift_arcsec"),
         (pen["transition"], pen["t"], pen["fraction"], pen["error"][:, 0], shift))
    _csv(out / "field.csv", ("stage_angle_deg", "error_rms_arcsec"),
         (np.rad2deg(field_rad), [error_stats(row)["rms_arcsec"] or np.nan
                                  for row in field_err]))
    from report.mission import mission_markdown

    text = mission_markdown(out, summary, t, tl.fraction, series_err, pen,
                            np.rad2deg(field_rad), field_err)
    atomic_write_bytes(out / "report.md", text.encode())
    summary["wall_s"] = time.monotonic() - t_start
    atomic_write_json(out / "summary.json", summary)
    say(f"wrote {out}/summary.json, report.md and figures in {summary['wall_s']:.0f} s")
    return summary


__all__ = ["DatasetError", "run_mission"]
