"""Every output path is guarded against every dataset (issue 22, data loss 1): a writer
refuses a target that is a dataset's own file or lies in a dataset other than its input,
and one of its own inputs, with one line naming ``--out``; nothing is written."""

import shutil

import pytest
from typer.testing import CliRunner

from sunstrip.cli import app
from sunstrip.datasets import Dataset, DatasetError, guard_outputs
from sunstrip.datasets.lock import DirLock

runner = CliRunner()
SEGMENT = ["--segment-arcmin", "20"]  # 21 angles over 2 degrees: 6' steps


def _ok(args):
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.output
    return result


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """d and t: two exposed datasets of the preset; c.json: d's calibration."""
    root = tmp_path_factory.mktemp("guard")
    _ok(["render", "feng1987_mono", "--out", root / "d", "--spp", 4, "--angles-deg",
         "-1:1:21"])
    _ok(["expose", root / "d", "--realizations", 2])
    shutil.copytree(root / "d", root / "t")
    _ok(["calibrate", root / "d", "--out", root / "c.json", *SEGMENT])
    (root / "link").symlink_to(root / "t")
    return root


def _files(directory):
    """Every file under ``directory`` (the lock left out: a lock is not data)."""
    return {p.relative_to(directory).as_posix(): p.read_bytes()
            for p in sorted(directory.rglob("*")) if p.is_file() and p.name != ".lock"}


def _readable(run):
    with Dataset.open(run) as ds:
        ds.frames()
        exposure = ds.exposure()
        exposure.read("dn", 0, ds.manifest.n_frames)


def _refused(made, args, *, needle="--out", readable=True):
    """Run ``args`` ({root} filled in): status 2, one line naming ``needle``, every
    dataset and the calibration unchanged byte for byte and (``readable``: the caller
    checks it when it holds a lock) still readable."""
    before = {name: _files(made / name) for name in ("d", "t")}
    cal = (made / "c.json").read_bytes()
    result = runner.invoke(app, [a.format(root=made) for a in args])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.output
    assert "Traceback" not in result.output
    for name, files in before.items():
        assert _files(made / name) == files, name
        if readable:
            _readable(made / name)
    assert (made / "c.json").read_bytes() == cal
    return lines[0]


CASES = [
    # the campaign's: another dataset's own files
    ["calibrate", "{root}/d", "--out", "{root}/t/manifest.json", *SEGMENT],
    ["reduce", "{root}/d", "--out", "{root}/t/frames.exr"],
    ["reduce", "{root}/d", "--out", "{root}/t/exposed.zarr/dn/c.0.0.0"],
    ["calibrate", "{root}/d", "--out", "{root}/t/exposed.zarr/zarr.json", *SEGMENT],
    ["error-model", "{root}/t", "--cal", "{root}/c.json", "--out", "{root}/d/manifest.json"],
    # and their kind: through a link, the lock, the resume area, the directory itself
    ["calibrate", "{root}/d", "--out", "{root}/link/manifest.json", *SEGMENT],
    ["reduce", "{root}/d", "--out", "{root}/t/.lock"],
    ["reduce", "{root}/d", "--out", "{root}/t/.partial-0123456789ab/batch_00000.npy"],
    ["reduce", "{root}/d", "--out", "{root}/t"],
    ["reduce", "{root}/d", "--cal", "{root}/c.json", "--out", "{root}/t/exposed.zarr/c.csv"],
    ["error-model", "{root}/d", "--cal", "{root}/c.json", "--out",
     "{root}/t/exposed.zarr/dn/zarr.json"],
    ["error-model", "{root}/d", "--cal", "{root}/c.json", "--format", "42", "--out",
     "{root}/t/fss.txt"],   # 42's block and its .notes.txt
    # a derived output's name in another dataset: not made from it
    ["calibrate", "{root}/d", "--out", "{root}/t/cal.json", *SEGMENT],
    ["reduce", "{root}/d", "--out", "{root}/t/angles.csv"],
    ["error-model", "{root}/d", "--cal", "{root}/c.json", "--out", "{root}/t/model.json"],
    # the input's own files
    ["reduce", "{root}/d", "--out", "{root}/d/exposed.zarr/dn/c.0.0.0"],
    ["calibrate", "{root}/d", "--out", "{root}/d/frames.exr", *SEGMENT],
    # its own inputs
    ["reduce", "{root}/d", "--cal", "{root}/c.json", "--out", "{root}/c.json"],
    ["error-model", "{root}/d", "--cal", "{root}/c.json", "--out", "{root}/c.json"],
    ["calibrate", "{root}/d", "--out", "{root}/t", "--test", "{root}/t", *SEGMENT],
]


@pytest.mark.parametrize("args", CASES, ids=lambda a: " ".join(a[:1] + a[-3:]))
def test_an_output_into_a_dataset_or_an_input_is_refused(made, args):
    _refused(made, args)


def test_the_parquet_beside_a_table_is_guarded_too(made):
    """``reduce --out t/frames.csv`` would write t/frames.parquet beside it: no file of
    t is named frames.parquet, but t is another dataset."""
    line = _refused(made, ["reduce", "{root}/d", "--out", "{root}/t/frames.csv"])
    assert "another dataset" in line


def test_a_derived_output_goes_into_its_own_dataset(made):
    """What is made from d may go into d (the names a new exposure removes)."""
    _ok(["reduce", made / "d", "--out", made / "d" / "angles.csv"])
    _ok(["calibrate", made / "d", "--out", made / "d" / "cal.json", *SEGMENT])
    assert (made / "d" / "angles.parquet").exists() and (made / "d" / "cal.json").exists()
    for name in ("angles.csv", "angles.parquet", "cal.json"):
        (made / "d" / name).unlink()


@pytest.mark.parametrize("args", [
    ["error-model", "{root}/t", "--cal", "{root}/c.json", "--out", "{root}/d/model.json"],
    ["calibrate", "{root}/t", "--out", "{root}/d/cal.json", *SEGMENT],
])
def test_an_output_into_a_dataset_being_exposed_names_its_writer(made, args):
    """While d is being exposed its lock is held: an output into it is refused, and the
    line says who holds it."""
    with DirLock(made / "d", "expose", exclusive=True):
        line = _refused(made, args, readable=False)
    assert "locked by expose" in line
    _readable(made / "d")


def test_reading_a_dataset_being_exposed_is_refused_naming_the_writer(made, tmp_path):
    with DirLock(made / "d", "expose", exclusive=True):
        for args in (["reduce", "{root}/d", "--out", f"{tmp_path}/a.csv"],
                     ["calibrate", "{root}/d", "--out", f"{tmp_path}/c.json", *SEGMENT],
                     ["calibrate", "{root}/t", "--out", f"{tmp_path}/c.json", "--test",
                      "{root}/d", *SEGMENT]):
            _refused(made, args, needle="locked by expose", readable=False)
    assert not list(tmp_path.iterdir())
    _readable(made / "d")


def test_one_rule_for_every_writer(tmp_path, made):
    """The function the writers call: outputs, their datasets, their inputs."""
    guard_outputs([tmp_path / "x.json"], datasets=[made / "d"])
    guard_outputs([made / "d" / "x.json"], datasets=[made / "d"])
    with pytest.raises(DatasetError, match=r"^--out: .* another dataset"):
        guard_outputs([made / "d" / "x.json"], datasets=[made / "t"])
    with pytest.raises(DatasetError, match=r"^--model: .*x\.json would replace the model"):
        guard_outputs([tmp_path / "y" / ".." / "x.json"], option="--model",
                      inputs=[(tmp_path / "x.json", "the model")])
    fresh = tmp_path / "rendering"   # a render's directory before its first commit
    (fresh / ".partial-0123456789ab").mkdir(parents=True)
    (fresh / ".lock").touch()
    with pytest.raises(DatasetError, match="inside the run directory"):
        guard_outputs([fresh / "notes.txt"])
    other = tmp_path / "tool"        # a .lock alone, or another tool's manifest: not ours
    other.mkdir()
    (other / ".lock").touch()
    (other / "manifest.json").write_text('{"name": "a web app"}')
    guard_outputs([other / "notes.txt"])
