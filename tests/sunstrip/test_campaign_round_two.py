"""What the second fault campaign (tools/fault_campaign.py) found, each as a test: a NaN
token in any JSON record named by its field; a table's fit report typed; a held-out score
with strips but no figures refused; a two-axis grid too small for the coupling check, a
results directory that is a file and an output directory that does not exist refused in
one line before any work; an interrupt turned into another error by an extension's
import still an interrupt; no temporary left where the Parquet writer cannot start."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from sunstrip.cli import app, interrupt_behind
from sunstrip.datasets import DatasetError, read_json

runner = CliRunner()


def _one_line(result, needle):
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.output
    return lines[0]


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_a_nan_token_in_a_record_is_named_by_its_field(tmp_path, token):
    path = tmp_path / "r.json"
    path.write_text('{"a": {"b": [1, 2, ' + token + ']}, "c": "NaN"}')
    with pytest.raises(DatasetError, match=rf"r.json: a.b.2: {token} is not a JSON number"):
        read_json(path)
    path.write_text('{"c": "NaN", "d": "Infinity"}')  # words, not numbers: read
    assert read_json(path) == {"c": "NaN", "d": "Infinity"}


def test_a_tables_fit_report_is_typed():
    from sunstrip.datasets.calibration import TableMetaRecord

    with pytest.raises(ValueError, match="n_points"):
        TableMetaRecord.model_validate({"n_points": "x"})
    assert TableMetaRecord.model_validate({"n_points": 9, "other": 1}).n_points == 9


def test_a_score_of_strips_without_figures_is_refused():
    from sunstrip.gnc.model import Score

    fields = dict(strips=3, mean_z=0.1, std_z=None, beyond_1_sigma=0.3, beyond_2_sigma=0.0,
                  beyond_3_sigma=0.0, bias_correlation=None, passed=False)
    with pytest.raises(ValueError, match="strips scored"):
        Score.model_validate(fields)
    Score.model_validate(fields | dict(strips=0, mean_z=None, beyond_1_sigma=None,
                                       beyond_2_sigma=None, beyond_3_sigma=None))


def test_an_interrupt_behind_an_import_error_is_an_interrupt():
    try:
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt:
            raise ImportError("Encountered an error while initializing the extension.")  # noqa: B904
    except ImportError as exc:
        assert isinstance(interrupt_behind(exc), KeyboardInterrupt)
    assert interrupt_behind(ValueError("x")) is None


def test_a_small_grid_is_refused_by_coupling_in_one_line(tmp_path, runs):
    scene = runs.small_scene(5, **{"ccd.channels": "xy", "sweep.cross_count": 5,
                                   "sweep.cross_start_deg": -1.0, "sweep.cross_stop_deg": 1.0})
    run = runs.make_run(tmp_path / "xy", scene)
    _one_line(runner.invoke(app, ["coupling", str(run)]), "needs at least 9 x 9")
    assert not (run / "coupling.json").exists()


def test_a_results_directory_that_is_a_file_is_refused(tmp_path):
    study = tmp_path / "s.toml"
    study.write_text('base = "feng1987_mono"\ncombine = "product"\n\n[vary]\n'
                     '"ccd.pitch_um" = [20.0, 27.0]\n')
    (tmp_path / "c.json").write_text("{}")
    _one_line(runner.invoke(app, ["trade", str(study), "--out", str(tmp_path / "c.json")]),
              "exists and is not a directory")
    assert (tmp_path / "c.json").read_text() == "{}"


def test_a_missing_output_directory_is_said_before_the_work(tmp_path, runs):
    run = runs.make_run(tmp_path / "d", runs.small_scene(41))
    line = _one_line(runner.invoke(app, ["calibrate", str(run), "--out",
                                         str(tmp_path / "nowhere" / "c.json")]),
                     "does not exist")
    assert line.startswith("error: --out:")


def test_no_temporary_is_left_where_the_parquet_writer_cannot_start(tmp_path, monkeypatch):
    import pyarrow.parquet as pq

    from sunstrip.datasets.angles import AngleTable

    def full(path, schema, **kwargs):
        open(path, "wb").close()  # made, then the disk is full
        raise OSError(27, "File too large")

    monkeypatch.setattr(pq, "ParquetWriter", full)
    with pytest.raises(DatasetError, match=r"a\.csv: File too large"):
        AngleTable(tmp_path / "a.csv", ("frame",), {})
    assert sorted(p.name for p in tmp_path.iterdir()) == []
