"""Wave optics in the image (render.diffraction) against independent references.

The line-spread function of the preset lens against hcipy's Fraunhofer propagation of a
pupil traced and phased independently (tests/render/wave_reference.py: an exact
meridional trace, the phase from optical path lengths), at three field angles; the
Sun's diffracted strip against a brute-force Huygens-Fresnel integration of the whole
disc, plane wave by plane wave; the LSF's centroid against the rays' mean landing.
"""

from __future__ import annotations

import numpy as np
import pytest

from render.diffraction import BINS_PER_PIXEL, PupilFan, convolve, line_spread
from render.lens import lens_geometry
from render.sun import sun_frames
from render.tracer import StripTracer
from scenes.load import load_scene, replace
from validation.wave_optics import fwhm, hcipy_lsf, huygens_strip, landing, trace

WAVELENGTH_MM = 700.875e-6


@pytest.fixture(scope="module")
def preset():
    scene = load_scene("feng1987_mono")
    return scene, StripTracer(scene)


@pytest.mark.parametrize("stage_deg", [-1.2, 0.0, 1.2])
def test_lsf_matches_hcipy(preset, stage_deg):
    """The preset lens's LSF within 1e-2 of its peak of hcipy's (observed: 2-4e-5)."""
    pytest.importorskip("hcipy")
    scene, tracer = preset
    geom, index = lens_geometry(scene), scene.operating_index_at(scene.sun.wavelength_nm)
    stage = np.deg2rad(stage_deg)
    wave = tracer.image
    kernel = wave.kernels(sun_frames(np.array([stage])))[0]
    m = np.arange(-240, 241)       # +-405 um: the core and forty side lobes each way
    theirs = hcipy_lsf(geom, index, stage, WAVELENGTH_MM, m * wave.step_mm)
    ours = kernel[len(kernel) // 2 + m]
    assert np.abs(ours / ours.max() - theirs).max() < 1e-2
    assert np.argmax(ours) == np.argmax(theirs) == 240
    # the width the report quotes: lambda f / D x 0.886 for a perfect slit, a little more
    width_um = fwhm(ours, wave.step_mm) * 1e3
    assert 0.886 * WAVELENGTH_MM / geom.aperture_mm * 93.6e3 < width_um < 8.0


@pytest.mark.parametrize("stage_deg", [-1.0, 0.0, 1.1])
def test_lsf_centroid_is_the_rays_mean_landing(preset, stage_deg):
    """The wave's centroid is the geometric image's (the moment theorem): the coma's
    shift of the mean landing from the chief ray, from the independent trace."""
    scene, tracer = preset
    geom, index = lens_geometry(scene), scene.operating_index_at(scene.sun.wavelength_nm)
    stage = np.deg2rad(stage_deg)
    wave = tracer.image
    kernel = wave.kernels(sun_frames(np.array([stage])))[0]
    t_mm = (np.arange(len(kernel)) - len(kernel) // 2) * wave.step_mm
    a = (np.arange(8192) + 0.5) / 8192 * geom.aperture_mm - geom.aperture_mm / 2
    p, d, _, w = trace(geom, index, stage, a)
    pc, dc, _, _ = trace(geom, index, stage, np.array([0.0]))
    coma_mm = np.average(landing(p, d), weights=w) - landing(pc, dc)[0]
    assert abs(coma_mm) > 1e-4 or stage_deg == 0.0     # the test can see a sign
    assert (kernel * t_mm).sum() / kernel.sum() == pytest.approx(coma_mm, abs=2e-5)


def test_sun_strip_matches_brute_force_huygens(preset):
    """The Sun's diffracted strip within 1e-3 of the peak of the brute-force integration:
    every direction of the disc its own plane wave through the exactly traced lens, its
    Huygens-Fresnel image summed in intensity, on the image and 12 pixels either side."""
    scene, tracer = preset
    geom, index = lens_geometry(scene), scene.operating_index_at(scene.sun.wavelength_nm)
    stages = np.deg2rad([0.0, 0.8])
    ours = tracer.render(stages, np.arange(2))
    geometric = StripTracer(replace(scene, {"render.diffraction": False})).render(
        stages, np.arange(2))
    for k, stage in enumerate(stages):
        centre = int(np.argmax(ours[k]))
        pixels = np.arange(centre - 21, centre + 21)
        brute = huygens_strip(scene, geom, index, stage, WAVELENGTH_MM, pixels,
                              n_psi=400, n_rays=384, step_mm=1.5e-3)
        peak = brute.max()
        assert np.abs(ours[k][pixels] - brute).max() < 1e-3 * peak
        # the check can tell: the geometric image misses the same reference by more
        assert np.abs(geometric[k][pixels] - brute).max() > 3e-3 * peak


def test_line_spread_of_a_perfect_slit_is_sinc_squared():
    """A perfect converging cylindrical wave through a uniform slit gives sinc^2 with its
    first zeros at lambda r / D (the Fraunhofer limit, closed form)."""
    r_mm, width_mm, lam = 90.0, 8.0, 6e-4
    xi = (np.arange(4001) + 0.5) / 4001 * width_mm - width_mm / 2
    q = np.stack([xi, np.zeros_like(xi), np.full_like(xi, r_mm)], 1)
    ref = np.zeros(3)
    d = (ref - q) / np.linalg.norm(ref - q, axis=1, keepdims=True)
    fan = PupilFan(xi_mm=xi, direction=d, power=np.ones_like(xi), reference_mm=ref,
                   plane_z_mm=r_mm)
    step, taps = 0.5e-3, 8192
    lsf = line_spread(fan, lam, step, np.array([1.0, 0.0, 0.0]), taps)
    t = (np.arange(taps) - taps // 2) * step
    u = np.pi * width_mm * np.sin(np.arctan(t / r_mm)) / lam
    expected = np.sinc(u / np.pi) ** 2
    near = np.abs(t) < 0.1
    assert lsf.sum() == pytest.approx(1.0, rel=1e-9)
    assert np.abs(lsf[near] / lsf.max() - expected[near]).max() < 2e-3


def test_convolve_is_the_linear_convolution():
    """The FFT convolution equals numpy's direct one, kernel centred on its middle tap."""
    rng = np.random.default_rng(np.random.SeedSequence(20))
    fine = rng.random((3, 50))
    kernels = rng.random((3, 16))
    got = convolve(fine, kernels)
    for f in range(3):
        full = np.convolve(fine[f], kernels[f])
        np.testing.assert_allclose(got[f], full[8: 8 + 50], rtol=1e-10, atol=1e-12)


def test_diffraction_conserves_the_power_and_switches_off(preset):
    """On the array the diffracted frame holds the geometric one's power, less what its
    tails carry off the ends; diffraction = false is the geometric image, bit for bit."""
    scene, tracer = preset
    angles = np.deg2rad([-0.6, 0.0, 0.4])
    wave = tracer.render(angles, np.arange(3))
    geometric = StripTracer(replace(scene, {"render.diffraction": False}))
    plain = geometric.render(angles, np.arange(3))
    assert np.allclose(wave.sum(1), plain.sum(1), rtol=2e-3)
    assert (wave.sum(1) < plain.sum(1)).all()
    old = StripTracer(replace(scene, {"render.diffraction": False}))
    assert np.array_equal(old.render(angles, np.arange(3)), plain)
    assert tracer.image.chief.n_bins == (scene.ccd.n_pixels + 16) * BINS_PER_PIXEL


def test_stochastic_with_diffraction_is_refused():
    scene = load_scene("feng1987_mono")
    with pytest.raises(ValueError, match=r"render\.diffraction"):
        replace(scene, {"render.integrator": "stochastic", "render.diffraction": True})
    geometric = replace(scene, {"render.integrator": "stochastic"})
    assert not geometric.render.diffracts


def test_a_diffracted_frame_does_not_depend_on_its_batch():
    """Bit-identical frames whatever batch they are rendered in (resume, workers)."""
    scene = replace(load_scene("feng1987_mono"), {"render.disc_steps": 64})
    angles = np.deg2rad(np.linspace(-1.1, 1.1, 7))
    tracer = StripTracer(scene)
    whole = tracer.render(angles, np.arange(7))
    parts = np.concatenate([tracer.render(angles[:2], np.arange(2)),
                            tracer.render(angles[2:], np.arange(2, 7))])
    alone = tracer.render(angles[4:5], np.arange(4, 5))
    assert np.array_equal(whole, parts) and np.array_equal(whole[4:5], alone)


def test_a_ccd_window_is_unfolded():
    """With a cover plate 0.5 mm above the CCD (rays cross inside it: the wave is taken
    above it, the CCD moved by t (1 - 1/n)) the diffracted image keeps the geometric
    one's power and body: its centroid above 10 % of the peak within 2e-3 px."""
    from centroid.estimators import threshold_centroid

    scene = replace(load_scene("feng1987_mono"), {"stray.ccd_window": True})
    angles = np.deg2rad([-0.7, 0.0, 0.9])
    wave = StripTracer(scene).render(angles, np.arange(3))
    rays = StripTracer(replace(scene, {"render.diffraction": False})).render(angles,
                                                                             np.arange(3))
    assert np.allclose(wave.sum(1), rays.sum(1), rtol=3e-3)
    a = threshold_centroid(wave, threshold_fraction=0.1).position_px
    b = threshold_centroid(rays, threshold_fraction=0.1).position_px
    assert np.abs(a - b).max() < 2e-3
