"""The ``inspect`` and ``coupling`` jobs: a run directory's summary rows and figures, the
photon transfer check of its detector, the cross-axis coupling of a two-axis render.

Each returns plain data (rows of strings, numbers) and the files it wrote; the CLI only
prints them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from detector.model import conversion
from scenes.load import replace
from sunstrip.datasets import (
    Dataset,
    DatasetError,
    atomic_write_json,
    frame_pieces,
    guard_outputs,
)
from sunstrip.datasets.models import IRRADIANCE_UNITS
from validation.profile import centroid_px

_ANGLE_NAMES = {"x": "stage angle", "y": "cross angle"}

CENTRAL_DEG = 0.9
"""Half-width (deg) of the central field of the coupling check: the image stays whole."""


#: Every file inspect and coupling write into their figures' directory.
FIGURES = ("strips.png", "strips_y.png", "exposed.png", "exposed_y.png", "ptc.png",
           "coupling.json", "coupling.png")


def _figures_dir(run_dir: Path, out: Path | None) -> Path:
    """Where the figures go: ``out`` (made if needed; not into a dataset's own files, nor
    into another dataset: :func:`sunstrip.datasets.guard_outputs`) or the run directory
    itself."""
    if out is None:
        return Path(run_dir)
    guard_outputs([Path(out) / name for name in FIGURES], datasets=[run_dir],
                  creates_dirs=True)
    Path(out).mkdir(parents=True, exist_ok=True)
    return Path(out)


def summary(run_dir: Path, out: Path | None = None, *, figures: bool = True
            ) -> tuple[str, list[tuple[str, str]], list[Path]]:
    """The scene's name, the summary rows of a run directory and the figures written
    into ``out`` (default: the run directory) when ``figures``: ``strips.png``;
    ``exposed.png`` too once exposed; ``strips_y.png`` and ``exposed_y.png`` for a
    two-axis head's y channel. A two-axis grid is drawn as two slices: each channel
    against its own angle, the other angle nearest to 0. Nothing else is written, so a
    read-only dataset can be inspected into another directory."""
    with Dataset.open(run_dir, job="inspect") as ds:
        return _summary(ds, _figures_dir(run_dir, out) if figures else None)


def _summary(ds: Dataset, run_dir: Path | None
             ) -> tuple[str, list[tuple[str, str]], list[Path]]:
    m = ds.manifest
    manifest, all_frames = m.to_dict(), ds.frames()
    frames = _finite(all_frames["irradiance"])
    angles = np.asarray(m.stage_angle_deg)
    scene = manifest["scene"]
    pitch_mm = scene["ccd"]["pitch_um"] * 1e-3
    lit = frames.sum(1) > 0
    cen = np.full(len(frames), np.nan)
    cen[lit] = centroid_px(frames[lit])
    rows = [
        ("config hash", manifest["config_hash"][:16]),
        ("frames x pixels", f"{frames.shape[0]} x {frames.shape[1]}"),
        ("stage angles", f"{angles.min():+.4f} .. {angles.max():+.4f} deg"),
        ("samples per pixel", str(manifest["samples_per_pixel"])),
        ("seed", str(manifest["seed"])),
        ("peak irradiance", f"{frames.max():.4g} {IRRADIANCE_UNITS}"),
        ("band power (mean)", f"{(frames.sum(1) * pitch_mm).mean():.4g} {IRRADIANCE_UNITS} mm"),
        ("centroid range", f"{np.nanmin(cen):.3f} .. {np.nanmax(cen):.3f} px"),
        ("frames without light", str(int((~lit).sum()))),
        ("non-finite irradiance values", str(m.non_finite_pixels)),
        ("render wall time", f"{manifest['wall_time_s']:.2f} s ({manifest['variant']})"),
        ("versions", ", ".join(f"{k} {v}" for k, v in manifest["versions"].items())),
    ]
    channels = [("x", "", frames, angles, slice(None))]
    if scene["ccd"].get("channels") == "xy":  # the y channel: another CCD, the cross angle
        frames_y = _finite(all_frames["irradiance_y"])
        cross = np.asarray(m.cross_angle_deg)
        # a grid: each channel drawn along its own angle, the other one nearest to 0
        channels = [("x", "", frames, angles, _nearest_zero(cross)),
                    ("y", "_y", frames_y, cross, _nearest_zero(angles))]
        rows.append(("peak irradiance (y)", f"{frames_y.max():.4g} {IRRADIANCE_UNITS}"))
    written = []
    exposure = ds.exposure()
    if exposure is not None:
        info = exposure.record.to_dict()
        det = info["detector"]
        rows += [("exposed", f"{len(frames)} frames x {info['realizations']} realizations, "
                             f"noise seed {info['noise_seed']}, {det['noise_model']} noise")]
        if exposure.note:  # a store of the layout before: one line, read as the current
            rows.append(("note", exposure.note))
        for name, suffix, _, channel_angles, shown in channels:
            rows += _exposure_rows(exposure, run_dir, name, channel_angles, shown, det,
                                   len(channels) > 1, title=scene["name"])
            if run_dir is not None:
                written.append(run_dir / f"exposed{suffix}.png")
        rows.append(("expose wall time", f"{info['wall_time_s']:.2f} s "
                                         f"({info['strips_per_s']:.3g} strips/s)"))
    if run_dir is None:
        return scene["name"], rows, written
    from report.plots import save_figure, strips_figure  # matplotlib: figures only

    for name, suffix, channel_frames, channel_angles, shown in channels:
        label = f" ({name} channel)" if len(channels) > 1 else ""
        fig = strips_figure(channel_frames[shown], channel_angles[shown], units=IRRADIANCE_UNITS,
                            title=f"{scene['name']}: irradiance strips{label}",
                            angle_name=_ANGLE_NAMES[name])
        save_figure(fig, run_dir / f"strips{suffix}.png")
        written.insert(0, run_dir / f"strips{suffix}.png")
    return scene["name"], rows, sorted(written)


def _finite(frames: np.ndarray) -> np.ndarray:
    """The frames with non-finite values as 0 (for the summary's sums and figures)."""
    ok = np.isfinite(frames)
    return frames if ok.all() else np.where(ok, frames, np.float32(0))


def _nearest_zero(other_angle_deg: np.ndarray) -> np.ndarray:
    """Rows of a grid sweep whose other angle is the one nearest to 0 (a 1-D slice)."""
    nearest = other_angle_deg[np.argmin(np.abs(other_angle_deg))]
    return np.flatnonzero(other_angle_deg == nearest)


def _exposure_rows(exposure, run_dir: Path | None, channel: str, angles, shown, det: dict,
                   named: bool, *, title: str) -> list[tuple[str, str]]:
    suffix, label = ("_y" if channel == "y" else ""), (f" ({channel})" if named else "")
    r = exposure.record
    n, k = r.n_frames, r.realizations
    first = np.empty((n, r.n_pixels), r.dn_dtype)
    flags0, flagged = np.empty(first.shape, np.uint8), 0
    for f0, f1 in frame_pieces(n, k, r.chunk_frames):  # in pieces: bounded memory
        first[f0:f1] = exposure.read("dn" + suffix, f0, f1)[:, 0]
        piece = exposure.read("flags" + suffix, f0, f1)
        flags0[f0:f1] = piece[:, 0]
        flagged += int(np.count_nonzero(piece))
    if run_dir is not None:
        from report.plots import exposed_figure, save_figure

        save_figure(exposed_figure(first[shown], flags0[shown], angles[shown],
                                   angle_name=_ANGLE_NAMES[channel],
                                   title=f"{title}: exposed frames{label} (realization 0)"),
                    run_dir / f"exposed{suffix}.png")
    return [
        (f"DN range{label}", f"{int(first.min())} .. {int(first.max())} ({det['adc_bits']}-bit "
                             f"ADC, bias {det['bias_dn']:g} DN, {det['gain_e_per_dn']:g} e-/DN)"),
        (f"flagged pixels{label}", f"{flagged} of {n * k * r.n_pixels}"),
    ]


@dataclass(frozen=True)
class PtcCheck:
    """The photon transfer check: table rows, the figure written, a note (or "")."""

    rows: list[tuple[str, str, str, str]]
    figure: Path
    note: str


def photon_transfer_check(run_dir: Path, out: Path | None = None) -> PtcCheck:
    """Photon transfer curve of the dataset's detector (its exposure's, once exposed):
    gain and read noise recovered against configured; draws ``ptc.png`` into ``out``
    (default: the run directory)."""
    from detector.ptc import flat_field_pairs, photon_transfer  # --ptc alone needs them

    with Dataset.open(run_dir, job="inspect") as ds:
        scene = ds.manifest.resolved_scene
        exposure = ds.exposure()
        if exposure is not None:
            scene = replace(scene, {f"detector.{k}": v for k, v in
                                    exposure.record.detector.items()})
    note = ""
    if scene.detector.noise_model != "physical":
        scene = replace(scene, {"detector.noise_model": "physical"})
        note = ("photon transfer: the detector's physical noise model is used (the "
                "dataset's is the paper's white noise)")
    det = scene.detector
    conv = conversion(det, scene.ccd, scene.sun.wavelength_nm)
    dn, flags = flat_field_pairs(det, scene.ccd, scene.sun.wavelength_nm, conv)
    r = photon_transfer(dn, flags, det.bias_dn)
    from report.plots import ptc_figure, save_figure

    figure = _figures_dir(run_dir, out) / "ptc.png"
    save_figure(ptc_figure(r.mean_dn, r.var_dn2, r.used, gain_e_per_dn=r.gain_e_per_dn,
                           read_noise_e=r.read_noise_e,
                           configured_gain_e_per_dn=det.gain_e_per_dn,
                           configured_read_noise_e=det.read_noise_e,
                           title=f"{scene.name}: photon transfer curve"), figure)
    rows = [("gain (e-/DN)", f"{r.gain_e_per_dn:.4f} +- {r.gain_error_e_per_dn:.4f}",
             f"{det.gain_e_per_dn:g}", f"{100 * (r.gain_e_per_dn / det.gain_e_per_dn - 1):+.2f} %"),
            ("read noise (e-)", f"{r.read_noise_e:.3f} +- {r.read_noise_error_e:.3f}",
             f"{det.read_noise_e:g}",
             f"{100 * (r.read_noise_e / det.read_noise_e - 1):+.2f} %"
             if det.read_noise_e else "-")]
    return PtcCheck(rows, figure, note)


def coupling_check(run_dir: Path, out: Path | None = None
                   ) -> tuple[dict[str, float], list[Path]]:
    """Worst cross-axis figures (arcsec) of a two-axis render over the grid and within
    :data:`CENTRAL_DEG`; writes ``coupling.json`` and ``coupling.png`` into ``out``
    (default: the run directory)."""
    from validation.two_axis import MIN_GRID, coupling_study  # the coupling command alone

    with Dataset.open(run_dir, job="coupling") as ds:
        manifest = ds.manifest.to_dict()
        scene = manifest["scene"]
        if scene["ccd"].get("channels") != "xy":
            raise DatasetError(f"{run_dir}: not a two-axis render (ccd.channels = \"xy\")")
        frames = ds.frames()
    frames_x, frames_y = frames["irradiance"], frames["irradiance_y"]
    sweep = scene["sweep"]
    if min(sweep["count"], sweep["cross_count"]) < MIN_GRID:
        raise DatasetError(f"{run_dir}: a {sweep['count']} x {sweep['cross_count']} grid; the "
                           f"coupling check needs at least {MIN_GRID} x {MIN_GRID} "
                           "(a checkerboard half of the zero row and column calibrates)")
    result = coupling_study(
        np.stack([np.asarray(frames_x), np.asarray(frames_y)], axis=1),
        np.deg2rad(np.asarray(manifest["stage_angle_deg"])),
        np.deg2rad(np.asarray(manifest["cross_angle_deg"])), count=sweep["count"],
        cross_count=sweep["cross_count"], pixel_angle_arcsec=scene["pixel_angle_arcsec"])
    names = ("shift_x", "shift_y", "error_1d_x", "error_1d_y", "error_2d_x", "error_2d_y")
    worst = {f"{n}_max_arcsec": result.worst(n) for n in names} | {
        f"{n}_max_within_{CENTRAL_DEG}deg_arcsec": result.worst(n, CENTRAL_DEG) for n in names}
    where = _figures_dir(run_dir, out)
    atomic_write_json(where / "coupling.json", worst)
    from report.plots import coupling_figure, save_figure

    save_figure(coupling_figure(result, title=f"{scene['name']}: cross-axis coupling"),
                where / "coupling.png")
    return worst, [where / "coupling.json", where / "coupling.png"]
