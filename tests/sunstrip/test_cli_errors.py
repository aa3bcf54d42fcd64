"""Inputs a new user tried that used to end in a traceback or a silent wrong answer: each is
now one line, exit status 2 (issue 13's list)."""

import json

import pytest
from typer.testing import CliRunner

from sunstrip.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("errors")
    made = {}
    for name, angles in (("sweep", "-1.2:1.2:241"), ("three", "-1:1:3"), ("dark", "3:4:21"),
                         ("coarse", "-1.2:1.2:11")):
        out = root / name
        result = runner.invoke(app, ["render", "feng1987_mono", "--out", str(out), "--spp", "4",
                                     "--angles-deg", angles])
        assert result.exit_code == 0, result.output
        made[name] = out
    assert runner.invoke(app, ["expose", str(made["sweep"])]).exit_code == 0
    (root / "gain.toml").write_text("[detector]\ngain_e_per_dn = 1e-300\n")
    good = root / "cal.json"
    assert runner.invoke(app, ["calibrate", str(made["sweep"]), "--out", str(good)]) \
        .exit_code == 0
    bad = json.loads(good.read_text())
    bad["reduction"]["estimator"]["colour"] = "red"
    (root / "bad_estimator.json").write_text(json.dumps(bad))
    return root, made


CASES = [
    (["calibrate", "{sweep}", "--out", "{root}/c.json", "--threshold", "1e9"],
     "needs >= 4 valid positions"),
    (["calibrate", "{three}", "--out", "{root}/c.json"], "needs >= 4 valid positions"),
    (["calibrate", "{dark}", "--out", "{root}/c.json"], "no strip has signal"),
    (["calibrate", "{coarse}", "--out", "{root}/c.json"], "coarser than a segment"),
    (["calibrate", "{sweep}", "--out", "{root}/c.json", "--segment-arcmin", "0.0001"],
     "coarser than a segment"),
    (["calibrate", "{sweep}", "--out", "{root}/c.json", "--segment-arcmin", "inf"],
     "--segment-arcmin"),
    (["calibrate", "{sweep}", "--out", "{root}/c.json", "--threshold", "5",
      "--threshold-fraction", "0.1"], "give one of them"),
    (["reduce", "{sweep}", "--out", "{root}/a.csv", "--cal", "{root}/bad_estimator.json"],
     "colour"),
    (["expose", "{sweep}", "--detector", "{root}/gain.toml"], "gain_e_per_dn"),
    (["expose", "{sweep}", "--realizations", "1000000000"], "GiB free"),
    (["expose", "{sweep}", "--workers", "0"], "--workers"),
    (["calibrate", "{sweep}", "--out", "{root}/c.json", "--channel", "z"], "--channel"),
]


@pytest.mark.parametrize(("args", "needle"), CASES, ids=[c[1] for c in CASES])
def test_each_is_one_line_and_status_2(runs, args, needle):
    root, made = runs
    words = [a.format(root=root, **made) for a in args]
    result = runner.invoke(app, words)
    text = result.output.strip()
    assert result.exit_code == 2, text
    assert needle in " ".join(text.split()) and "Traceback" not in text
    assert len(text.splitlines()) == 1 and text.startswith("error: ")
