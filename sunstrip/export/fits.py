"""The FITS export: one image HDU per channel and quantity, the record in headers and a
table, through astropy.

HDUs: the primary (no data; provenance and the detector's numbers as 8-character keys);
``DN_X`` (and ``DN_Y``), ``FLAGS_X``, ``IRRAD_X`` images, their axes in FITS order
(NAXIS1 pixel, NAXIS2 realization, NAXIS3 stage, NAXIS4 cross; the irradiance has no
realization axis) with a linear WCS in mm and degrees; ``STAGE`` and ``CROSS`` tables of
the exact truth angles; ``RECORD``, a table of (key, JSON value) rows holding the whole
exposure record and the render's scene, which a header's 68-character values cannot.
"""

from __future__ import annotations

import json

import numpy as np

from sunstrip.datasets.conventions import UNITS_CF
from sunstrip.export.grid import Grid, provenance

#: The detector's numbers in the primary header: FITS key, Detector field, comment.
DETECTOR_KEYS = (
    ("GAIN", "gain_e_per_dn", "conversion gain [e-/DN]"),
    ("BIAS", "bias_dn", "ADC offset [DN]"),
    ("RDNOISE", "read_noise_e", "read noise [e-]"),
    ("FULLWELL", "full_well_e", "full well [e-]"),
    ("ADCBITS", "adc_bits", "ADC resolution [bit]"),
    ("QE", "quantum_efficiency", "electrons per photon"),
    ("DARKCUR", "dark_current_e_per_s", "dark current at reference [e-/s]"),
    ("PRNU", "prnu_fraction", "datasheet PRNU figure"),
    ("ATTEN_OD", "attenuation_od", "neutral density [OD]"),
    ("BANDW", "band_width_nm", "band width [nm]"),
)


def _linear_axis(header, axis: int, values: np.ndarray, ctype: str, unit: str) -> None:
    """A linear WCS axis: value = CRVAL + CDELT (i - CRPIX), i from 1."""
    step = float(values[1] - values[0]) if len(values) > 1 else 1.0
    header[f"CTYPE{axis}"] = ctype
    header[f"CUNIT{axis}"] = unit
    header[f"CRPIX{axis}"] = 1.0
    header[f"CRVAL{axis}"] = float(values[0])
    header[f"CDELT{axis}"] = step


def _primary(grid: Grid, when_utc: str):
    from astropy.io import fits

    hdu = fits.PrimaryHDU()
    h = hdu.header
    cf = provenance(grid, "fits", when_utc)
    h["ORIGIN"] = ("sunstrip", "institution")
    h["TITLE"] = cf["title"]
    h["SOURCE"] = cf["source"]  # longer than 68 characters: CONTINUE cards
    h["REFERENC"] = cf["references"]
    h["DATE"] = (when_utc, "export time (UTC)")
    h["CONFHASH"] = grid.record["config_hash"]  # 64 characters: no room for a comment
    h["CHANNELS"] = (" ".join(grid.channels), "CCD channels")
    h["NREALIZ"] = (grid.record["realizations"], "noise realizations per frame")
    h["NOISESD"] = (grid.record["noise_seed"], "seed of the temporal noise")
    h["EXPTIME"] = (grid.detector.exposure_time_ms * 1e-3, "exposure time [s]")
    h["PITCH"] = (grid.scene.ccd.pitch_um, "pixel pitch [um]")
    h["PIXHEIGH"] = (grid.scene.ccd.pixel_height_um, "pixel height [um]")
    h["WAVELEN"] = (grid.scene.sun.wavelength_nm, "render wavelength [nm]")
    for key, field, comment in DETECTOR_KEYS:
        h[key] = (getattr(grid.detector, field), comment)
    for line in cf["history"].splitlines():
        h.add_history(line)
    return hdu


def _image(grid: Grid, data: np.ndarray, name: str, unit: str | None):
    from astropy.io import fits

    hdu = fits.ImageHDU(np.ascontiguousarray(data), name=name)
    h = hdu.header
    if unit:
        h["BUNIT"] = unit
    pixel_mm = grid.scene.ccd.pitch_um * 1e-3
    n = grid.scene.ccd.n_pixels
    _linear_axis(h, 1, np.array([-(n - 1) / 2, -(n - 1) / 2 + 1]) * pixel_mm, "PIXPOS", "mm")
    axes = [("STAGE", grid.stage_deg), ("CROSS", grid.cross_deg)]
    if data.ndim == 4:
        _linear_axis(h, 2, np.arange(data.shape[2], dtype=float), "REALIZ", "")
    for i, (ctype, values) in enumerate(axes, start=data.ndim - 1):
        _linear_axis(h, i, values, ctype, "deg")
    return hdu


def hdu_list(grid: Grid, when_utc: str):
    """The export as an ``astropy.io.fits.HDUList``."""
    from astropy.io import fits

    hdus = [_primary(grid, when_utc)]
    for i, c in enumerate(grid.channels):
        tag = c.upper()
        hdus += [_image(grid, grid.dn[i], f"DN_{tag}", UNITS_CF["dn"]),
                 _image(grid, grid.flags[i], f"FLAGS_{tag}", None),
                 _image(grid, grid.irradiance[i], f"IRRAD_{tag}", UNITS_CF["irradiance"])]
    for name, values in (("STAGE", grid.stage_deg), ("CROSS", grid.cross_deg)):
        hdus.append(fits.BinTableHDU.from_columns(
            [fits.Column(name="ANGLE", format="D", unit="deg", array=values)], name=name))
    rows = {f"exposure.{k}": v for k, v in grid.record.items()} | {
        "render.scene": grid.manifest.scene, "render.config_hash": grid.manifest.config_hash}
    keys = list(rows)
    values = [json.dumps(v, sort_keys=True) for v in rows.values()]
    width = max(map(len, values))
    hdus.append(fits.BinTableHDU.from_columns(
        [fits.Column(name="KEY", format=f"{max(map(len, keys))}A", array=keys),
         fits.Column(name="VALUE", format=f"{width}A", array=values)], name="RECORD"))
    return fits.HDUList(hdus)
