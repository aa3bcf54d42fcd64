"""Benchmark: the CTI readout (detector/cti.py), batched across strips, against the
one-strip loop it replaced.

Prints, in one run, the time per 150-pixel strip of

* the one-strip loop (the baseline: ``cti_ledger(..., batched=False)``, the pure-Python
  watermark code that was the only path before, strip after strip), and
* the batched readout (``cti_ledger(..., batched=True)``) on 1, 16, 32, 128 and
  ``--strips`` strips,

for the ``feng1987_mono`` preset aged 10 years at the LEO example (its traps from
``detector.ageing.cti_model``, express 5), on its rendered reference strip
(tests/detector/data/arctic_reference.json) rolled to a different position per strip,
and whether the two paths agree to the bit on the baseline's strips.

Usage: python benchmarks/ageing.py [--strips N] [--baseline-strips M] [--repeats R]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from detector.ageing import cti_model, exposure_dose  # noqa: E402
from detector.cti import CtiModel, cti_ledger  # noqa: E402
from scenes.load import load_scene, replace  # noqa: E402


def _setup(n_strips: int) -> tuple[np.ndarray, CtiModel]:
    scene = replace(load_scene("feng1987_mono"), {"ageing.enabled": True,
                                                   "ageing.mission_years": 10.0,
                                                   "ageing.environment": "leo"})
    _, fluence = exposure_dose(scene.ageing)
    model = cti_model(scene.ageing, scene.ccd, scene.operating_detector, fluence)
    ref = json.loads((ROOT / "tests/detector/data/arctic_reference.json").read_text())
    strip = np.array(ref["strips"]["rendered"])
    shifts = np.linspace(-50, 50, n_strips).round().astype(int)
    return np.array([np.roll(strip, s) for s in shifts]), model


def _best_s(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--strips", type=int, default=901)
    p.add_argument("--baseline-strips", type=int, default=20)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    strips, model = _setup(args.strips)
    base = strips[:: max(1, args.strips // args.baseline_strips)][: args.baseline_strips]
    same = np.array_equal(cti_ledger(base, model, batched=False)[0],
                          cti_ledger(base, model, batched=True)[0])
    print(f"traps {[round(t.density_per_pixel, 4) for t in model.traps]} per pixel, "
          f"express {model.express}, {strips.shape[1]} pixels")
    print(f"bit-identical on the baseline's {len(base)} strips: {same}")
    t_old = _best_s(lambda: cti_ledger(base, model, batched=False), args.repeats) \
        / len(base)
    print(f"{'path':<34}{'strips':>8}{'ms / strip':>12}{'speed-up':>10}")
    print(f"{'one-strip loop (baseline)':<34}{len(base):>8}{1e3 * t_old:>12.3f}{1.0:>10.1f}")
    for n in sorted({1, 16, 32, 128, args.strips}):
        t = _best_s(lambda n=n: cti_ledger(strips[:n], model, batched=True), args.repeats) / n
        print(f"{'batched readout':<34}{n:>8}{1e3 * t:>12.3f}{t_old / t:>10.1f}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
