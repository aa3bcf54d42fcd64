"""The Basilisk module in a real Basilisk simulation, against SunSensorModel.measure.

Needs the ``[gnc]`` extra (``bsk``); without it these tests skip and say why. Basilisk
runs in a child process: its C++ runtime and threads never share a process with the
renderer's LLVM JIT (the rest of the suite).
"""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

if importlib.util.find_spec("Basilisk") is None:  # pragma: no cover - depends on the machine
    pytest.skip("Basilisk (bsk, the [gnc] extra) is not installed; pip install -e '.[gnc]' "
                "where its wheel exists", allow_module_level=True)

from sunstrip.gnc import OutputStage, SunSensorModel

ROOT = Path(__file__).resolve().parents[2]
STEPS = 300
SEED = 5
CHILD = """
import json, sys
import numpy as np
from sunstrip.gnc import SunSensorModel
from sunstrip.gnc.basilisk import AU_M, RAW_LAYOUT, fly_tumble
args = json.loads(sys.argv[1])
run = fly_tumble(SunSensorModel(args["model"]).model, steps=args["steps"],
                 rate_deg_s=tuple(args["rate"]), start_deg=tuple(args["start"]),
                 seed=args["seed"])
np.savez(args["out"], au_m=AU_M, raw_columns=len(RAW_LAYOUT),
         **{k: np.asarray(v) for k, v in run.items() if k != "module"})
"""


def _fly(model_path, out, **kw):
    args = {"model": str(model_path), "out": str(out), "steps": STEPS, "seed": SEED} | kw
    done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(args)], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    return dict(np.load(out))


def _mrp_to_dcm(sigma):
    """The direction cosine matrix of a modified Rodrigues parameter set (Schaub and
    Junkins): C = I + (8 [s]^2 - 4 (1 - s^2) [s]) / (1 + s^2)^2."""
    s = np.asarray(sigma, float)
    x = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
    s2 = s @ s
    return np.eye(3) + (8 * x @ x - 4 * (1 - s2) * x) / (1 + s2) ** 2


def reference(run, model):
    """What the module should have written, from the recorded states."""
    r = run["sun_N"][None, :] - run["r_BN_N"]
    d = np.linalg.norm(r, axis=1)
    s_b = np.stack([_mrp_to_dcm(sig) @ v
                    for sig, v in zip(run["sigma_BN"], r / d[:, None], strict=True)])
    sm = SunSensorModel(model)
    m = sm.measure(s_b, np.random.default_rng(np.random.SeedSequence(SEED)),
                   distance_au=d / float(run["au_m"]))
    stage = OutputStage(model.timing.latency_frames, model.timing.filter_alpha)
    rows = []
    for k in range(len(s_b)):
        angle, valid, flags = stage.push(m.angle_rad[k], m.valid[k], m.flags[k])
        rows.append([*np.where(valid, angle, 0.0), *valid, *flags])
    return np.asarray(rows, float)


@pytest.mark.parametrize("two_axis", [False, True])
def test_the_module_writes_what_measure_gives(synthetic, two_axis, tmp_path):
    model = synthetic(two_axis)
    path = tmp_path / "model.json"
    path.write_text(model.model_dump_json())
    run = _fly(path, tmp_path / "run.npz", rate=(0.05, 1.0, 0.0),
               start=(0.85, 0.3 if two_axis else 0.0))
    assert len(run["time_s"]) == STEPS
    want = reference(run, model)
    assert run["raw"].shape == (STEPS, int(run["raw_columns"]))
    np.testing.assert_allclose(run["raw"], want, rtol=0, atol=1e-12)
    # the Sun crossed the field, its truncated zones, and left it (no Sun, then no table)
    valid = run["raw"][:, 2] > 0
    assert valid.sum() > 50 and (~valid[1:]).sum() > 50
    flags = run["raw"][:, 4].astype(int)
    assert (flags[valid] & 2).any() and (flags[1:] & 1).any() and (flags & 16).any()
    # one frame late, time-tagged at the exposure
    period = model.timing.frame_period_ms / 1000
    np.testing.assert_allclose(run["time_tag_s"], run["time_s"] - period, atol=1e-9)
    line = run["sunline_B"]
    if two_axis:
        both = valid & (run["raw"][:, 3] > 0)
        assert both.sum() > 50
        s = line[both]
        np.testing.assert_allclose(np.arctan2(s[:, 0], s[:, 2]), run["raw"][both, 0],
                                   atol=1e-12)
        np.testing.assert_allclose(np.arctan2(s[:, 1], s[:, 2]), run["raw"][both, 1],
                                   atol=1e-12)
        assert not line[~both].any()
    else:
        assert not line.any()                # one axis: no Sun line


def test_the_example_draws_its_figure(synthetic, tmp_path):
    path = tmp_path / "model.json"
    path.write_text(synthetic().model_dump_json())
    out = tmp_path / "tumble.png"
    result = subprocess.run([sys.executable, str(ROOT / "examples" / "basilisk_tumbling.py"),
                             "--model", str(path), "--out", str(out), "--rate-deg-s", "1.0",
                             "--max-steps", "250"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert "frames valid" in result.stdout
