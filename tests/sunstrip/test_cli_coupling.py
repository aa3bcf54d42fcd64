"""`sunstrip coupling`: the cross-axis study of a two-axis render, and its one-line errors."""

import json

import numpy as np
from typer.testing import CliRunner

from sunstrip.cli import app

runner = CliRunner()


def test_coupling_writes_the_worst_figures_and_refuses_one_axis_renders(tmp_path):
    out = tmp_path / "xy"
    result = runner.invoke(app, ["render", "feng1987_2axis", "--out", str(out), "--spp", "8",
                                 "--angles-deg=-1.2:1.2:25"])
    assert result.exit_code == 0, result.output
    result = runner.invoke(app, ["coupling", str(out)])
    assert result.exit_code == 0, result.output
    worst = json.loads((out / "coupling.json").read_text())
    assert (out / "coupling.png").read_bytes()[:4] == b"\x89PNG"
    names = ("shift", "error_1d", "error_2d")
    for n in names:
        for ax in ("x", "y"):
            whole = worst[f"{n}_{ax}_max_arcsec"]
            central = worst[f"{n}_{ax}_max_within_0.9deg_arcsec"]
            assert np.isfinite(whole) and 0 <= central <= whole
    # the cross angle moves each reading (the coupling), by well under a pixel (58")
    assert 0 < worst["shift_x_max_within_0.9deg_arcsec"] < 58
    assert "cross-axis coupling" in result.output

    one = tmp_path / "x"
    assert runner.invoke(app, ["render", "feng1987_mono", "--out", str(one), "--spp", "4",
                               "--angles-deg=-1:1:5"]).exit_code == 0
    result = runner.invoke(app, ["coupling", str(one)])
    assert result.exit_code == 2
    assert "not a two-axis render" in result.output and "Traceback" not in result.output
