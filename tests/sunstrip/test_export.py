"""CF conventions of the stores and tables, and `sunstrip export` (netCDF, FITS, Pyxel),
each read back with its own library."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import cf_units
import cf_xarray  # noqa: F401 - registers the .cf accessor
import numpy as np
import pyarrow.parquet as pq
import pytest
import xarray as xr
import yaml
from astropy.io import fits
from typer.testing import CliRunner

from detector.model import conversion, signal_dn
from sunstrip.cli import app
from sunstrip.datasets import Dataset, open_dataset
from sunstrip.expose_job import run_expose

runner = CliRunner()
_spec = importlib.util.spec_from_file_location("export_helpers",
                                               Path(__file__).with_name("conftest.py"))
helpers = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(helpers)
COUNT, CROSS, K = 11, 3, 2


def _ok(args) -> str:
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result.output


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A two-axis run (11 stage x 3 cross angles), exposed, reduced, and exported in
    every format."""
    root = tmp_path_factory.mktemp("export")
    scene = helpers.small_scene(COUNT, **{"sweep.cross_count": CROSS, "ccd.channels": "xy",
                                          "sweep.cross_start_deg": -0.5,
                                          "sweep.cross_stop_deg": 0.5})
    run = helpers.make_run(root / "run", scene)
    run_expose(run, realizations=K, noise_seed=3, workers=1)
    _ok(["reduce", run, "--out", root / "angles.csv"])
    _ok(["calibrate", run, "--out", root / "cal.json", "--segment-arcmin", "30"])
    for fmt in ("netcdf", "fits", "pyxel"):
        _ok(["export", run, "--format", fmt, "--out", root / f"out.{fmt}"])
    return root, run


def _store_dn(run: Path, name: str) -> np.ndarray:
    with Dataset.open(run) as ds:
        reader = ds.exposure()
        return reader.read(name, 0, reader.record.n_frames)


def _units_parse(ds: xr.Dataset) -> list[str]:
    names = [n for n in [*ds.data_vars, *ds.coords] if "units" in ds[n].attrs]
    for n in names:
        cf_units.Unit(ds[n].attrs["units"])  # raises on "deg", "DN"
    return names


def test_the_store_is_cf_and_round_trips_through_netcdf(made, tmp_path):
    _, run = made
    store = xr.open_zarr(run / "exposed.zarr")
    assert store.attrs["Conventions"] == "CF-1.10" and "references" in store.attrs
    assert {"dn", "dn_y", "stage_angle", "pixel_position_mm"} <= set(_units_parse(store))
    assert store["dn"].attrs["units"] == "count"
    store.to_netcdf(tmp_path / "store.nc", engine="h5netcdf")
    with xr.open_dataset(tmp_path / "store.nc", engine="h5netcdf") as back:
        np.testing.assert_array_equal(back["dn_y"].values, store["dn_y"].values)
        assert json.loads(back.attrs["detector"]) == json.loads(store.attrs["detector"])
    with open_dataset(run) as view:  # the run directory's view too
        view.to_netcdf(tmp_path / "view.nc", engine="h5netcdf")
    with xr.open_dataset(tmp_path / "view.nc", engine="h5netcdf") as back:
        assert back["irradiance"].attrs["units"] == "W m^-2 nm^-1"


def test_the_angle_table_carries_units_and_cf_attributes(made):
    root, _ = made
    schema = pq.read_schema(root / "angles.parquet")
    meta = {k.decode(): v.decode() for k, v in schema.metadata.items()}
    assert meta["Conventions"] == "CF-1.10" and meta["run"] == "run"
    for field in schema:
        cf_units.Unit(field.metadata[b"units"].decode())
    assert schema.field("truth_arcsec").metadata[b"units"] == b"arcsec"
    assert schema.field("stage_angle_deg").metadata[b"units"] == b"degree"


def test_no_metadata_holds_an_absolute_path(made):
    root, _ = made
    needle = str(root).encode()
    leaks = [p.relative_to(root).as_posix() for p in sorted(root.rglob("*"))
             if p.is_file() and needle in p.read_bytes()]
    assert not leaks


def test_netcdf_export_is_the_grid_with_a_channel_dimension(made):
    root, run = made
    with xr.open_dataset(root / "out.netcdf", engine="h5netcdf") as ds:
        assert ds["dn"].dims == ("channel", "cross", "stage", "realization", "pixel")
        assert ds["dn"].shape == (2, CROSS, COUNT, K, 150)
        assert list(ds["channel"].values) == ["x", "y"]
        np.testing.assert_allclose(ds["stage"].values, np.linspace(-1.2, 1.2, COUNT))
        np.testing.assert_allclose(ds["cross"].values, [-0.5, 0.0, 0.5])
        # frame f = c * COUNT + s: the store's frames, on the grid
        np.testing.assert_array_equal(ds["dn"].sel(channel="y").values,
                                      _store_dn(run, "dn_y").reshape(CROSS, COUNT, K, 150))
        assert set(_units_parse(ds)) >= {"dn", "irradiance", "stage", "cross",
                                         "pixel_position"}
        assert ds.cf.axes["X"] == ["pixel"]
        assert ds["pixel_position"].values[0] == pytest.approx(-149 / 2 * 0.027)
        assert ds.attrs["Conventions"] == "CF-1.10" and "sunstrip" in ds.attrs["source"]


def test_fits_export_reads_back_with_astropy(made):
    root, run = made
    with fits.open(root / "out.fits") as hdus:
        names = [h.name for h in hdus]
        assert names[1:] == ["DN_X", "FLAGS_X", "IRRAD_X", "DN_Y", "FLAGS_Y", "IRRAD_Y",
                             "STAGE", "CROSS", "RECORD"]
        dn = hdus["DN_X"]
        np.testing.assert_array_equal(dn.data,
                                      _store_dn(run, "dn").reshape(CROSS, COUNT, K, 150))
        h = dn.header
        assert h["BUNIT"] == "count" and h["CUNIT3"] == "deg" and h["CRVAL3"] == -1.2
        assert h["CRVAL4"] + 2 * h["CDELT4"] == pytest.approx(0.5)
        record = dict(zip(hdus["RECORD"].data["KEY"], hdus["RECORD"].data["VALUE"],
                          strict=True))
        primary = hdus[0].header
        assert json.loads(record["exposure.config_hash"]) == primary["CONFHASH"]
        assert primary["GAIN"] == json.loads(record["exposure.detector"])["gain_e_per_dn"]
        hdus.verify("exception")  # FITS's rules: keys, ASCII, card lengths


def test_pyxel_bundle_maps_the_detector_and_holds_photons(made):
    root, run = made
    bundle = root / "out.pyxel"
    with Dataset.open(run) as ds:
        scene, irradiance = ds.manifest.resolved_scene, ds.frames()["irradiance"]
        record = ds.exposure().record
        mean_dn = ds.exposure().read("dn", 0, record.n_frames).mean(axis=1)
    config = yaml.safe_load((bundle / "pyxel_x.yaml").read_text())
    d = scene.detector
    geometry = config["ccd_detector"]["geometry"]
    assert (geometry["row"], geometry["col"]) == (1, 150)
    assert geometry["pixel_horz_size"] == scene.ccd.pitch_um  # um, Pyxel's unit too
    ch = config["ccd_detector"]["characteristics"]
    assert ch["adc_bit_resolution"] == d.adc_bits and ch["full_well_capacity"] == d.full_well_e
    volts_per_dn = ch["adc_voltage_range"][1] / (2**d.adc_bits - 1)
    assert volts_per_dn / ch["charge_to_volt"]["value"] == pytest.approx(d.gain_e_per_dn)
    assert config["exposure"]["readout"]["times"] == [d.exposure_time_ms / 1e3]
    models = {m["name"]: m for group in config["pipeline"].values() for m in group}
    assert models["load_image"]["arguments"]["image_file"] == "photons_x.npy"
    photons = np.load(bundle / "photons_x.npy")
    prnu = np.load(bundle / "prnu_x.npy")
    assert photons.shape == (COUNT * CROSS, 150) and prnu.shape == (1, 150)
    # the photons through QE, PRNU and gain are the expose chain's mean signal ...
    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    electrons = photons * d.quantum_efficiency * prnu
    np.testing.assert_allclose(electrons / d.gain_e_per_dn + conv.dark_dn,
                               signal_dn(irradiance, conv), rtol=1e-5, atol=1e-4)
    # ... and the exposure's DN are that signal plus bias, within the noise
    noise = np.sqrt(electrons.max() / d.gain_e_per_dn**2 + 1) / np.sqrt(K)
    assert np.abs(mean_dn - d.bias_dn - signal_dn(irradiance, conv)).max() < 6 * noise
    frames = (bundle / "frames.csv").read_text().splitlines()
    assert frames[0] == "frame,stage_angle_deg,cross_angle_deg" and len(frames) == 34


@pytest.mark.skipif(importlib.util.find_spec("pyxel") is None,
                    reason="pyxel-sim is not installed (it needs numpy < 2)")
def test_pyxel_runs_the_bundle(made, monkeypatch):  # pragma: no cover - not in our venv
    import pyxel

    root, run = made
    monkeypatch.chdir(root / "out.pyxel")
    config = pyxel.load("pyxel_x.yaml")
    result = pyxel.run_mode(mode=config.running_mode, detector=config.detector,
                            pipeline=config.pipeline)
    image = np.asarray(result["bucket"]["image"]).squeeze()
    assert image.shape == (150,)
    assert abs(image.mean() - _store_dn(run, "dn")[0].mean()) < 1.0


@pytest.mark.parametrize(("args", "needle"), [
    (["export", "{root}/nowhere", "--format", "fits", "--out", "{root}/a.fits"], "nowhere"),
    (["export", "{root}/bare", "--format", "netcdf", "--out", "{root}/a.nc"], "not exposed"),
    (["export", "{run}", "--format", "fits", "--out", "{root}/out.fits"], "exists"),
    (["export", "{run}", "--format", "hdf4", "--out", "{root}/a.h4"], "--format"),
    (["export", "{run}", "--format", "fits", "--out", "{run}/a.fits"], "--out"),
])
def test_export_refusals_are_one_line(made, args, needle):
    root, run = made
    if not (root / "bare").exists():
        helpers.make_run(root / "bare", helpers.small_scene(5))
    result = runner.invoke(app, [a.format(root=root, run=run) for a in args])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in result.output
    assert not (root / "a.fits").exists() and not (run / "a.fits").exists()
