"""The small commands load only what they use (issue 22, item 7; the timing is
benchmarks/startup.py's): each runs in a fresh interpreter, which then names the heavy
packages it holds."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from sunstrip.cli import app

HEAVY = ("xarray", "pandas", "scipy", "pyarrow", "matplotlib", "zarr", "dask", "mitsuba",
         "drjit", "skimage")
#: What each command may load of them: its real work needs these.
NEEDS = {
    "--version": (),
    "inspect": ("zarr",),  # reads the exposure; no figures without --figures
    "inspect --figures": ("zarr", "matplotlib"),  # and draws them
    "calibrate": ("zarr",),
    "reduce": ("zarr", "pyarrow"),  # writes the Parquet table
}
CHILD = """
import atexit, json, sys
atexit.register(lambda: print("LOADED " + json.dumps(sorted(
    m for m in {heavy!r} if m in sys.modules))))
sys.argv = ["sunstrip", *sys.argv[1:]]
from sunstrip.cli import main
main()
"""


@pytest.fixture
def exposed(tmp_path, runs):
    """An 81-frame run directory ``d``, exposed, and its calibration ``cal.json``."""
    run = runs.make_run(tmp_path / "d", runs.small_scene(81))
    for args in (["expose", str(run), "--workers", "1"],
                 ["calibrate", str(run), "--out", str(tmp_path / "cal.json")]):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 0, result.output
    return run


@pytest.mark.parametrize("command", list(NEEDS))
def test_a_small_command_loads_only_what_it_uses(exposed, command):
    args = {"--version": ["--version"], "inspect": ["inspect", "d"],
            "inspect --figures": ["inspect", "d", "--figures"],
            "calibrate": ["calibrate", "d", "--out", "c.json"],
            "reduce": ["reduce", "d", "--cal", "cal.json", "--out", "x.csv"]}[command]
    done = subprocess.run([sys.executable, "-c", CHILD.format(heavy=HEAVY), *args],
                          cwd=exposed.parent, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    loaded = json.loads(done.stdout.rsplit("LOADED ", 1)[1])
    extra = set(loaded) - set(NEEDS[command])
    assert not extra, (f"sunstrip {command} loads {sorted(extra)}, which it does not use: "
                       "import them inside the functions that need them")
