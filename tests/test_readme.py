"""The README's worked example and its Python example, run as a newcomer would run them."""

import csv
import json
import os
import re
import shlex
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sunstrip.cli import app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
MARKER = "<!-- worked-example:"


def _blocks(after: str, language: str) -> str:
    start = README.index(after)
    match = re.search(rf"```{language}\n(.*?)```", README[start:], flags=re.S)
    return match.group(1)


def test_the_readme_is_a_newcomers_page():
    assert len(README.encode()) <= 12_500
    assert "../shared" not in README
    for link in re.findall(r"\]\(([^)#]+)\)", README):
        assert (ROOT / link).exists(), link                    # no link leaves the repository
    # the title first, then the two set-up commands (no code block before the title)
    assert README.startswith("# sunstrip\n\n```sh\nmake demo") and "\nmake test" in README[:220]


@pytest.fixture(scope="module")
def worked(tmp_path_factory):
    """Every command of the worked example, in order, in a fresh directory."""
    where = tmp_path_factory.mktemp("readme")
    (where / "scenes").symlink_to(ROOT / "scenes")
    runner = CliRunner()
    outputs = []
    old = os.getcwd()
    os.chdir(where)
    try:
        for line in _blocks(MARKER, "sh").strip().splitlines():
            words = shlex.split(line)
            assert words[0] == "sunstrip", line
            result = runner.invoke(app, words[1:])
            assert result.exit_code == 0, (line, result.output)
            outputs.append((line, " ".join(result.output.split())))
    finally:
        os.chdir(old)
    return where, dict(outputs)


def test_the_worked_example_runs_and_gives_what_the_readme_says(worked):
    where, out = worked
    calibrate = next(v for k, v in out.items() if k.startswith("sunstrip calibrate"))
    assert "out of sample, on runs/test" in calibrate and "truncation_aware" in calibrate
    rows = list(csv.DictReader(open(where / "runs" / "angles.csv", newline="")))
    assert len(rows) == 480 * 4 and list(rows[0]) == [
        "frame", "realization", "stage_angle_deg", "truth_arcsec", "measured_arcsec",
        "error_arcsec", "position_px", "flag"]
    errors = [abs(float(r["error_arcsec"])) for r in rows if r["error_arcsec"]]
    assert len(errors) > 0.95 * len(rows) and max(errors) < 10.0   # arcsec, whole field
    assert (where / "runs" / "angles.parquet").exists()
    for name in ("strips.png", "exposed.png"):
        assert (where / "runs" / "test" / name).read_bytes()[:4] == b"\x89PNG"
    coupling = json.loads((where / "runs" / "xy" / "coupling.json").read_text())
    assert coupling["error_2d_x_max_within_0.9deg_arcsec"] < \
        coupling["error_1d_x_max_within_0.9deg_arcsec"]
    trade = list(csv.DictReader(open(where / "runs" / "trade" / "results.csv", newline="")))
    assert len(trade) == 20 and not any(r["error"] for r in trade)   # 4 x 5, the base among them


def test_the_python_example_runs(worked):
    where, _ = worked
    code = _blocks("## From Python", "python")
    old = os.getcwd()
    os.chdir(where)
    try:
        namespace: dict = {}
        exec(compile(code, "README.md", "exec"), namespace)
    finally:
        os.chdir(old)
    assert namespace["strips"].shape == (101, 150)
    assert namespace["dn"].shape == (101, 10, 150)
    assert namespace["first"].shape == (100, 4, 150)
    assert set(namespace["exposed"].data_vars) >= {"dn", "flags"}
