"""What a scene does not need costs nothing: the step time of each scene kind beside the same
scene run through the general step (gas + immersed boundary with stencils rebuilt every step + free
spheres with collisions).

    python benchmarks/scene_costs.py [--spheres 300] [--steps 4] [--repeats 7]

All on the 64 x 64 x 192 grid at d/6.5 of ``benchmarks/scaling.py`` (float32, one forcing pass),
N spheres of d = 1 mm on a lattice of spacing 1.05 d from the bottom (or, for "free spheres, no
contacts", spacing 1.6 d, so that no pair is within the contact search's reach). The general step
runs each specialised scene's physics where it can: fixed or prescribed spheres become free spheres
too heavy to move in the steps timed (rho_p = 1e12 kg/m^3, no gravity); the gas alone becomes a bed
of one sphere at rest; a granular bed keeps its gas. Each a jit-compiled scan of ``--steps`` steps
(compile apart); the two are called alternately for ``--repeats`` rounds, and the ratio is the
median of the per-round ratios. Writes benchmarks/results/scene_costs.json.
"""

from __future__ import annotations

import argparse
import copy
import json
import statistics
import sys
import time
from pathlib import Path

import jax  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scaling import _config, _scan_of  # noqa: E402

CELLS = (64, 64, 192)


def _scenes(n: int):
    bed = _config(CELLS, n)
    heavy = copy.deepcopy(bed)
    heavy["particles"].update(density=1e12, gravity=[0.0, 0.0, 0.0])
    rows = []
    one = _config(CELLS, 1)
    one["particles"].update(gravity=[0.0, 0.0, 0.0], density=1e12)
    rows.append(("gas only", _config(CELLS, 0), one))
    for motion in ("fixed", "prescribed"):
        c = copy.deepcopy(bed)
        c["particles"]["motion"] = motion
        if motion == "prescribed":
            c["particles"]["velocity"] = [0.0, 0.0, 0.0]
        rows.append((f"{motion} spheres", c, heavy))
    sparse = copy.deepcopy(bed)
    sparse["particles"]["lattice_spacing"] = 1.6
    rows.append(("free spheres, no contacts", sparse, sparse))
    rows.append(("full bed", bed, bed))
    gran = copy.deepcopy(bed)
    gran["fluid"]["enabled"] = False
    gran.pop("ib")
    rows.append(("granular (no gas)", gran, bed))
    return rows


def _pair(cfg, general, steps, rounds):
    """Both scans compiled, then ``rounds`` rounds of one call each, interleaved: the medians of the
    per-step times and the median of the per-round ratios general / specialised."""
    made = []
    for c in (cfg, general):
        fn, state, params = _scan_of(c, steps, noise=False)
        t0 = time.perf_counter()
        comp = fn.lower(state, params).compile()
        made.append((comp, state, params, time.perf_counter() - t0))
        jax.block_until_ready(comp(state, params))
    times = [[], []]
    for _ in range(rounds):
        for k, (comp, state, params, _) in enumerate(made):
            t0 = time.perf_counter()
            jax.block_until_ready(comp(state, params))
            times[k].append((time.perf_counter() - t0) / steps)
    ratio = statistics.median(g / s for s, g in zip(*times))
    return (made[0][3], statistics.median(times[0])), (made[1][3], statistics.median(times[1])), ratio


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spheres", type=int, default=300)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--repeats", type=int, default=7, help="interleaved rounds")
    ap.add_argument("--out", default="benchmarks/results/scene_costs.json")
    a = ap.parse_args(argv)
    out = []
    for name, cfg, general in _scenes(a.spheres):
        (sc, st), (gc, gt), ratio = _pair(cfg, general, a.steps, a.repeats)
        out.append({"scene": name, "ms_per_step": 1e3 * st, "general_ms_per_step": 1e3 * gt, "compile_s": sc,
                    "general_compile_s": gc, "general_over_specialised": ratio})
        print(f"{name:28s} {1e3 * st:9.2f} ms/step (compile {sc:5.1f} s)   general step {1e3 * gt:9.2f} ms "
              f"(compile {gc:5.1f} s)   x{ratio:.2f}", flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"cells": list(CELLS), "spheres": a.spheres, "rows": out}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
