"""Irradiance to DN: photo-electrons, fixed pattern, noise, full well, gain, bias, ADC.

Pure numpy. Parameters come from :class:`scenes.schema.Detector`; randomness only from
``numpy.random.Generator`` objects built from explicit seeds (see :mod:`detector.noise`).

Signal chain for pixel i of a strip with pixel-averaged spectral irradiance E_i
(W m^-2 nm^-1)::

    mean electrons   m_i = k * PRNU_i * E_i + D_i
    electrons        e_i = m_i + shot + read          (shot: variance m_i; read: sigma_r)
    full well        e_i -> min(e_i, FW)              flag FULL_WELL
    DN               n_i = round(bias + e_i / g)      clipped to [0, 2^bits - 1], flags ADC_*

with k the photo-electrons per unit irradiance (:func:`electrons_per_irradiance`), D_i the
dark signal and g the gain (e-/DN). The whole chain is computed in DN: with the map
e -> bias + e / g being linear and increasing, clipping at FW in electrons is clipping at
bias + FW / g in DN.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from functools import lru_cache
from statistics import NormalDist

import numpy as np

from detector.cti import CtiModel
from scenes.schema import Ccd, Detector

PLANCK_J_S = 6.62607015e-34
LIGHT_M_S = 299792458.0

class PixelFlag(enum.IntFlag):
    """Bits of the detector's per-pixel flag (the estimates' are
    :class:`centroid.estimators.StripFlag`)."""

    FULL_WELL = 1     # the electrons reached the full well
    ADC_HIGH = 2      # the ADC clipped at 2^bits - 1
    ADC_LOW = 4       # the ADC clipped at 0
    NON_FINITE = 8    # the irradiance was not a finite number (set by expose)


FULL_WELL, ADC_HIGH, ADC_LOW, NON_FINITE = PixelFlag

#: How many rms a quoted fluctuation delta is, by ``paper_delta_reading``: 1 sigma; the
#: maximum fluctuation, 3 sigma (the paper compares its Delta with a measured 3 sigma);
#: a datasheet's peak to peak, which period datasheets put "four to six" times the rms.
DELTA_READINGS = {"sigma": 1.0, "three_sigma": 3.0, "peak_to_peak": 5.0}
#: The ADC's quantisation variance, DN^2 (a uniform error over one DN).
QUANTISATION_VAR_DN2 = 1.0 / 12.0


def delta_sigma(detector: Detector) -> float:
    """The relative rms fluctuation that ``paper_delta`` means under its reading."""
    return detector.paper_delta / DELTA_READINGS[detector.paper_delta_reading]


@lru_cache(maxsize=64)
def _median_extreme(n_pixels: int, statistic: str) -> float:
    """Median over sensors of max |z_i| or of max z_i - min z_i, z_i ~ N(0, 1) iid, i < n.

    Notes
    -----
    P(max |z| <= m) = (2 Phi(m) - 1)^n, so the median is Phi^-1((1 + 2^(-1/n)) / 2).
    The range R has P(R <= r) = n int phi(x) (Phi(x + r) - Phi(x))^(n - 1) dx, solved for
    1/2 by bisection (the integral on a 0.005 grid over +-9).
    """
    unit = NormalDist()
    if statistic == "max_deviation":
        return unit.inv_cdf((1.0 + 0.5 ** (1.0 / n_pixels)) / 2.0)
    x = np.arange(-9.0, 9.0, 0.005)
    cdf = np.frompyfunc(unit.cdf, 1, 1)
    phi_x = np.exp(-0.5 * x * x) / math.sqrt(2 * math.pi)
    big_phi_x = cdf(x).astype(np.float64)
    lo, hi = 0.0, 18.0
    for _ in range(50):
        r = 0.5 * (lo + hi)
        inner = np.clip(cdf(x + r).astype(np.float64) - big_phi_x, 0.0, 1.0)
        p = n_pixels * np.sum(phi_x * inner ** (n_pixels - 1)) * 0.005
        lo, hi = (r, hi) if p < 0.5 else (lo, r)
    return 0.5 * (lo + hi)


def prnu_sigma(detector: Detector, n_pixels: int) -> float:
    """The relative rms of the PRNU map that the quoted ``prnu_fraction`` means.

    Notes
    -----
    Datasheets quote PRNU as max |x - mean| / mean or as peak to peak over the array; a
    "typical" figure is read as the median sensor's: sigma = figure / m_n, with m_n the
    median of max |z| (2.83 for 150 pixels) or of the range (5.25 for 150 pixels) of n
    standard normal deviates (:func:`_median_extreme`).
    """
    if detector.prnu_reading == "sigma" or detector.prnu_fraction == 0:
        return detector.prnu_fraction
    return detector.prnu_fraction / _median_extreme(n_pixels, detector.prnu_reading)


def noise_floor_e(detector: Detector) -> float:
    """Signal-independent noise, e- rms: read noise and the ADC's quantisation."""
    return math.sqrt(detector.read_noise_e**2
                     + QUANTISATION_VAR_DN2 * detector.gain_e_per_dn**2)


def peak_snr(detector: Detector, peak_signal_e: float) -> float:
    """Signal to noise ratio of a pixel holding ``peak_signal_e`` photo-electrons.

    Notes
    -----
    SNR = S / sqrt(S + sigma_r^2 + g^2 / 12): shot, read and quantisation noise
    (the white-noise ``paper`` model is 1 / :func:`delta_sigma` by definition).
    """
    if detector.noise_model == "paper":
        return 1.0 / delta_sigma(detector)
    return peak_signal_e / math.sqrt(peak_signal_e + noise_floor_e(detector) ** 2)


def signal_for_snr_e(detector: Detector, snr: float) -> float:
    """The peak signal (e-) at which :func:`peak_snr` equals ``snr`` (physical model).

    Notes
    -----
    S^2 = snr^2 (S + f^2), f the noise floor: S = snr^2 / 2 + sqrt(snr^4 / 4 + snr^2 f^2).
    """
    f2 = noise_floor_e(detector) ** 2
    return snr**2 / 2 + math.sqrt(snr**4 / 4 + snr**2 * f2)


def exposure_for_snr_ms(detector: Detector, ccd: Ccd, wavelength_nm: float,
                        peak_irradiance: float, snr: float) -> float:
    """The exposure (ms) that puts ``snr`` in a pixel of ``peak_irradiance`` (W m^-2 nm^-1).

    Everything else of the detector is kept; the dark signal is left out of the balance.
    """
    per_ms = electrons_per_irradiance(detector, ccd, wavelength_nm) \
        / detector.exposure_time_ms * peak_irradiance
    return signal_for_snr_e(detector, snr) / per_ms


def electrons_per_irradiance(detector: Detector, ccd: Ccd, wavelength_nm: float) -> float:
    """Photo-electrons per exposure per unit pixel-averaged spectral irradiance.

    Returns
    -------
    float
        e- per (W m^-2 nm^-1).

    Notes
    -----
    k = E-to-power (band width x pixel area) x exposure x 10^-OD x QE / (h c / lambda).
    """
    area_m2 = ccd.pitch_um * 1e-6 * ccd.pixel_height_um * 1e-6
    photon_j = PLANCK_J_S * LIGHT_M_S / (wavelength_nm * 1e-9)
    return (detector.band_width_nm * area_m2 * detector.exposure_time_ms * 1e-3
            * 10.0 ** (-detector.attenuation_od) * detector.quantum_efficiency / photon_j)


@dataclass(frozen=True)
class FixedPattern:
    """One sensor instance: its pixel response and dark signal (fixed over a sweep).

    Attributes
    ----------
    prnu : (n_pixels,) relative response, unit mean in expectation
    dark_e : (n_pixels,) dark electrons per exposure
    """

    prnu: np.ndarray
    dark_e: np.ndarray


def prnu_structure(detector: Detector, n_pixels: int) -> np.ndarray | None:
    """The PRNU map's fixed structure, (n_pixels,) float64, or None (``"white"``).

    Notes
    -----
    With i = 0 .. n - 1 the pixel index, o_i = +1/2 for odd i and -1/2 for even i, and
    u_i = i / (n - 1) - 1/2 (-1/2 at the first pixel, +1/2 at the last), the structure is
    G_i = (1 + epsilon o_i) (1 + gamma u_i): epsilon = ``prnu_odd_even_fraction`` (the
    odd pixels' gain minus the even ones', over the mean) and gamma =
    ``prnu_gradient_fraction`` (the last pixel's minus the first's), each 0 unless
    ``prnu_pattern`` names it (:mod:`scenes.ccd_pattern`). Each factor has unit mean over
    an even number of pixels; their product's mean is 1 + epsilon gamma / (4 (n - 1)).
    """
    if detector.prnu_pattern == "white":
        return None
    i = np.arange(n_pixels, dtype=np.float64)
    odd_even = np.where(i % 2 == 1, 0.5, -0.5)
    ramp = i / max(n_pixels - 1, 1) - 0.5
    return (1.0 + detector.prnu_odd_even_fraction * odd_even) \
        * (1.0 + detector.prnu_gradient_fraction * ramp)


def fixed_pattern(detector: Detector, n_pixels: int, channel: int = 0) -> FixedPattern:
    """Draw the sensor's PRNU and dark-signal maps from ``detector.sensor_seed``.

    Notes
    -----
    PRNU_i = G_i max(0, 1 + s_p z_i) and D_i = I_d t max(0, 1 + s_d z'_i), s_p from
    :func:`prnu_sigma`, G_i the fixed structure of :func:`prnu_structure` (1 for
    ``prnu_pattern = "white"``, the default: then the map is exactly what it was before
    the structure existed), z, z' standard normal from
    ``SeedSequence(sensor_seed, (3,))``. The PRNU draws come first, so changing the dark
    parameters leaves the PRNU map as it was, and the structure draws nothing. A two-axis
    head's y channel (``channel = 1``) is another CCD of the same type (the same
    structure): ``SeedSequence(sensor_seed, (3, 1))``.
    """
    key = (3, channel) if channel else (3,)
    rng = np.random.default_rng(np.random.SeedSequence(detector.sensor_seed, spawn_key=key))
    sigma = prnu_sigma(detector, n_pixels)
    prnu = np.clip(1.0 + sigma * rng.standard_normal(n_pixels), 0.0, None)
    structure = prnu_structure(detector, n_pixels)
    if structure is not None:
        prnu = prnu * structure
    mean_dark = detector.dark_current_e_per_s * detector.exposure_time_ms * 1e-3
    dark = mean_dark * np.clip(1.0 + detector.dark_nonuniformity_sigma
                               * rng.standard_normal(n_pixels), 0.0, None)
    return FixedPattern(prnu=prnu, dark_e=dark)


@dataclass(frozen=True)
class Conversion:
    """Per-sweep constants of the chain, in DN (float32 arrays per pixel).

    Attributes
    ----------
    response_dn : DN per unit irradiance, k PRNU_i / g
    dark_dn : D_i / g
    bias_dn, full_well_dn (bias + FW / g), max_dn (2^bits - 1), gain_e_per_dn
    read_var_dn2 : (sigma_r / g)^2
    paper_sigma : relative sigma of the paper's white noise, or None (physical model)
    poisson : exact Poisson shot noise instead of its Gaussian approximation
    cti : the readout's charge transfer (:mod:`detector.cti`), or None: a perfect one
        (radiation ageing sets it: :func:`detector.ageing.aged_conversion`)
    """

    response_dn: np.ndarray
    dark_dn: np.ndarray
    bias_dn: float
    full_well_dn: float
    max_dn: float
    gain_e_per_dn: float
    read_var_dn2: float
    paper_sigma: float | None
    poisson: bool
    cti: CtiModel | None = None


def conversion(detector: Detector, ccd: Ccd, wavelength_nm: float,
               pattern: FixedPattern | None = None, channel: int = 0) -> Conversion:
    """The chain's constants for one sensor instance (default: the detector's own pattern,
    of the x channel's CCD or, ``channel = 1``, of the y channel's)."""
    pattern = pattern or fixed_pattern(detector, ccd.n_pixels, channel)
    g = detector.gain_e_per_dn
    k = electrons_per_irradiance(detector, ccd, wavelength_nm)
    paper = delta_sigma(detector) if detector.noise_model == "paper" else None
    return Conversion(
        response_dn=(k * pattern.prnu / g).astype(np.float32),
        dark_dn=(pattern.dark_e / g).astype(np.float32),
        bias_dn=detector.bias_dn, full_well_dn=detector.bias_dn + detector.full_well_e / g,
        max_dn=float(2**detector.adc_bits - 1), gain_e_per_dn=g,
        read_var_dn2=(detector.read_noise_e / g) ** 2, paper_sigma=paper,
        poisson=detector.shot_noise == "poisson" and paper is None)


def signal_dn(irradiance: np.ndarray, conv: Conversion) -> np.ndarray:
    """Noise-free signal above bias (DN), (..., n_pixels) float32: (k PRNU E + D) / g."""
    return np.asarray(irradiance, np.float32) * conv.response_dn + conv.dark_dn


def noise_sigma_dn(signal: np.ndarray, conv: Conversion) -> np.ndarray:
    """Temporal noise sigma (DN) per pixel for the Gaussian draw, same shape as ``signal``.

    Notes
    -----
    Physical: sigma^2 = S / g + (sigma_r / g)^2 (shot variance S g e- = S / g DN^2, with S
    the signal in DN; in Poisson mode only the read term, the shot noise being drawn
    exactly). Paper: sigma = delta_sigma x max_i S_i, the same in every pixel of a strip.
    """
    if conv.paper_sigma is not None:
        peak = signal.max(axis=-1, keepdims=True)
        return np.broadcast_to(conv.paper_sigma * peak, signal.shape).astype(np.float32)
    shot = 0.0 if conv.poisson else signal / np.float32(conv.gain_e_per_dn)
    return np.sqrt(shot + np.float32(conv.read_var_dn2)).astype(np.float32)


def digitise(level_dn: np.ndarray, conv: Conversion, dn_out: np.ndarray,
             flags_out: np.ndarray) -> None:
    """Full well, quantisation and ADC clipping.

    Parameters
    ----------
    level_dn : float32 array
        bias + signal + noise + 1/2, in DN (the half LSB puts the ADC's decision levels
        between the integers: DN = floor(level + 1/2)); overwritten.
    conv : Conversion
    dn_out : integer array, same shape
        Receives the ADC output in [0, 2^bits - 1]; it never wraps.
    flags_out : integer array, same shape
        Receives FULL_WELL | ADC_HIGH | ADC_LOW bits.

    Notes
    -----
    Most blocks never reach a limit; one max and one min over the block detect that, and
    the output is then a plain truncating cast (floor, the level being >= 0).
    """
    well = np.float32(conv.full_well_dn + 0.5)
    top = np.float32(conv.max_dn + 1.0)
    if level_dn.max() < min(well, top) and level_dn.min() >= 0:
        np.copyto(dn_out, level_dn, casting="unsafe")
        flags_out[...] = 0
        return
    flags = (level_dn > well).astype(np.uint8) * np.uint8(FULL_WELL)
    np.minimum(level_dn, well, out=level_dn)
    flags |= (level_dn >= top).view(np.uint8) * np.uint8(ADC_HIGH)
    flags |= (level_dn < 0).view(np.uint8) * np.uint8(ADC_LOW)
    np.clip(level_dn, 0, np.float32(conv.max_dn + 0.5), out=level_dn)
    np.copyto(dn_out, level_dn, casting="unsafe")
    np.copyto(flags_out, flags, casting="unsafe")
