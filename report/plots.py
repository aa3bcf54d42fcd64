"""Validation figures built from arrays.

Every function builds its figure with :class:`matplotlib.figure.Figure` directly (never
``pyplot``), so it works headless and leaves no global state behind.
"""

from __future__ import annotations

import contextlib
import io
import os
import secrets
from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

__all__ = ["coupling_figure", "exposed_figure", "ptc_figure", "save_figure", "strips_figure"]

_DEFAULT_PROFILE_COUNT = 5
_PNG_DPI = 120


def style_axes(ax, xlabel: str | None = None, ylabel: str | None = None, title: str | None = None,
           legend: bool = False) -> None:
    """Labels, title, a light grid and (optionally) a small legend."""
    for value, setter in ((xlabel, ax.set_xlabel), (ylabel, ax.set_ylabel),
                          (title, ax.set_title)):
        if value is not None:
            setter(value)
    ax.grid(True, which="both" if ax.get_xscale() == "log" else "major", linewidth=0.3)
    if legend:
        ax.legend(fontsize="small")


def _default_profile_rows(n_rows: int) -> list[int]:
    """Return up to five row indices spread evenly from the first row to the last."""
    count = min(_DEFAULT_PROFILE_COUNT, n_rows)
    return sorted({int(i) for i in np.linspace(0, n_rows - 1, count).round()})


def _angle_extent(stage_angle_deg: np.ndarray) -> tuple[float, float]:
    """Return the (first, last) image edges in deg: row centres at the stage angles."""
    if stage_angle_deg.size == 1:
        half_step = 0.5
    else:
        half_step = 0.5 * (stage_angle_deg[-1] - stage_angle_deg[0]) / (stage_angle_deg.size - 1)
    return float(stage_angle_deg[0] - half_step), float(stage_angle_deg[-1] + half_step)


def _check_strips(irradiance: np.ndarray, stage_angle_deg: np.ndarray) -> None:
    """Raise ValueError unless the strip stack is 2-D with one stage angle per row."""
    if irradiance.ndim != 2 or 0 in irradiance.shape:
        raise ValueError(f"irradiance: expected a non-empty 2-D array, got {irradiance.shape}")
    if stage_angle_deg.shape != (irradiance.shape[0],):
        raise ValueError(
            f"stage_angle_deg: expected shape ({irradiance.shape[0]},), "
            f"got {stage_angle_deg.shape}"
        )


def _check_rows(rows: Sequence[int], n_rows: int) -> None:
    """Raise ValueError unless every profile row index lies in ``0..n_rows - 1``."""
    bad = [row for row in rows if not 0 <= row < n_rows]
    if bad:
        raise ValueError(f"profile_rows: out of range 0..{n_rows - 1}: {bad}")


def strips_figure(
    irradiance: np.ndarray,
    stage_angle_deg: np.ndarray,
    *,
    profile_rows: Sequence[int] | None = None,
    title: str = "",
    units: str = "W m^-2 nm^-1",
    quantity: str = "irradiance",
    angle_name: str = "stage angle",
) -> Figure:
    """Plot a strip stack as an image next to a few of its profiles.

    Left panel: the stack as an image, pixel index on x and stage angle on y, with a
    colorbar in ``units``; the Sun's band shows as a diagonal line. Right panel: irradiance
    versus pixel index for the rows in ``profile_rows``, labelled with their stage angles.

    Parameters
    ----------
    irradiance : numpy.ndarray
        Array of shape ``(n_rows, n_pixels)``: one row per stage angle, one column per CCD
        pixel, in ``units``.
    stage_angle_deg : numpy.ndarray
        Stage angle of each row in deg, shape ``(n_rows,)``, evenly spaced (the image
        assumes uniform rows).
    profile_rows : Sequence[int], optional
        Row indices to draw as profiles; by default five rows spread evenly over the sweep.
    title : str, optional
        Figure title; none when empty.
    units : str, optional
        Units of the values for the colorbar and profile axis labels.
    quantity : str, optional
        What the values are, for the profile axis ("irradiance", "output").
    angle_name : str, optional
        What the row angle is ("stage angle"; "cross angle" for a y channel).

    Returns
    -------
    matplotlib.figure.Figure
        The figure, with the image, its colorbar and the profile axes.

    Raises
    ------
    ValueError
        If the shapes disagree or a profile row is out of range.
    """
    irradiance = np.asarray(irradiance)
    stage_angle_deg = np.asarray(stage_angle_deg, dtype=np.float64)
    _check_strips(irradiance, stage_angle_deg)
    n_rows, n_pixels = irradiance.shape
    rows = _default_profile_rows(n_rows) if profile_rows is None else list(profile_rows)
    _check_rows(rows, n_rows)

    fig = Figure(figsize=(12.0, 4.8), layout="constrained")
    ax_image, ax_profiles = fig.subplots(1, 2, width_ratios=(1.0, 1.2))
    first_edge, last_edge = _angle_extent(stage_angle_deg)
    image = ax_image.imshow(
        irradiance,
        origin="lower",
        extent=(-0.5, n_pixels - 0.5, first_edge, last_edge),
        aspect="auto",
        interpolation="nearest",
    )
    fig.colorbar(image, ax=ax_image, label=units)
    ax_image.set_xlabel("pixel index")
    ax_image.set_ylabel(f"{angle_name} [deg]")
    ax_image.set_title("strip stack")

    pixel_index = np.arange(n_pixels)
    for row in rows:
        ax_profiles.plot(pixel_index, irradiance[row], label=f"{stage_angle_deg[row]:.2f} deg")
    ax_profiles.set_xlim(-0.5, n_pixels - 0.5)
    ax_profiles.set_xlabel("pixel index")
    ax_profiles.set_ylabel(f"{quantity} [{units}]")
    ax_profiles.set_title("profiles")
    if rows:
        ax_profiles.legend(title=angle_name, fontsize="small")
    if title:
        fig.suptitle(title)
    return fig


def exposed_figure(dn: np.ndarray, flags: np.ndarray, stage_angle_deg: np.ndarray, *,
                   title: str = "", angle_name: str = "stage angle") -> Figure:
    """The exposed frames (first realization) as a strip stack, with flagged pixels marked.

    Parameters
    ----------
    dn : (n_frames, n_pixels) ADC output in DN
    flags : (n_frames, n_pixels) saturation / clipping bits (non-zero is marked red)
    stage_angle_deg : (n_frames,) stage angles in deg (``angle_name``: what they are)
    """
    fig = strips_figure(np.asarray(dn, np.float64), stage_angle_deg, title=title, units="DN",
                        quantity="output", angle_name=angle_name)
    ax = fig.axes[0]
    rows, cols = np.nonzero(np.asarray(flags))
    if len(rows):
        angles = np.asarray(stage_angle_deg, np.float64)[rows]
        ax.plot(cols, angles, "s", color="red", markersize=1.5, label="flagged")
        ax.legend(loc="upper left", fontsize="small")
    return fig


def ptc_figure(mean_dn: np.ndarray, var_dn2: np.ndarray, used: np.ndarray, *,
               gain_e_per_dn: float, read_noise_e: float,
               configured_gain_e_per_dn: float | None = None,
               configured_read_noise_e: float | None = None, title: str = "") -> Figure:
    """Photon transfer curve: temporal variance (DN^2) against mean signal (DN), log-log.

    The fitted model V = S / g + (sigma_r / g)^2 + 1/12 is drawn through the levels used;
    levels left out (clipped at full well or the ADC) are hollow.
    """
    mean_dn, var_dn2, used = (np.asarray(x) for x in (mean_dn, var_dn2, used))
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    ax = fig.subplots()
    x = np.clip(mean_dn, 1e-2, None)
    ax.loglog(x[used], var_dn2[used], "o", label="flat-field pairs")
    if (~used).any():
        ax.loglog(x[~used], var_dn2[~used], "o", mfc="none", label="clipped (not fitted)")
    s = np.geomspace(max(x[used].min(), 1e-2), x.max(), 200)
    fit = s / gain_e_per_dn + (read_noise_e / gain_e_per_dn) ** 2 + 1 / 12
    ax.loglog(s, fit, "-", label=f"fit: g = {gain_e_per_dn:.3f} e-/DN, "
              f"read = {read_noise_e:.2f} e-")
    if configured_gain_e_per_dn and configured_read_noise_e is not None:
        ax.set_title(f"configured: g = {configured_gain_e_per_dn:g} e-/DN, "
                     f"read = {configured_read_noise_e:g} e-", fontsize="small")
    ax.set_xlabel("mean signal above bias [DN]")
    ax.set_ylabel("temporal variance [DN$^2$]")
    ax.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    return fig


def coupling_figure(coupling, *, title: str = "") -> Figure:
    """Cross-axis coupling of a two-axis head (a :class:`validation.two_axis.Coupling`).

    Left: how far each channel's reading moves with the other angle, against the angle it
    measures (one curve per other-angle value). Right: each angle's worst error over the
    other angle, after the one-axis and after the two-dimensional calibration.
    """
    c = coupling
    fig = Figure(figsize=(12.0, 4.6), layout="constrained")
    ax_shift, ax_err = fig.subplots(1, 2)
    step = max(1, len(c.cross_deg) // 6)
    for j in range(0, len(c.cross_deg), step):
        ax_shift.plot(c.stage_deg, c.shift_x[j], label=f"x channel, cross {c.cross_deg[j]:+.2f}")
    ax_shift.set_xlabel("stage angle [deg]")
    ax_shift.set_ylabel("x reading minus its value at cross 0 [arcsec]")
    ax_shift.set_title("coupling: x channel against the cross angle")
    ax_shift.legend(fontsize="x-small")
    for name, arr, style in (("1-D calibration", c.error_1d_x, "-"),
                             ("2-D calibration", c.error_2d_x, "--")):
        ax_err.plot(c.stage_deg, np.nanmax(np.abs(arr), axis=0), style, label=f"x: {name}")
    for name, arr, style in (("1-D calibration", c.error_1d_y, "-"),
                             ("2-D calibration", c.error_2d_y, "--")):
        ax_err.plot(c.cross_deg, np.nanmax(np.abs(arr), axis=1), style, label=f"y: {name}")
    ax_err.set_yscale("log")
    ax_err.set_xlabel("measured angle [deg]")
    ax_err.set_ylabel("worst error over the other angle [arcsec]")
    ax_err.set_title("after calibration (2-D: scored off its fitting points)")
    ax_err.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    return fig


def _atomic_write(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to a hidden temp file beside ``path``, fsync it, rename it onto ``path``."""
    directory, name = os.path.split(os.path.abspath(path))
    tmp = os.path.join(directory, f".{name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(exc, OSError) and exc.filename in (None, tmp):
            # a full disk names no file (or the hidden temporary): name the figure
            raise OSError(exc.errno, exc.strerror or str(exc), os.fspath(path)) from exc
        raise


def save_figure(fig: Figure, path: str | os.PathLike[str]) -> None:
    """Save ``fig`` as a PNG at 120 dpi, atomically.

    The image is rendered in memory first, so a rendering error never touches ``path``,
    and the file is replaced in one rename, so readers never see a partial PNG.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Figure to save.
    path : str or os.PathLike
        Target PNG file. Its directory must exist.

    Raises
    ------
    OSError
        If writing fails; ``path`` is left untouched and no temp file remains.
    """
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=_PNG_DPI)
    _atomic_write(path, buffer.getvalue())
