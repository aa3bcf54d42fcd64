"""A slowly tumbling spacecraft in low Earth orbit whose fine sun sensor is a sunstrip
error model (Basilisk), flying into Earth's shadow.

    python examples/basilisk_tumbling.py --model model.json --out tumble.png

The spacecraft (a free spherical body in a 500 km circular orbit; Earth from Basilisk's
``planetEphemeris``, the Sun at the origin, Earth's shadow from its ``eclipse`` module)
starts with the Sun beyond one edge of the field and turns so that the Sun crosses the
whole field; the sensor module (:class:`sunstrip.gnc.basilisk.SunstripFss`) runs every
frame. The orbit is placed so that it enters Earth's penumbra after ``--shadow-after-s``
seconds (default three quarters of the way through the sweep; ``--no-shadow``: noon, in
sunlight throughout), and the sensor then reports no Sun (flag 64 in the penumbra, 1 in
the umbra). The figure: the measured minus the true angle against time, against the
true angle at the output's time tag (the exposure: the model's error) and at the output
(what the control loop sees: plus the rate times the latency), with the times the Sun
crosses the field's edges and the truncated zones marked, and the penumbra and umbra
shaded. Needs the ``[gnc]`` extra (``pip install -e '.[gnc]'``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from scenes.units import ARCSEC


def true_angles(run: dict) -> np.ndarray:
    """The true angles in S of every recorded step, (T, 2) rad."""
    from Basilisk.utilities import RigidBodyKinematics

    r = run["sun_N"] - run["r_BN_N"]
    s_n = r / np.linalg.norm(r, axis=1, keepdims=True)
    s_b = np.stack([np.asarray(RigidBodyKinematics.MRP2C(s)) @ v
                    for s, v in zip(run["sigma_BN"], s_n, strict=True)])
    return run["module"].sensor.true_angles(s_b)[0]


def crossings(t: np.ndarray, angle_deg: np.ndarray, levels) -> list[float]:
    """Times at which ``angle_deg`` passes each level (linear between steps)."""
    out = []
    for level in levels:
        d = angle_deg - level
        for k in np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0):
            out.append(float(t[k] - d[k] * (t[k + 1] - t[k]) / (d[k + 1] - d[k])))
    return out


def spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """The time intervals where ``mask`` holds."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return [(float(t[a]), float(t[min(b, len(t) - 1)])) for a, b in edges.reshape(-1, 2)]


def plot(run: dict, out: Path) -> dict:
    """Draw the figure; return what it shows in numbers."""
    model = run["module"].sensor.model
    t = run["time_s"]
    true = true_angles(run)
    # the true angle at each output's time tag (the exposure it carries)
    at_tag = np.clip(np.searchsorted(t, run["time_tag_s"] - 1e-9), 0, len(t) - 1)
    sf = run["shadow_factor"]
    axes = model.axes_measured
    fig, panels = plt.subplots(len(axes), 1, figsize=(9, 3.4 * len(axes)), squeeze=False)
    stats = {}
    for ax, name in zip(panels[:, 0], axes, strict=True):
        col = "xy".index(name)
        valid = run["valid"][:, col]
        measured = np.where(valid, run["angle_rad"][:, col], np.nan)
        at_exposure = measured - true[at_tag, col]
        at_output = measured - true[:, col]
        ax.plot(t, at_output / ARCSEC, ".", ms=2, color="0.6",
                label="against the true angle at the output (incl. latency)")
        ax.plot(t, at_exposure / ARCSEC, ".", ms=2, color="C0",
                label="against the true angle at the exposure (time tag)")
        axis = model.axes[name]
        deg = np.rad2deg(true[:, col])
        for x in crossings(t, deg, axis.field_deg):
            ax.axvline(x, color="C3", lw=1)
        for zone in axis.truncated_deg:
            for x in crossings(t, deg, zone):
                ax.axvline(x, color="C1", lw=0.8, ls="--")
        for mask, shade, label in (((sf > 0) & (sf < 1), "0.85", "penumbra"),
                                   (sf <= 0, "0.6", "umbra")):
            for a, b in spans(t, mask):
                ax.axvspan(a, b, color=shade, alpha=0.5, lw=0, label=f"Earth's {label}")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"measured - true, angle_{name} (arcsec)")
        ax.set_title(f"axis {name}: field {axis.field_deg[0]:.3f}..{axis.field_deg[1]:.3f} "
                     "deg (red), truncated zones (orange), Earth's shadow (grey)", fontsize=9)
        handles, labels = ax.get_legend_handles_labels()
        keep = dict(zip(labels, handles, strict=True))
        ax.legend(keep.values(), keep.keys(), fontsize=8, loc="upper right")
        e = at_exposure[np.isfinite(at_exposure)] / ARCSEC
        stats[name] = {"valid_steps": int(valid.sum()), "steps": len(t),
                       "rms_error_arcsec": float(np.sqrt(np.mean(e**2))) if e.size else None}
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return stats


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", type=Path, required=True, help="sunstrip error model JSON")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    p.add_argument("--rate-deg-s", type=float, default=0.05,
                   help="tumble rate about the sensor's y axis")
    p.add_argument("--margin-deg", type=float, default=0.1,
                   help="start and end this far beyond the field's edges")
    p.add_argument("--seed", type=int, default=1, help="the measurement generator's seed")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many frames")
    p.add_argument("--shadow-after-s", type=float, default=None,
                   help="enter Earth's penumbra this many seconds after the start (default "
                        "three quarters of the run; negative: start in the shadow)")
    p.add_argument("--no-shadow", action="store_true",
                   help="start at orbit noon: sunlight throughout")
    args = p.parse_args(argv)
    try:
        from sunstrip.gnc.basilisk import (
            PAYLOAD_ERROR,
            fly_tumble,
            orbit_rate_deg_s,
            shadow_edges_deg,
        )
        from sunstrip.gnc.model import load_model
    except ImportError as exc:
        print(f"error: Basilisk is not installed ({exc}); pip install -e '.[gnc]'",
              file=sys.stderr)
        return 2
    from sunstrip.datasets import DatasetError

    try:
        model = load_model(args.model)
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not 0 < args.rate_deg_s < 90 or args.margin_deg < 0:
        print("error: --rate-deg-s must be in (0, 90) and --margin-deg >= 0", file=sys.stderr)
        return 2
    lo, hi = model.axes["x"].field_deg
    sweep = hi - lo + 2 * args.margin_deg
    period_s = model.timing.frame_period_ms / 1000
    steps = int(sweep / args.rate_deg_s / period_s) + 1
    if args.max_steps:
        steps = min(steps, args.max_steps)
    penumbra_deg = shadow_edges_deg()[0]
    after_s = 0.75 * (steps - 1) * period_s if args.shadow_after_s is None else args.shadow_after_s
    phase_deg = 180.0 if args.no_shadow else penumbra_deg - after_s * orbit_rate_deg_s()
    # the Sun moves in S by minus the body rate: a turn about +y moves angle_x down
    start_y = 0.25 * (model.cross_field_deg or model.axes["y"].field_deg)[1]
    run = fly_tumble(model, steps=steps,
                     rate_deg_s=(0.1 * args.rate_deg_s, args.rate_deg_s, 0.0),
                     start_deg=(hi + args.margin_deg, start_y), seed=args.seed,
                     phase_deg=phase_deg)
    stats = plot(run, args.out)
    for name, s in stats.items():
        rms = s["rms_error_arcsec"]
        print(f"axis {name}: {s['valid_steps']} of {s['steps']} frames valid, error against "
              "the exposure's true angle " + (f"{rms:.3f}\" rms" if rms is not None
                                               else "n/a"))
    sf = run["shadow_factor"]
    print(f"{int((sf < 1).sum())} of {len(sf)} frames in Earth's shadow "
          f"({int(((sf > 0) & (sf < 1)).sum())} penumbra, {int((sf <= 0).sum())} umbra)")
    if PAYLOAD_ERROR:
        print(f"note: {PAYLOAD_ERROR}; the output was read from SunstripFss.history")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
