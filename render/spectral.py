"""Band renders: one strip tracer per wavelength sample, summed with the band's weights.

Each sample has its own N-BK7 index (Sellmeier), Neckel & Labs limb darkening and solar
irradiance (:mod:`scenes.spectra`); the lens and the CCD stay where the scene puts them
(the CCD focused at ``ccd.focus_wavelength_nm``, default the reference wavelength).
With the deterministic integrator each sample's image gets the scene's whole grid (its
errors are systematic, so sharing the grid would not average them away): a band frame
costs ``samples`` monochrome frames. What stays Monte Carlo (the stray light, or the
image with ``render.integrator = "stochastic"``) gets ``spp / samples`` paths per pixel
per sample (at least one) and its own seed, so it costs about what a monochrome frame
does.
"""

from __future__ import annotations

import numpy as np

from render.tracer import StripTracer
from scenes.load import replace
from scenes.schema import Scene
from scenes.spectra import band_samples


class BandTracer:
    """Renders band strips: E_eff = sum_k w_k E_k (W m^-2 nm^-1, equivalent at the
    reference wavelength, see :func:`scenes.spectra.band_samples`)."""

    def __init__(self, scene: Scene, spp: int | None = None, seed: int | None = None,
                 occultation: tuple | None = None):
        spec, sun = scene.spectrum, scene.sun
        lam, scale, weight = band_samples(spec.start_nm, spec.stop_nm, spec.samples,
                                          sun.wavelength_nm, scene.detector.band_width_nm,
                                          scene.source_temperature_k)
        self.wavelength_nm, self.weight = lam, weight
        focus = scene.ccd.focus_wavelength_nm or sun.wavelength_nm
        spp = spp or scene.render.spp
        seed = scene.render.seed if seed is None else seed
        per = max(1, spp // spec.samples)
        self.tracers = [StripTracer(replace(scene, {
            "sun.wavelength_nm": float(w), "ccd.focus_wavelength_nm": focus,
            **self._irradiance(scene, float(s))}, source="band sample"),
            spp=per, seed=seed + 7919 * (k + 1), occultation=occultation)
            for k, (w, s) in enumerate(zip(lam, scale, strict=True))]

    @staticmethod
    def _irradiance(scene: Scene, scale: float) -> dict:
        """The source's irradiance at a band sample: the reference's x its spectrum."""
        if scene.source.kind == "collimator":
            return {"source.spectral_irradiance_w_m2_nm":
                    scene.source.spectral_irradiance_w_m2_nm * scale}
        return {"sun.spectral_irradiance_1au_w_m2_nm":
                scene.sun.spectral_irradiance_1au_w_m2_nm * scale}

    def render(self, stage_angle_rad, frame_index, cross_angle_rad=0.0, channel: str = "x",
               earth_view=None):
        """Band strips (n, n_pixels) float32; the arguments as :meth:`StripTracer.render`."""
        total = None
        for w, tracer in zip(self.weight, self.tracers, strict=True):
            strips = tracer.render(stage_angle_rad, frame_index, cross_angle_rad, channel,
                                   earth_view)
            part = w * strips.astype(np.float64)
            total = part if total is None else total + part
        return total.astype(np.float32)
