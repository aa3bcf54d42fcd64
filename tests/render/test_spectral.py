"""Band renders: N-BK7 dispersion moves the focus as f dn / (n - 1); the band's weights."""

import numpy as np
import pytest

from render.spectral import BandTracer
from render.tracer import StripTracer
from scenes.load import load_scene, replace
from scenes.optics import sellmeier_index
from scenes.spectra import band_samples, blackbody_relative, silicon_qe
from validation.profile import centroid_px


@pytest.fixture(scope="module")
def preset():
    return load_scene("feng1987_mono")


def test_dispersion_moves_the_focus_by_f_dn_over_n_minus_one(preset):
    small = replace(preset, {"lens.aperture_mm": 2.0})
    focus = {}
    for lam in (486.13, 656.27):
        sc = replace(small, {"sun.wavelength_nm": lam, "ccd.focus_wavelength_nm": 700.875})
        focus[lam] = StripTracer(sc, spp=1).focus_distance_mm()
    n_f, n_c = sellmeier_index(486.13), sellmeier_index(656.27)
    f = small.lens.focal_length_mm
    expected = f * (n_f - n_c) / ((n_f + n_c) / 2 - 1)
    assert focus[656.27] - focus[486.13] == pytest.approx(expected, rel=0.02)


def test_band_weights_follow_the_sun_and_the_ccd():
    lam, scale, weight = band_samples(450, 1000, 11, 700.0, 400.0)
    assert scale == pytest.approx(blackbody_relative(lam) / blackbody_relative(700.0))
    assert weight == pytest.approx(silicon_qe(lam) / silicon_qe(700.0) * lam / 700.0
                                   * 50.0 / 400.0)
    one = band_samples(500.0, 900.0, 1, 700.0, 400.0)
    assert one[0][0] == 700.0 and one[1][0] == pytest.approx(1.0) and \
        one[2][0] == pytest.approx(1.0)                 # one bin = the monochrome render


def test_band_render_keeps_the_centroid_and_adds_the_bands_power(preset):
    angles = np.deg2rad([-0.6, 0.1, 0.7])
    mono = StripTracer(preset).render(angles, np.arange(3))
    band_scene = replace(preset, {"spectrum.kind": "band", "spectrum.samples": 6})
    tracer = BandTracer(band_scene)
    band = tracer.render(angles, np.arange(3))
    assert centroid_px(band) == pytest.approx(centroid_px(mono), abs=0.02)
    _, scale, weight = band_samples(450, 1000, 6, 700.875, 400.0)
    expected = np.sum(weight * scale)      # same optics, Fresnel nearly constant over the band
    assert band.sum() / mono.sum() == pytest.approx(expected, rel=0.01)
    assert len(tracer.tracers) == 6
