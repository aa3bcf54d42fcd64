"""Issue 23: exposed.zarr in CF's conventions. Schema 3 gives every dimension its
coordinate (indices, the pixel centre in mm), names without units, CF attributes that
cf-xarray finds; a store of schema 2 (stage_angle_deg, cross_angle_deg) is still read,
with the same numbers and a one-line note."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import cf_units
import cf_xarray  # noqa: F401 - registers the .cf accessor
import numpy as np
import pytest
import xarray as xr
import zarr
from typer.testing import CliRunner

from sunstrip import open_dataset
from sunstrip.cli import app
from sunstrip.datasets.conventions import pixel_position_mm
from sunstrip.datasets.exposure import CHECKSUMS
from sunstrip.expose_job import run_expose

runner = CliRunner()
N_FRAMES = 300


@pytest.fixture
def exposed(runs, tmp_path):
    """A fresh exposure (schema 3): 300 frames x 2 realizations x 150 pixels, one chunk."""
    out = runs.make_run(tmp_path / "run", runs.small_scene(N_FRAMES))
    run_expose(out, realizations=2, noise_seed=3, workers=1)
    return out


def _open_store(run: Path) -> xr.Dataset:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata")
        return xr.open_zarr(run / "exposed.zarr")


def to_schema_2(store: Path) -> None:
    """Rewrite a schema 3 store by hand in schema 2's layout, as the writer before wrote
    it: no index coordinates and no pixel positions, the angles named with their unit."""
    for name in ("frame", "realization", "pixel", "pixel_position_mm"):
        shutil.rmtree(store / name)
    for new, old in (("stage_angle", "stage_angle_deg"), ("cross_angle", "cross_angle_deg")):
        (store / new).rename(store / old)
        meta = json.loads((store / old / "zarr.json").read_text())
        meta["attributes"] = {"units": "degree", "long_name": meta["attributes"]["long_name"],
                              "_FillValue": "AAAAAAAA+H8="}
        (store / old / "zarr.json").write_text(json.dumps(meta))
    for name in ("dn", "flags"):
        meta = json.loads((store / name / "zarr.json").read_text())
        meta["attributes"]["coordinates"] = "cross_angle_deg stage_angle_deg"
        (store / name / "zarr.json").write_text(json.dumps(meta))
    root = json.loads((store / "zarr.json").read_text())
    attrs = root["attributes"]
    checks = json.loads(attrs[CHECKSUMS])
    checks["arrays"] = {{"stage_angle": "stage_angle_deg", "cross_angle": "cross_angle_deg"}
                        .get(k, k): v for k, v in checks["arrays"].items()
                        if k in ("dn", "flags", "stage_angle", "cross_angle")}
    units = {k: v for k, v in json.loads(attrs["units"]).items() if k in ("dn", "flags")}
    attrs.update(schema_version=2, units=json.dumps(units | {
        "stage_angle_deg": "degree", "cross_angle_deg": "degree"}, sort_keys=True),
                 checksums=json.dumps(checks))
    root.pop("consolidated_metadata")
    (store / "zarr.json").write_text(json.dumps(root))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Consolidated metadata")
        zarr.consolidate_metadata(store)


def test_a_fresh_store_gives_cf_xarray_its_axes_and_every_dimension_its_coordinate(
        exposed, runs):
    store = _open_store(exposed)
    assert store.cf.axes == {"X": ["pixel"]}
    assert store.cf.standard_names == {"realization": ["realization"]}
    for dim, size in store.sizes.items():
        assert dim in store.coords and store[dim].dims == (dim,)
        np.testing.assert_array_equal(store[dim].values, np.arange(size))
    assert store["pixel_position_mm"].dims == ("pixel",)
    pitch_um = runs.small_scene(N_FRAMES).ccd.pitch_um
    np.testing.assert_array_equal(store["pixel_position_mm"].values,
                                  pixel_position_mm(150, pitch_um))
    assert store["stage_angle"].dims == ("frame",) and store["cross_angle"].dims == ("frame",)
    assert store["stage_angle"].values[0] == pytest.approx(-1.2)
    names = [n for n in store.variables if "units" in store[n].attrs]
    assert set(names) == {"dn", "frame", "realization", "pixel", "pixel_position_mm",
                          "stage_angle", "cross_angle"}  # flags: flag_masks, not units
    for name in names:
        cf_units.Unit(store[name].attrs["units"])  # raises on "deg", "DN"
    assert cf_units.Unit(store["stage_angle"].attrs["units"]) == cf_units.Unit("degree")
    assert cf_units.Unit(store["pixel_position_mm"].attrs["units"]) == cf_units.Unit("mm")
    assert not [n for n in store.variables if n.endswith(("_deg", "_arcsec"))]
    assert store.attrs["schema_version"] == 3
    checks = json.loads(store.attrs[CHECKSUMS])["arrays"]
    assert sorted(checks) == sorted(store.variables)  # every coordinate checksummed


def test_a_rewritten_index_coordinate_is_refused(exposed, tmp_path):
    run = exposed
    array = zarr.open_array(run / "exposed.zarr" / "pixel", mode="r+")
    array[:] = array[:][::-1]
    result = runner.invoke(app, ["reduce", str(run), "--out", str(tmp_path / "a.csv")])
    assert result.exit_code == 2 and len(result.output.strip().splitlines()) == 1
    assert "pixel/c/0: not this exposure's chunk 0" in result.output


def _reduce_and_calibrate(run: Path, out: Path) -> tuple[str, dict, str]:
    out.mkdir()
    printed = ""
    for args in (["calibrate", str(run), "--out", str(out / "cal.json")],
                 ["reduce", str(run), "--out", str(out / "angles.csv")]):
        result = runner.invoke(app, args)
        assert result.exit_code == 0, result.output
        printed += result.output.replace(str(out), "OUT").replace(str(run), "RUN")
    return (out / "angles.csv").read_text(), json.loads((out / "cal.json").read_text()), printed


def test_a_schema_2_store_is_read_with_the_same_numbers(exposed, tmp_path):
    old = tmp_path / "old"
    shutil.copytree(exposed, old)
    to_schema_2(old / "exposed.zarr")
    assert sorted(p.name for p in (old / "exposed.zarr").iterdir() if p.is_dir()) == [
        "cross_angle_deg", "dn", "flags", "stage_angle_deg"]
    new_csv, new_cal, new_printed = _reduce_and_calibrate(exposed, tmp_path / "new_out")
    old_csv, old_cal, old_printed = _reduce_and_calibrate(old, tmp_path / "old_out")
    assert old_printed == new_printed  # no note from reduce or calibrate
    assert old_csv == new_csv and len(new_csv.splitlines()) == 1 + 2 * N_FRAMES
    assert old_cal["tables"] == new_cal["tables"] and old_cal["meta"]["source"] == "exposed"
    with open_dataset(exposed) as new, open_dataset(old) as view:
        assert "note" not in new.attrs
        note = view.attrs.pop("note")
        assert "schema 2" in note and "\n" not in note
        assert set(view.coords) == set(new.coords) and set(view.data_vars) == set(new.data_vars)
        for name in [*new.coords, "dn", "flags"]:
            np.testing.assert_array_equal(view[name].values, new[name].values)
            assert view[name].attrs == new[name].attrs, name
    result = runner.invoke(app, ["inspect", str(old)])
    assert result.exit_code == 0, result.output
    assert result.output.count("│ note ") == 1 and "stage_angle_deg" in result.output


def test_error_model_reads_a_schema_2_store_as_the_new_one(exposed, tmp_path):
    """error-model's tables from a schema-2 store equal those from the same exposure in
    schema 3 (the model's source split held out, written with --force where it fails)."""
    old = tmp_path / "old"
    shutil.copytree(exposed, old)
    to_schema_2(old / "exposed.zarr")
    cal = tmp_path / "cal.json"
    assert runner.invoke(app, ["calibrate", str(exposed), "--out", str(cal)]).exit_code == 0
    models = {}
    for name, run in (("new", exposed), ("old", old)):
        out = tmp_path / f"{name}.json"
        result = runner.invoke(app, ["error-model", str(run), "--cal", str(cal), "--force",
                                     "--out", str(out)])
        assert result.exit_code == 0, result.output
        models[name] = json.loads(out.read_text())
    assert set(models["new"]["axes"]) == {"x"}
    assert models["old"]["axes"] == models["new"]["axes"]
    assert models["old"]["validation"]["axes"] == models["new"]["validation"]["axes"]
