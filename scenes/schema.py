"""Typed, frozen, validated scene description: lens, CCD, Sun, stage sweep, render.

Units are part of every key name. Quantities that follow from others (the lens radius
from its focal length, the CCD distance at best focus, the Sun's angular size) are
resolved here as computed fields, so a dumped scene is the full resolved configuration.
"""

from __future__ import annotations

import datetime
import math
from functools import cached_property
from typing import Literal

import numpy as np
from pydantic import Field, computed_field, model_validator

from scenes import optics, sun, thermal
from scenes.ageing import Ageing
from scenes.assembly import Misalignment, Tolerances
from scenes.ccd_pattern import PrnuPattern
from scenes.conditions import Source, Thermal
from scenes.frozen import Frozen as _Frozen
from scenes.spectra import SUN_TEFF_K
from scenes.stray import Stray
from scenes.units import ARCSEC


class Lens(_Frozen):
    """Plano-convex cylindrical lens, curved face towards the Sun, cylinder axis along y."""

    glass: Literal["N-BK7"] = "N-BK7"
    focal_length_mm: float = Field(gt=0, le=10_000, description="effective focal length at "
                                   "design wavelength")
    design_wavelength_nm: float = Field(gt=200, lt=2500)
    aperture_mm: float = Field(gt=0, le=1000, description="full clear width across the "
                               "cylinder (x)")
    center_thickness_mm: float = Field(gt=0, le=1000)
    length_mm: float = Field(gt=0, le=10_000, description="extent along the cylinder axis (y)")
    segments: int = Field(ge=64, le=4096, description="mesh facets across the aperture")
    ext_index: float = Field(1.0, ge=1.0, lt=1.1, description="index of the surrounding medium")
    melt_index_offset: float = Field(0.0, ge=-0.01, le=0.01, description="the melt's n_d "
                                     "minus the catalogue's; R = f (n - 1) at the melt's n")
    glass_grade: Literal["N-BK7", "BK7G18"] = Field(
        "N-BK7", description="the melt's radiation grade: N-BK7, or SCHOTT's cerium-"
        "stabilised BK7G18 (only its darkening: the index stays N-BK7's, any offset goes "
        "in melt_index_offset; docs/ageing.md)")

    @computed_field
    @cached_property
    def design_index(self) -> float:
        """Glass index relative to the surrounding medium at the design wavelength."""
        return float(optics.glass_index(self.glass, self.design_wavelength_nm, self.ext_index,
                                        self.melt_index_offset))

    @computed_field
    @cached_property
    def radius_mm(self) -> float:
        """Radius of the curved face (mm): R = f (n - 1)."""
        return optics.plano_convex_radius_mm(self.focal_length_mm, self.design_index)

    @computed_field
    @cached_property
    def edge_thickness_mm(self) -> float:
        """Thickness at the aperture edge (mm): centre thickness minus the sag."""
        return self.center_thickness_mm - optics.sag_mm(self.radius_mm, self.aperture_mm / 2)

    @model_validator(mode="after")
    def _physical(self) -> Lens:
        if self.aperture_mm >= 2 * self.radius_mm:
            raise ValueError(f"lens.aperture_mm: {self.aperture_mm} mm does not fit a face of "
                             f"radius {self.radius_mm:.3f} mm (must be < 2R)")
        if self.edge_thickness_mm <= 0:
            sag = optics.sag_mm(self.radius_mm, self.aperture_mm / 2)
            raise ValueError(f"lens.center_thickness_mm: {self.center_thickness_mm} mm is not more "
                             f"than the face's sag {sag:.4f} mm at the aperture edge")
        return self

    def index_at(self, wavelength_nm: float) -> float:
        """Glass index relative to the surrounding medium at ``wavelength_nm``."""
        return float(optics.glass_index(self.glass, wavelength_nm, self.ext_index,
                                        self.melt_index_offset))


class Ccd(_Frozen):
    """Linear CCD: pixels along x, centred on the optical axis, pixel index rising with x."""

    n_pixels: int = Field(ge=8, le=100_000)
    pitch_um: float = Field(gt=0, le=1000)
    pixel_height_um: float = Field(gt=0, le=10_000, description="pixel size along the band (y)")
    channels: Literal["x", "xy"] = Field("x", description="x: one axis; xy: two orthogonal "
                                         "channels, identical lens + CCD each")
    focus: Literal["best", "paraxial"] = "best"
    focus_wavelength_nm: float | None = Field(None, gt=200, lt=2500, description="the "
                                              "wavelength the CCD is focused at")
    defocus_um: float = Field(0.0, ge=-5000, le=5000, description="added to the focus distance; "
                              "positive moves the CCD away from the lens")


class Sun(_Frozen):
    """The solar disc: size from distance, limb darkening, monochrome irradiance."""

    distance_au: float | None = Field(None, ge=0.9, le=1.1, description="default 1 AU")
    date: datetime.date | None = Field(None, strict=False, description="sets the distance "
                                       "(a TOML date or YYYY-MM-DD; give one of the two)")
    limb_darkening: Literal["neckel_labs", "linear", "uniform"] = "neckel_labs"
    linear_u: float = Field(0.6, ge=0.0, le=1.0, description="coefficient of the linear law")
    wavelength_nm: float = Field(ge=401.97, le=1046.6)
    spectral_irradiance_1au_w_m2_nm: float = Field(gt=0, le=1000, description="at normal "
                                                   "incidence, 1 AU")
    sunspot_area_fraction: float = Field(0.0, ge=0, le=0.05, description="a dark spot, area "
                                         "as a fraction of the disc (0: none)")
    sunspot_offset: float = Field(0.5, ge=-0.95, le=0.95, description="the spot's centre, "
                                  "in disc radii along the measuring axis (+: towards "
                                  "higher pixels in the image)")

    @model_validator(mode="after")
    def _one_distance(self) -> Sun:
        if self.distance_au is not None and self.date is not None:
            raise ValueError("sun.date: give sun.distance_au or sun.date, not both")
        return self

    @computed_field
    @cached_property
    def au(self) -> float:
        """The Earth-Sun distance used (AU): ``distance_au``, from ``date``, or 1."""
        if self.date is not None:
            return sun.distance_au_on(self.date)
        return 1.0 if self.distance_au is None else self.distance_au

    @computed_field
    @cached_property
    def semidiameter_arcsec(self) -> float:
        """Angular semidiameter (arcsec) at the distance :attr:`au`."""
        return sun.semidiameter_rad(self.au) / sun.ARCSEC

    @computed_field
    @cached_property
    def limb_coefficients(self) -> tuple[float, ...]:
        """a_k of I(mu)/I(1) = sum_k a_k mu^k at ``wavelength_nm``."""
        return sun.limb_polynomial(self.limb_darkening, self.wavelength_nm, self.linear_u)

    @computed_field
    @cached_property
    def spectral_irradiance_w_m2_nm(self) -> float:
        """Irradiance at normal incidence at the distance :attr:`au` (inverse square)."""
        return self.spectral_irradiance_1au_w_m2_nm / self.au**2


class Spectrum(_Frozen):
    """What light is rendered: one wavelength (``sun.wavelength_nm``) or a band.

    A band is ``samples`` equal bins from ``start_nm`` to ``stop_nm``, weighted by the
    solar spectrum (a 5772 K blackbody: no package here ships a tabulated extraterrestrial
    spectrum) times the relative quantum efficiency of a front-illuminated silicon CCD
    (:func:`scenes.spectra.silicon_qe`).
    """

    kind: Literal["mono", "band"] = "mono"
    start_nm: float = Field(450.0, ge=401.97, le=1046.6)
    stop_nm: float = Field(1000.0, ge=401.97, le=1046.6)
    samples: int = Field(8, ge=1, le=64)

    @model_validator(mode="after")
    def _ordered(self) -> Spectrum:
        if self.stop_nm <= self.start_nm:
            raise ValueError(f"spectrum.stop_nm: {self.stop_nm} must exceed start_nm "
                             f"{self.start_nm}")
        return self


class Sweep(_Frozen):
    """Stage angles, evenly spaced from ``start_deg`` to ``stop_deg`` inclusive.

    Sign convention: the stage turns the sensor head by +angle about its +y axis
    (right hand), so the Sun appears at -angle about y in the head's frame and its
    band moves towards higher pixel index: x = +f tan(angle).
    """

    start_deg: float = Field(ge=-89, le=89)
    stop_deg: float = Field(ge=-89, le=89)
    count: int = Field(ge=1, le=10_000_000)
    cross_start_deg: float = Field(0.0, ge=-89, le=89, description="second stage axis")
    cross_stop_deg: float = Field(0.0, ge=-89, le=89)
    cross_count: int = Field(1, ge=1, le=100_000)

    def angles_rad(self) -> np.ndarray:
        """The first axis's stage angles (rad), float64, one per frame (all cross angles)."""
        return self.grid_rad()[0]

    def grid_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """(stage, cross) angles (rad) per frame: the cross angle outer, the stage inner.

        A single-axis sweep has ``cross_count = 1`` at 0 deg.
        """
        a = np.deg2rad(np.linspace(self.start_deg, self.stop_deg, self.count))
        b = np.deg2rad(np.linspace(self.cross_start_deg, self.cross_stop_deg, self.cross_count))
        return np.tile(a, len(b)), np.repeat(b, len(a))

    @property
    def n_frames(self) -> int:
        return self.count * self.cross_count


class Render(_Frozen):
    """How frames are integrated: the image's integrator and grid, the Monte Carlo budget.

    ``integrator = "deterministic"`` (the default) integrates the image-forming light
    (the Sun through both lens faces, and the CCD window if any) on a structured grid
    (:mod:`render.grid`): ``aperture_nodes`` Gauss-Legendre nodes across the aperture,
    ``chord_nodes`` Gauss nodes along each chord of the disc (a rule made for the
    limb-darkened radiance) and ``disc_steps`` steps across the disc along the measuring
    axis, ``aperture_nodes x chord_nodes x (disc_steps + 1)`` rays per frame; its frames
    carry no render noise. ``spp`` (light paths per frame / n_pixels) is the budget of
    whatever stays Monte Carlo: the stray-light programs always, and the image too with
    ``integrator = "stochastic"`` (the Sobol' light tracer, kept as a cross-check).
    ``seed`` seeds the Monte Carlo paths; the deterministic image does not use it.

    ``diffraction`` (default: on with the deterministic integrator) forms the image by
    wave optics (:mod:`render.diffraction`): the chief-ray image of the disc convolved
    with each frame's line-spread function, the lens's aberrations in its wave, at the
    render's wavelength (each sample's in a band). ``false`` gives the geometric image
    (rays alone), ``aperture_nodes`` rays across the aperture; the stochastic integrator
    is geometric only.
    """

    integrator: Literal["deterministic", "stochastic"] = "deterministic"
    diffraction: bool | None = Field(None, description="wave optics in the image (default: "
                                     "on with the deterministic integrator)")
    spp: int = Field(ge=1, le=1_000_000, description="Monte Carlo light paths per frame / "
                     "n_pixels (stray light; the image with the stochastic integrator)")
    seed: int = Field(0, ge=0, lt=2**63)
    batch_frames: int = Field(64, ge=1, le=100_000)
    aperture_nodes: int = Field(16, ge=1, le=256, description="Gauss-Legendre nodes across "
                                "the aperture (deterministic integrator)")
    chord_nodes: int = Field(2, ge=1, le=16, description="Gauss nodes along each chord of "
                             "the disc (deterministic integrator)")
    disc_steps: int = Field(256, ge=8, le=65_536, description="steps across the disc along "
                            "the measuring axis (deterministic integrator)")

    @model_validator(mode="after")
    def _wave_needs_grid(self) -> Render:
        if self.diffraction and self.integrator == "stochastic":
            raise ValueError("render.diffraction: needs integrator = 'deterministic' (the "
                             "stochastic integrator is geometric)")
        return self

    @property
    def diffracts(self) -> bool:
        """Whether the image is formed by wave optics (:mod:`render.diffraction`)."""
        return self.integrator == "deterministic" and self.diffraction is not False


class Detector(PrnuPattern):
    """The CCD's conversion of irradiance into DN: electrons, noise, full well, ADC.

    ``noise_model = "physical"``: shot noise (Gaussian with variance = mean, or exact
    Poisson) plus Gaussian read noise, in electrons. ``"paper"``: the paper's own
    specification, white Gaussian noise of sigma = ``paper_delta`` / d x the strip's peak
    output, d set by ``paper_delta_reading``: 1 (``"sigma"``), 3 (``"three_sigma"``: delta
    is the maximum fluctuation, the paper's own use) or 5 (``"peak_to_peak"``: a datasheet's
    peak-to-peak noise, four to six times the rms). The fixed pattern (PRNU, dark signal)
    and the full well and ADC apply in both.

    ``prnu_fraction`` is a datasheet's PRNU figure, read by ``prnu_reading``: the relative
    rms of the map (``"sigma"``), the median sensor's max |x - mean| / mean over the array
    (``"max_deviation"``) or its peak-to-peak range (``"peak_to_peak"``);
    :func:`detector.model.prnu_sigma` turns it into the map's rms; ``prnu_pattern`` adds
    structure to it (odd / even pixels, a gradient: :mod:`scenes.ccd_pattern`).
    """

    noise_model: Literal["physical", "paper"] = "physical"
    exposure_time_ms: float = Field(gt=0, le=1e6)
    band_width_nm: float = Field(gt=0, le=2000, description="in-band rate = rate at the "
                                 "render wavelength x this width")
    attenuation_od: float = Field(0.0, ge=0, le=15, description="neutral-density optical "
                                  "density in front of the CCD")
    quantum_efficiency: float = Field(gt=0, le=1, description="electrons per photon")
    prnu_fraction: float = Field(ge=0, le=0.5, description="the datasheet's PRNU figure")
    prnu_reading: Literal["sigma", "max_deviation", "peak_to_peak"] = "max_deviation"
    dark_current_e_per_s: float = Field(ge=0, le=1e9)
    dark_nonuniformity_sigma: float = Field(0.0, ge=0, le=1, description="relative rms DSNU")
    read_noise_e: float = Field(ge=0, le=1e6)
    full_well_e: float = Field(ge=1, le=1e9)
    gain_e_per_dn: float = Field(ge=1e-3, le=1e6, description="a CCD's conversion gain: "
                                 "0.1 to 1000 e-/DN in practice")
    bias_dn: float = Field(ge=0, le=1e6)
    adc_bits: int = Field(ge=4, le=24)
    shot_noise: Literal["gaussian", "poisson"] = "gaussian"
    paper_delta: float = Field(0.01, gt=0, lt=1, description="relative fluctuation")
    paper_delta_reading: Literal["sigma", "three_sigma", "peak_to_peak"] = "three_sigma"
    sensor_seed: int = Field(0, ge=0, lt=2**63, description="seed of the fixed pattern")

    @model_validator(mode="after")
    def _adc_fits(self) -> Detector:
        if self.bias_dn >= 2**self.adc_bits - 1:
            raise ValueError(f"detector.bias_dn: {self.bias_dn} DN does not fit a "
                             f"{self.adc_bits}-bit ADC (max {2**self.adc_bits - 1} DN)")
        return self


class Scene(_Frozen):
    """A complete, resolved scene."""

    name: str
    description: str = ""
    lens: Lens
    ccd: Ccd
    sun: Sun
    sweep: Sweep
    render: Render
    detector: Detector
    misalignment: Misalignment = Misalignment()
    spectrum: Spectrum = Spectrum()
    stray: Stray = Stray()
    source: Source = Source()
    thermal: Thermal = Thermal()
    tolerances: Tolerances = Tolerances()
    ageing: Ageing = Ageing()

    @computed_field
    @cached_property
    def ccd_distance_mm(self) -> float:
        """Flat lens face to CCD (mm): the focus rule at the focus wavelength, plus defocus.

        ``best``: least RMS blur of an on-axis fan by exact meridional tracing
        (:func:`scenes.optics.best_focus_distance_mm`); ``paraxial``: f' - t/n. The focus
        wavelength is ``ccd.focus_wavelength_nm``, by default the render wavelength.
        """
        n = self.lens.index_at(self.ccd.focus_wavelength_nm or self.sun.wavelength_nm)
        r, t = self.lens.radius_mm, self.lens.center_thickness_mm
        if self.ccd.focus == "best":
            d = optics.best_focus_distance_mm(r, t, self.lens.aperture_mm, n)
        else:
            d = optics.paraxial_back_focal_distance_mm(r / (n - 1), t, n)
        if self.stray.ccd_window:  # a plate of thickness t_w pushes the focus back
            n_w = self.lens.index_at(self.ccd.focus_wavelength_nm or self.sun.wavelength_nm)
            d += self.stray.window_thickness_mm * (1 - 1 / n_w)
        return d + self.ccd.defocus_um * 1e-3

    @computed_field
    @cached_property
    def pixel_angle_arcsec(self) -> float:
        """Angle one pixel subtends at the nominal focal length (arcsec): pitch / f."""
        return self.ccd.pitch_um * 1e-3 / self.lens.focal_length_mm / sun.ARCSEC

    @property
    def source_semidiameter_arcsec(self) -> float:
        """Angular radius of what the sensor looks at: the Sun's, or the collimator's."""
        if self.source.kind == "collimator":
            return self.source.diameter_arcsec / 2
        return self.sun.semidiameter_arcsec

    @property
    def source_disc(self) -> tuple[float, tuple[float, ...], float]:
        """(semidiameter (rad), a_k of I(mu)/I(1), irradiance at normal incidence) of the
        disc the sensor looks at: the Sun at its distance, or the collimator's."""
        src, s = self.source, self.sun
        if src.kind == "collimator":
            coeffs = {"uniform": (1.0,), "solar": s.limb_coefficients,
                      "polynomial": src.profile_coefficients}[src.profile]
            return src.diameter_arcsec / 2 * ARCSEC, coeffs, src.spectral_irradiance_w_m2_nm
        return sun.semidiameter_rad(s.au), s.limb_coefficients, s.spectral_irradiance_w_m2_nm

    @property
    def source_temperature_k(self) -> float:
        """Colour temperature of the source's spectrum (a band render's weights)."""
        if self.source.kind == "collimator" and self.source.lamp == "blackbody":
            return self.source.lamp_temperature_k
        return SUN_TEFF_K

    @property
    def lens_scale(self) -> float:
        """The lens's size relative to its build: 1 + alpha_glass dT."""
        return 1.0 + thermal.GLASS_CTE_PER_K[self.lens.glass] * self.thermal.delta_k

    @property
    def operating_ccd_distance_mm(self) -> float:
        """Flat lens face to CCD (mm) at the operating temperature: the housing's growth.

        The CCD was placed at :attr:`ccd_distance_mm` at the build temperature; the
        housing in between scales by 1 + alpha dT.
        """
        return self.ccd_distance_mm * self.thermal.housing_scale

    @property
    def operating_pitch_um(self) -> float:
        """Pixel pitch (um) at the operating temperature: the die's growth, 1 + alpha_Si dT
        (the renderer's binning; the calibration keeps the nominal ``ccd.pitch_um``)."""
        return self.ccd.pitch_um * self.thermal.die_scale

    def operating_index_at(self, wavelength_nm: float) -> float:
        """The glass's index relative to the medium around it, at the operating point.

        Notes
        -----
        n_rel = (n(lambda) + Delta n_abs(T) - Delta n_abs(T_ref)) / n_medium(lambda): the
        Sellmeier index plus ``lens.melt_index_offset`` (taken as absolute: the 2.7e-4 by
        which SCHOTT's air-referred index differs is absorbed into the design radius, cut
        for f at the design index; what changes between vacuum and the lab is kept
        exactly), Schott's dn/dT (:func:`scenes.thermal.delta_index_abs`) and the medium's
        index (:meth:`Source.medium_index`).
        """
        n = float(optics.glass_index(self.lens.glass, wavelength_nm,
                                     melt_offset=self.lens.melt_index_offset))
        th = self.thermal
        dn = (thermal.delta_index_abs(self.lens.glass, wavelength_nm, n, th.temperature_c)
              - thermal.delta_index_abs(self.lens.glass, wavelength_nm, n,
                                        th.reference_temperature_c))
        return float((n + dn) / self.source.medium_index(wavelength_nm))

    @property
    def operating_detector(self) -> Detector:
        """The detector at the operating temperature: dark current (and DSNU) scaled."""
        th = self.thermal
        if th.delta_k == 0:
            return self.detector
        ratio = float(thermal.dark_current_ratio(th.temperature_c, th.reference_temperature_c))
        return self.detector.model_copy(update={
            "dark_current_e_per_s": self.detector.dark_current_e_per_s * ratio})

    @property
    def half_field_deg(self) -> float:
        """Half the field of view (deg): atan(n p / 2 / f)."""
        return math.degrees(math.atan(self.ccd.n_pixels * self.ccd.pitch_um * 1e-3 / 2
                                      / self.lens.focal_length_mm))

    @property
    def lens_transmittance(self) -> float:
        """The lens's two faces at normal incidence, at the render wavelength."""
        return optics.normal_transmittance(self.lens.index_at(self.sun.wavelength_nm))

    @model_validator(mode="after")
    def _fits(self) -> Scene:
        if self.half_field_deg > 60:
            raise ValueError("ccd.n_pixels: the array spans more than +-60 deg of field")
        return self
