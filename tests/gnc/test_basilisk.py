"""The Basilisk module in a real Basilisk simulation, against SunSensorModel.measure.

Needs the ``[gnc]`` extra (``bsk``); without it these tests skip and say why. Basilisk
runs in a child process: its C++ runtime and threads never share a process with the
renderer's LLVM JIT (the rest of the suite). Each model flies two simulations (one child
process per model, shared by the tests): "lit", a low Earth orbit in sunlight that
enters Earth's penumbra 2.2 s in, while the spacecraft's tumble brings the Sun from
beyond the field's edge (outside the tables, no Sun, truncated) into the field, and
"umbra", the Sun held in the field while the orbit goes from the penumbra into the umbra
1 s in. Earth comes from ``planetEphemeris``, the shadow from ``eclipse``.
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
NO_SUN, PARTIAL = 1, 64
#: name: (shadow edge, seconds before it at the start, body rates deg/s, start angles deg)
SCENARIOS = {"lit": ("penumbra", 2.2, (0.05, 0.6, 0.0), (1.05, 0.3)),
             "umbra": ("umbra", 1.0, (0.0, 0.0, 0.0), (0.3, 0.2))}
CHILD = """
import json, sys
import numpy as np
from sunstrip.gnc import basilisk as b
args = json.loads(sys.argv[1])
edges = dict(zip(("penumbra", "umbra"), b.shadow_edges_deg()))
rate = b.orbit_rate_deg_s()
out = {"au_m": b.AU_M, "earth_radius_m": b.EARTH_RADIUS_M,
       "payload_error": b.PAYLOAD_ERROR or "",
       "payload_fields": sorted(f for f in dir(b.fss_messaging.FineSunSensorMsgPayload())
                                if not f.startswith("_") and f not in ("this", "thisown"))
                         if b.fss_messaging else []}
for name, (edge, before_s, rates, start) in args["scenarios"].items():
    out[name + "__edge_s"] = before_s
    run = b.fly_tumble(args["model"], steps=args["steps"], rate_deg_s=tuple(rates),
                       start_deg=tuple(start), seed=args["seed"],
                       phase_deg=edges[edge] - before_s * rate)
    run.pop("module")
    for k, v in run.pop("history").items():
        out[name + "__history_" + k] = v
    out.update({name + "__" + k: np.asarray(v) for k, v in run.items()})
np.savez(args["out"], **out)
"""


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """``flown(model, two_axis)``: the runs of the scenarios (one child per model)."""
    cache = {}

    def fly(model, two_axis):
        if two_axis not in cache:
            tmp = tmp_path_factory.mktemp(f"bsk{int(two_axis)}")
            path = tmp / "model.json"
            path.write_text(json.dumps(model.to_dict()))
            scenarios = {k: (edge, s, r, (a[0], a[1] if two_axis else 0.0))
                         for k, (edge, s, r, a) in SCENARIOS.items()}
            args = {"model": str(path), "out": str(tmp / "runs.npz"), "steps": STEPS,
                    "seed": SEED, "scenarios": scenarios}
            done = subprocess.run([sys.executable, "-c", CHILD, json.dumps(args)],
                                  capture_output=True, text=True, timeout=300)
            assert done.returncode == 0, done.stderr[-3000:]
            data = dict(np.load(args["out"]))
            runs = {k: {key.split("__", 1)[1]: v for key, v in data.items()
                        if key.startswith(k + "__")} for k in SCENARIOS}
            common = {k: v for k, v in data.items() if "__" not in k}
            cache[two_axis] = runs, common
        return cache[two_axis]

    return fly


def _mrp_to_dcm(sigma):
    """The direction cosine matrix of a modified Rodrigues parameter set (Schaub and
    Junkins): C = I + (8 [s]^2 - 4 (1 - s^2) [s]) / (1 + s^2)^2."""
    s = np.asarray(sigma, float)
    x = np.array([[0, -s[2], s[1]], [s[2], 0, -s[0]], [-s[1], s[0], 0]])
    s2 = s @ s
    return np.eye(3) + (8 * x @ x - 4 * (1 - s2) * x) / (1 + s2) ** 2


def _sun_body(run):
    r = run["sun_N"] - run["r_BN_N"]
    d = np.linalg.norm(r, axis=1)
    s_b = np.stack([_mrp_to_dcm(sig) @ v
                    for sig, v in zip(run["sigma_BN"], r / d[:, None], strict=True)])
    return s_b, d


def reference(run, model, au_m, shadow=True):
    """What the module should have written, from the recorded states, Sun positions and
    shadow factors (``shadow=False``: as if the Sun were visible)."""
    s_b, d = _sun_body(run)
    m = SunSensorModel(model).measure(
        s_b, np.random.default_rng(np.random.SeedSequence(SEED)), distance_au=d / au_m,
        shadow_factor=np.clip(run["shadow_factor"], 0, 1) if shadow else None)
    lag = model.timing.latency_frames
    stage = OutputStage(lag, model.timing.filter_alpha)
    angle, valid, flags = [], [], []
    for k in range(len(s_b)):
        a, v, f = stage.push(m.angle_rad[k], m.valid[k], m.flags[k])
        angle.append(np.where(v, a, 0.0))
        valid.append(v)
        flags.append(f)
    t = run["time_s"]
    tags = np.concatenate([t[:lag], t[:len(t) - lag]])   # the exposure's, once there is one
    return {"angle_rad": np.array(angle), "valid": np.array(valid), "flags": np.array(flags),
            "time_tag_s": tags}


AXES = pytest.mark.parametrize("two_axis", [False, True], ids=["one-axis", "two-axis"])


@AXES
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_the_module_writes_what_measure_gives(synthetic, flown, two_axis, scenario):
    model = synthetic(two_axis)
    runs, common = flown(model, two_axis)
    run = runs[scenario]
    assert len(run["time_s"]) == STEPS
    want = reference(run, model, float(common["au_m"]))
    np.testing.assert_allclose(run["angle_rad"], want["angle_rad"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(run["valid"], want["valid"])
    np.testing.assert_array_equal(run["flags"], want["flags"])
    for k in ("time_tag_s", "angle_rad", "valid", "flags"):   # the message is the module's
        np.testing.assert_array_equal(run["history_" + k], run[k])
    valid, flags = run["valid"], run["flags"].astype(int)
    line = run["sunline_B"]
    if two_axis:
        both = valid.all(axis=1)
        s = line[both]
        np.testing.assert_allclose(np.arctan2(s[:, 0], s[:, 2]), run["angle_rad"][both, 0],
                                   atol=1e-12)
        np.testing.assert_allclose(np.arctan2(s[:, 1], s[:, 2]), run["angle_rad"][both, 1],
                                   atol=1e-12)
        assert not line[~both].any()
        if scenario == "lit":
            assert both.sum() > 50
    else:
        assert not line.any()                # one axis: no Sun line
        lag = model.timing.latency_frames     # (before the first output: flag 1, no Sun)
        assert not valid[:, 1].any() and (flags[lag:, 1] == 32).all()
    if scenario == "lit":
        # before the penumbra the Sun came from outside the tables, through the zone of
        # no Sun and the truncated zone, into the field
        x = valid[:, 0]
        assert x.sum() > 50 and (flags[x, 0] & 2).any()
        assert (flags[1:, 0] & NO_SUN).any() and (flags[:, 0] & 16).any()


@AXES
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_time_tags_are_the_exposure_times(synthetic, flown, two_axis, scenario):
    model = synthetic(two_axis)
    run = flown(model, two_axis)[0][scenario]
    lag = model.timing.latency_frames
    t, tag = run["time_s"], run["time_tag_s"]
    assert lag == 1 and t[0] == 0
    assert (tag >= 0).all()
    np.testing.assert_allclose(tag[lag:], t[:-lag], rtol=0, atol=1e-12)   # the exposure's
    np.testing.assert_array_equal(tag[:lag], t[:lag])    # before any output: now, not valid
    assert not run["valid"][:lag].any()
    np.testing.assert_array_equal(run["sunline_time_tag_s"], tag)


@AXES
def test_the_shadow_gives_no_sun(synthetic, flown, two_axis):
    model = synthetic(two_axis)
    runs, common = flown(model, two_axis)
    lag = model.timing.latency_frames
    period = model.timing.frame_period_ms / 1000
    for name, run in runs.items():
        t, sf = run["time_s"], run["shadow_factor"]
        # the eclipse module's shadow begins where the orbit was placed (+-1 frame)
        edge = SCENARIOS[name][0]
        first = t[np.flatnonzero(sf == 0 if edge == "umbra" else sf < 1)[0]]
        assert abs(first - float(run["edge_s"])) <= period + 1e-9, (name, first)
        # independently: in the umbra the Earth's disc covers the Sun's centre
        to_sun = run["sun_N"] - run["r_BN_N"]
        to_sun /= np.linalg.norm(to_sun, axis=1, keepdims=True)
        to_earth = run["earth_N"] - run["r_BN_N"]
        along = np.einsum("ij,ij->i", to_earth, to_sun)
        miss = np.linalg.norm(to_earth - along[:, None] * to_sun, axis=1)
        covered = (along > 0) & (miss < float(common["earth_radius_m"]))
        assert covered[sf == 0].all() and not covered[sf == 1].any()
        # what the sensor would say in sunlight, and what it says (one frame late)
        lit = reference(run, model, float(common["au_m"]), shadow=False)
        shown = sf[:len(sf) - lag]                    # the shadow of the exposure shown
        out_valid, out_flags = run["valid"][lag:], run["flags"][lag:].astype(int)
        measured = [c for c, a in enumerate("xy") if a in model.axes_measured]
        for c in measured:
            assert not out_valid[shown < 1, c].any()
            assert (out_flags[(shown > 0) & (shown < 1), c] == PARTIAL).all()
            assert (out_flags[shown == 0, c] == NO_SUN).all()
            if name == "umbra":   # the Sun stays in the field: only the shadow hides it
                assert lit["valid"][lag:, c].all()
                assert (shown == 0).sum() > 150 and ((shown > 0) & (shown < 1)).sum() > 50
            else:
                assert (shown == 1).sum() > 200 and (shown < 1).sum() > 50
                # the Sun was in the field when the penumbra began: lit, it would be valid
                assert lit["valid"][lag:][(shown < 1) & (shown > 0.99), c].any()


def test_fss_out_msg_is_a_fine_sun_sensor_message(synthetic, flown):
    runs, common = flown(synthetic(True), True)
    why = str(common["payload_error"])
    if why:
        pytest.skip(f"FineSunSensorMsg not built, SunstripFss.fssOutMsg is None: {why}")
    assert list(common["payload_fields"]) == ["angle", "flags", "timeTag", "valid"]
    for run in runs.values():
        assert str(run["source"]) == "fssOutMsg"   # the arrays came from its recorder


def test_without_the_message_the_module_falls_back(synthetic, tmp_path):
    """Where FineSunSensorMsg is not built: no fssOutMsg, PAYLOAD_ERROR says why, and the
    module's history holds the same output."""
    model = synthetic(True)
    path = tmp_path / "model.json"
    path.write_text(json.dumps(model.to_dict()))
    args = {"model": str(path), "out": str(tmp_path / "runs.npz"), "steps": 120,
            "seed": SEED, "scenarios": {"lit": SCENARIOS["lit"]}}
    hide = "import sys\nsys.modules['sunstrip_fss_messaging'] = None  # as if not built\n"
    done = subprocess.run([sys.executable, "-c", hide + CHILD, json.dumps(args)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    data = dict(np.load(args["out"]))
    assert "not built" in str(data["payload_error"]) and "build.py" in str(data["payload_error"])
    run = {k.split("__", 1)[1]: v for k, v in data.items() if k.startswith("lit__")}
    assert str(run["source"]) == "SunstripFss.history"
    want = reference(run, model, float(data["au_m"]))
    for k in ("angle_rad", "valid", "flags", "time_tag_s"):
        np.testing.assert_allclose(run[k], want[k], rtol=0, atol=1e-12)


def test_the_example_draws_its_figure(synthetic, tmp_path):
    path = tmp_path / "model.json"
    path.write_text(json.dumps(synthetic().to_dict()))
    out = tmp_path / "tumble.png"
    result = subprocess.run([sys.executable, str(ROOT / "examples" / "basilisk_tumbling.py"),
                             "--model", str(path), "--out", str(out), "--rate-deg-s", "1.0",
                             "--max-steps", "250", "--shadow-after-s", "1.5"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert out.read_bytes()[:4] == b"\x89PNG"
    assert "frames valid" in result.stdout
    assert "frames in Earth's shadow" in result.stdout
