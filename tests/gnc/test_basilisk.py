"""The Basilisk module in a real Basilisk simulation, against SunSensorModel.measure.

Needs the ``[gnc]`` extra (``bsk``); without it these tests skip and say why.
"""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

try:
    from Basilisk.utilities import RigidBodyKinematics
except ImportError as exc:  # pragma: no cover - depends on the machine
    pytest.skip(f"Basilisk (bsk, the [gnc] extra) is not installed: {exc}; "
                "pip install -e '.[gnc]' where its wheel exists", allow_module_level=True)

from sunstrip.gnc import OutputStage, SunSensorModel
from sunstrip.gnc.basilisk import AU_M, RAW_LAYOUT, fly_tumble

ROOT = Path(__file__).resolve().parents[2]
STEPS = 300
SEED = 5


def reference(run, model):
    """What the module should have written, from the recorded states."""
    r = run["sun_N"][None, :] - run["r_BN_N"]
    d = np.linalg.norm(r, axis=1)
    s_b = np.stack([np.asarray(RigidBodyKinematics.MRP2C(sig)) @ v
                    for sig, v in zip(run["sigma_BN"], r / d[:, None], strict=True)])
    sm = SunSensorModel(model)
    m = sm.measure(s_b, np.random.default_rng(np.random.SeedSequence(SEED)),
                   distance_au=d / AU_M)
    stage = OutputStage(model.timing.latency_frames, model.timing.filter_alpha)
    rows = []
    for k in range(len(s_b)):
        angle, valid, flags = stage.push(m.angle_rad[k], m.valid[k], m.flags[k])
        rows.append([*np.where(valid, angle, 0.0), *valid, *flags])
    return np.asarray(rows, float)


@pytest.mark.parametrize("two_axis", [False, True])
def test_the_module_writes_what_measure_gives(synthetic, two_axis):
    model = synthetic(two_axis)
    run = fly_tumble(model, steps=STEPS, rate_deg_s=(0.05, 1.0, 0.0),
                     start_deg=(0.85, 0.3 if two_axis else 0.0), seed=SEED)
    assert len(run["time_s"]) == STEPS
    want = reference(run, model)
    assert run["raw"].shape == (STEPS, len(RAW_LAYOUT))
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
