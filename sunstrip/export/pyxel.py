"""The Pyxel bundle: our detector as a Pyxel CCD, our optics' frames as its input photons.

Per CCD channel ``c`` (``x``, and ``y`` for a two-axis head) the bundle holds
``pyxel_c.yaml`` (a Pyxel configuration: ``exposure``, a 1 x N ``ccd_detector`` and a
``pipeline`` of Pyxel's own models), ``photons_c.npy`` (float64 (n_frames, N): the
noise-free photons per pixel per exposure reaching the CCD, frame ``f`` in row ``f``, the
cross angle outer and the stage angle inner), ``prnu_c.npy`` (1 x N: the sensor's PRNU map,
Pyxel's ``fixed_pattern_noise`` input), and ``frames.csv`` (frame, stage and cross angle in
degrees). ``load_image`` places the stack's row 0 at the CCD's row ``-f`` (its
``position: [-f, 0]``): frame ``f`` on the CCD (frame 0 as written).

Notes
-----
Photons: n_i = k E_i / QE, with k the photo-electrons per unit irradiance
(:func:`detector.model.electrons_per_irradiance`: band width, pixel area, exposure, ND
filter, QE, photon energy), so Pyxel's ``simple_conversion`` (binomial, QE) gives our mean
electrons k E_i before PRNU. The DN: Pyxel's ADC gives trunc((V - V_min)(2^b - 1) /
(V_max - V_min)); with V = e c + V_off (c Pyxel's ``charge_to_volt``, the amplifier's gain 1),
V_min = 0, V_max = g c (2^b - 1) and V_off = (bias + 1/2) g c it is floor(bias + e / g +
1/2), our ADC (g the conversion gain in e-/DN). c has no counterpart in our model (only
g = 1 / (c A) matters): :data:`VOLTS_PER_ELECTRON`.
"""

from __future__ import annotations

import io

import numpy as np

from detector.model import electrons_per_irradiance, fixed_pattern
from sunstrip.export.grid import Grid

VOLTS_PER_ELECTRON = 1e-6
"""Pyxel's ``charge_to_volt_conversion`` (V/e-): any value gives the same DN."""
ZERO_CELSIUS_K = 273.15


def photons(grid: Grid) -> np.ndarray:
    """Noise-free photons per pixel per exposure, (channel, n_frames, N) float64."""
    d, ccd = grid.detector, grid.scene.ccd
    per_irradiance = electrons_per_irradiance(d, ccd, grid.scene.sun.wavelength_nm) \
        / d.quantum_efficiency
    e = grid.irradiance.astype(np.float64)
    return e.reshape(len(grid.channels), -1, ccd.n_pixels) * per_irradiance


def pyxel_config(grid: Grid, channel: str, seed: int) -> dict:
    """The Pyxel configuration of one channel (YAML's content)."""
    d, ccd = grid.detector, grid.scene.ccd
    operating = grid.scene.model_copy(update={"detector": d}).operating_detector
    exposure_s = d.exposure_time_ms * 1e-3
    c = VOLTS_PER_ELECTRON
    full_scale = d.gain_e_per_dn * c * (2**d.adc_bits - 1)

    def model(name: str, func: str, **arguments) -> dict:
        out = {"name": name, "func": func, "enabled": True}
        return out | ({"arguments": arguments} if arguments else {})

    m = "pyxel.models."
    return {
        "exposure": {"readout": {"times": [exposure_s], "non_destructive": False},
                     "outputs": {"output_folder": "output"}},
        "ccd_detector": {
            "geometry": {"row": 1, "col": ccd.n_pixels, "pixel_vert_size": ccd.pixel_height_um,
                         "pixel_horz_size": ccd.pitch_um},
            "environment": {"temperature": grid.scene.thermal.temperature_c + ZERO_CELSIUS_K},
            "characteristics": {
                "quantum_efficiency": d.quantum_efficiency, "charge_to_volt": {"value": c},
                "pre_amplification": 1.0, "adc_voltage_range": [0.0, full_scale],
                "adc_bit_resolution": d.adc_bits, "full_well_capacity": d.full_well_e}},
        "pipeline": {
            "photon_collection": [
                model("load_image", m + "photon_collection.load_image",
                      image_file=f"photons_{channel}.npy", position=[0, 0],
                      time_scale=exposure_s),
                model("shot_noise", m + "photon_collection.shot_noise", type="poisson",
                      seed=seed)],
            "charge_generation": [
                model("photoelectrons", m + "charge_generation.simple_conversion",
                      binomial_sampling=True, seed=seed + 1),
                model("dark_current", m + "charge_generation.simple_dark_current",
                      dark_rate=operating.dark_current_e_per_s, seed=seed + 2)],
            "charge_collection": [
                model("simple_collection", m + "charge_collection.simple_collection"),
                model("prnu", m + "charge_collection.fixed_pattern_noise",
                      filename=f"prnu_{channel}.npy"),
                model("full_well", m + "charge_collection.simple_full_well")],
            "charge_measurement": [  # the offset after the measurement, which sets the signal
                model("simple_measurement", m + "charge_measurement.simple_measurement"),
                model("bias", m + "charge_measurement.dc_offset",
                      offset=(d.bias_dn + 0.5) * d.gain_e_per_dn * c),
                model("read_noise", m + "charge_measurement.output_node_noise",
                      std_deviation=d.read_noise_e * c, seed=seed + 3)],
            "readout_electronics": [
                model("amplifier", m + "readout_electronics.simple_amplifier"),
                model("adc", m + "readout_electronics.simple_adc", data_type="uint32")],
        },
    }


def bundle_files(grid: Grid, seed: int = 0) -> dict[str, bytes]:
    """Every file of the bundle, by name (bytes)."""
    import yaml

    out: dict[str, bytes] = {}
    counts = photons(grid)
    for i, channel in enumerate(grid.channels):
        config = pyxel_config(grid, channel, seed + 10 * i)
        text = (f"# Pyxel configuration of sunstrip's CCD, channel {channel} "
                f"(config hash {grid.record['config_hash'][:12]}); mapping: docs/datasets.md\n"
                + yaml.safe_dump(config, sort_keys=False))
        out[f"pyxel_{channel}.yaml"] = text.encode("ascii")
        out[f"photons_{channel}.npy"] = _npy(counts[i])
        prnu = fixed_pattern(grid.detector, grid.scene.ccd.n_pixels, i).prnu
        out[f"prnu_{channel}.npy"] = _npy(prnu[None, :])
    stage = np.tile(grid.stage_deg, len(grid.cross_deg))
    cross = np.repeat(grid.cross_deg, len(grid.stage_deg))
    out["frames.csv"] = ("frame,stage_angle_deg,cross_angle_deg\n" + "".join(
        f"{f},{s!r},{c!r}\n" for f, (s, c) in enumerate(zip(stage.tolist(), cross.tolist(),
                                                             strict=True)))).encode("ascii")
    return out


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, np.ascontiguousarray(array), allow_pickle=False)
    return buffer.getvalue()
