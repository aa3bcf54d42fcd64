"""Reference CTI trails from arcticpy, for tests/detector/test_cti.py.

arcticpy 2.6 (the arCTIc readout model, Massey et al. 2014) pins ``numpy ~= 1.21`` and
its compiled wrapper is built against numpy 1.x: it cannot share this project's numpy 2
(installed with ``--no-deps`` beside numpy 2.4 it fails on import, "numpy.dtype size
changed"). So :mod:`detector.cti` transcribes its algorithm, and this script makes the
reference it is tested against, in two steps:

1. ``.venv/bin/python tools/arctic_reference.py strips OUT.json`` (this project's venv):
   the strips: a rendered frame of ``feng1987_mono`` (two stage angles, the
   deterministic integrator) as mean electrons per pixel through the detector chain,
   a lone charge packet, and a faint ramp; with the trap sets and readout settings.
2. ``ARCTIC/bin/python tools/arctic_reference.py trails OUT.json FIXTURE.json`` in a
   venv with arcticpy, e.g. ``python3 -m venv ARCTIC && ARCTIC/bin/pip install
   arcticpy==2.6 matplotlib scipy`` (numpy 1.26; arcticpy needs GSL: Debian's
   ``libgsl-dev``, and imports matplotlib and scipy without declaring them): each
   case's trail by ``arcticpy.add_cti``, written with the arcticpy and numpy versions.

The fixture, tests/detector/data/arctic_reference.json, was made so (arcticpy 2.6,
numpy 1.26.4, Python 3.11). Watermark pruning is off in the reference
(``parallel_prune_frequency = 0``), as in :mod:`detector.cti`.
"""

from __future__ import annotations

import json
import sys

import numpy as np

#: (density per pixel, release timescale in transfers) per species, per trap set.
TRAP_SETS = {"acs_like": [[0.17 * 4.0, 0.74], [0.45 * 4.0, 7.70], [0.38 * 4.0, 37.0]],
             "one_dense": [[25.0, 3.0]]}
#: (strip, trap set, express, prescan offset, readout end, well fill power).
CASES = [("rendered", "acs_like", 5, 0, "last", 0.478),
         ("rendered", "one_dense", 0, 0, "last", 0.478),
         ("rendered", "acs_like", 2, 3, "first", 0.6),
         ("packet", "acs_like", 0, 0, "last", 0.478),
         ("packet", "one_dense", 5, 4, "first", 0.478),
         ("faint", "acs_like", 5, 0, "last", 0.478),
         ("faint", "one_dense", 1, 0, "first", 0.3)]
FULL_WELL_E = 500_000.0


def make_strips() -> dict[str, list[float]]:
    """The strips, mean electrons per pixel (this project's venv)."""
    from detector.model import conversion, signal_dn
    from render.sweep import render_sweep
    from scenes.load import load_scene, replace

    scene = replace(load_scene("feng1987_mono"),
                    {"sweep.count": 2, "sweep.start_deg": 0.0, "sweep.stop_deg": 0.5,
                     "render.spp": 4})
    frames = render_sweep(scene)
    conv = conversion(scene.operating_detector, scene.ccd, scene.sun.wavelength_nm)
    rendered = signal_dn(frames[1:2], conv)[0].astype(np.float64) * conv.gain_e_per_dn
    n = scene.ccd.n_pixels
    packet = np.zeros(n)
    packet[n // 3] = 8.0e4
    faint = np.linspace(0.0, 40.0, n)
    return {"rendered": rendered.tolist(), "packet": packet.tolist(), "faint": faint.tolist()}


def make_trails(strips: dict[str, list[float]]) -> dict:
    """arcticpy's trail of each case (a venv with arcticpy)."""
    import arcticpy as ac

    out = []
    for strip, traps, express, offset, end, beta in CASES:
        x = np.array(strips[strip], np.float64)
        column = (x[::-1] if end == "last" else x)[:, None]  # arCTIc reads out past row 0
        trailed = ac.add_cti(
            column, parallel_traps=[ac.TrapInstantCapture(density=d, release_timescale=t)
                                    for d, t in TRAP_SETS[traps]],
            parallel_ccd=ac.CCD(full_well_depth=FULL_WELL_E, well_notch_depth=0.0,
                                well_fill_power=beta),
            parallel_roe=ac.ROE(), parallel_express=express, parallel_window_offset=offset,
            parallel_prune_frequency=0, verbosity=0)[:, 0]
        out.append({"strip": strip, "traps": TRAP_SETS[traps], "express": express,
                    "prescan_pixels": offset, "readout_end": end, "well_fill_power": beta,
                    "full_well_depth_e": FULL_WELL_E,
                    "trailed_e": (trailed[::-1] if end == "last" else trailed).tolist()})
    return {"arcticpy": ac.__version__ if hasattr(ac, "__version__") else "2.6",
            "numpy": np.__version__, "strips": strips, "cases": out}


def main(argv: list[str]) -> None:
    if argv[:1] == ["strips"] and len(argv) == 2:
        with open(argv[1], "w") as f:
            json.dump(make_strips(), f)
    elif argv[:1] == ["trails"] and len(argv) == 3:
        with open(argv[1]) as f:
            data = make_trails(json.load(f))
        with open(argv[2], "w") as f:
            json.dump(data, f, indent=1)
    else:
        sys.exit("usage: arctic_reference.py strips OUT.json | trails OUT.json FIXTURE.json")


if __name__ == "__main__":
    main(sys.argv[1:])
