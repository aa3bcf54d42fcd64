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
from detector.ptc import flat_field_pairs, photon_transfer
from scenes.load import replace, scene_from_resolved
from sunstrip.dataset import DatasetError, atomic_write_json
from sunstrip.expose_job import load_exposed
from sunstrip.exr_read import read_channel
from sunstrip.render_job import FRAMES, IRRADIANCE_UNITS, load_dataset
from validation.plots import (
    coupling_figure,
    exposed_figure,
    ptc_figure,
    save_figure,
    strips_figure,
)
from validation.profile import centroid_px
from validation.two_axis import coupling_study

CENTRAL_DEG = 0.9
"""Half-width (deg) of the central field of the coupling check: the image stays whole."""


def summary(run_dir: Path) -> tuple[str, list[tuple[str, str]], list[Path]]:
    """The scene's name, the summary rows of a run directory and the figures written
    (``strips.png``; ``exposed.png`` too once exposed)."""
    manifest, frames = load_dataset(run_dir)
    angles = np.asarray(manifest["stage_angle_deg"])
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
        ("render wall time", f"{manifest['wall_time_s']:.2f} s ({manifest['variant']})"),
        ("versions", ", ".join(f"{k} {v}" for k, v in manifest["versions"].items())),
    ]
    written = []
    if "exposure" in manifest:
        rows += _exposure_rows(run_dir, manifest, angles, title=scene["name"])
        written.append(run_dir / "exposed.png")
    fig = strips_figure(frames, angles, title=f"{scene['name']}: irradiance strips",
                        units=IRRADIANCE_UNITS)
    save_figure(fig, run_dir / "strips.png")
    return scene["name"], rows, [run_dir / "strips.png", *written]


def _exposure_rows(run_dir: Path, manifest: dict, angles, title: str) -> list[tuple[str, str]]:
    _, dn, flags = load_exposed(run_dir)
    info = manifest["exposure"]
    det = info["detector"]
    first = np.asarray(dn[:, 0])
    save_figure(exposed_figure(first, flags[:, 0], angles,
                               title=f"{title}: exposed frames (realization 0)"),
                run_dir / "exposed.png")
    return [
        ("exposed", f"{dn.shape[0]} frames x {dn.shape[1]} realizations, noise seed "
                    f"{info['noise_seed']}, {det['noise_model']} noise"),
        ("DN range", f"{int(first.min())} .. {int(first.max())} ({det['adc_bits']}-bit ADC, "
                     f"bias {det['bias_dn']:g} DN, {det['gain_e_per_dn']:g} e-/DN)"),
        ("flagged pixels", f"{int(np.count_nonzero(flags))} of {dn.size}"),
        ("expose wall time", f"{info['wall_time_s']:.2f} s ({info['strips_per_s']:.3g} "
                             "strips/s)"),
    ]


@dataclass(frozen=True)
class PtcCheck:
    """The photon transfer check: table rows, the figure written, a note (or "")."""

    rows: list[tuple[str, str, str, str]]
    figure: Path
    note: str


def photon_transfer_check(run_dir: Path) -> PtcCheck:
    """Photon transfer curve of the dataset's detector (its exposure's, once exposed):
    gain and read noise recovered against configured; draws ``ptc.png``."""
    manifest, _ = load_dataset(run_dir)
    scene = scene_from_resolved(manifest["scene"])
    if "exposure" in manifest:
        scene = replace(scene, {f"detector.{k}": v for k, v in
                                manifest["exposure"]["detector"].items()})
    note = ""
    if scene.detector.noise_model != "physical":
        scene = replace(scene, {"detector.noise_model": "physical"})
        note = ("photon transfer: the detector's physical noise model is used (the "
                "dataset's is the paper's white noise)")
    det = scene.detector
    conv = conversion(det, scene.ccd, scene.sun.wavelength_nm)
    dn, flags = flat_field_pairs(det, scene.ccd, scene.sun.wavelength_nm, conv)
    r = photon_transfer(dn, flags, det.bias_dn)
    figure = run_dir / "ptc.png"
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


def coupling_check(run_dir: Path) -> tuple[dict[str, float], list[Path]]:
    """Worst cross-axis figures (arcsec) of a two-axis render over the grid and within
    :data:`CENTRAL_DEG`; writes ``coupling.json`` and ``coupling.png``."""
    manifest, frames_x = load_dataset(run_dir)
    scene = manifest["scene"]
    if scene["ccd"].get("channels") != "xy":
        raise DatasetError(f"{run_dir}: not a two-axis render (ccd.channels = \"xy\")")
    frames_y, _ = read_channel(run_dir / FRAMES, "irradiance_y")
    sweep = scene["sweep"]
    result = coupling_study(
        np.stack([np.asarray(frames_x), np.asarray(frames_y)], axis=1),
        np.deg2rad(np.asarray(manifest["stage_angle_deg"])),
        np.deg2rad(np.asarray(manifest["cross_angle_deg"])), count=sweep["count"],
        cross_count=sweep["cross_count"], pixel_angle_arcsec=scene["pixel_angle_arcsec"])
    names = ("shift_x", "shift_y", "error_1d_x", "error_1d_y", "error_2d_x", "error_2d_y")
    worst = {f"{n}_max_arcsec": result.worst(n) for n in names} | {
        f"{n}_max_within_{CENTRAL_DEG}deg_arcsec": result.worst(n, CENTRAL_DEG) for n in names}
    atomic_write_json(run_dir / "coupling.json", worst)
    save_figure(coupling_figure(result, title=f"{scene['name']}: cross-axis coupling"),
                run_dir / "coupling.png")
    return worst, [run_dir / "coupling.json", run_dir / "coupling.png"]
