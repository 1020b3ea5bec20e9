"""The paper's bed in CFD-DEM: closure, gas-cell size, porosity mapping and drag factor, side by side.

    python benchmarks/cfddem_variants.py [--config configs/paper_bed_cfddem.toml] [--steps 100000]
        [--only NAME ...] [--t-start 0.2] [--t-end T] [--table-only] [--out benchmarks/results/cfddem_variants.json]

Each variant is the config with a few keys changed (``VARIANTS``), run as ``runs/<config name>_<variant>.h5``:
a missing run file is started, one short of ``--steps`` is continued from its checkpoint (``--restart``),
so the sweep can be stopped and resumed. The table gives, over ``--t-start <= t <= --t-end`` (one window
for runs of different lengths), the mean bed height
2<z> with its standard deviation, the 99 % height, the bed porosity, the pressure drop over the bed's
buoyant weight, the oscillation's period (spectral peak and mean-crossing cycles) and rms amplitude,
and the cost per simulated second, from ``fluidbed_jax.analysis.bed_statistics`` and each run's
wall time. The paper's unresolved DEM bed: 26.2 mm; its DNS: 29.0 mm.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import h5py
import numpy as np

import fluidbed_jax as fb
from fluidbed_jax.analysis import bed_statistics

# name -> config changes. "beetstra" is the config itself (trilinear mapping, 5 x 2 x 14 cells of ~3 d).
VARIANTS = {
    "beetstra": {},
    "ergun": {"cfd_dem.closure": "ergun_wen_yu"},
    "c6": {"domain.cells": [6, 2, 17]},  # 2.5 x 2.8 x 2.5 d
    "c4": {"domain.cells": [4, 2, 11]},  # 3.7 x 2.8 x 3.8 d
    "pcm": {"cfd_dem.mapping": "pcm"},
    "gauss": {"cfd_dem.mapping": "gaussian", "cfd_dem.smoothing_length": 0.0015},
    "scale1.21": {"cfd_dem.drag_scale": 1.21},  # 1 / the Eq. 1 ratio of the moving suspension at d/8
    "scale1.49": {"cfd_dem.drag_scale": 1.49},  # 1 / the paper's 0.67
    "scale2.02": {"cfd_dem.drag_scale": 2.02},  # 1 / the d/6.5 DNS's own Eq. 1 ratio (Beetstra 0.496)
    # the same in the tall DNS's box (62.8 mm, 21 cells of 2.99 mm), from the same packing (init = "file":
    # a "packed" start would settle anew in the taller box and replace the shared packing file)
    "scale2.02_tall": {"cfd_dem.drag_scale": 2.02, "domain.size": [0.0147692307692307692, 0.00553846153846153846,
                                                                   0.0627692307692307692],
                       "domain.cells": [5, 2, 21], "particles.init": "file"},
}


def _last_step(path: Path) -> int:
    try:
        with h5py.File(path, "r", locking=False) as h:
            return int(np.asarray(h["diag_step"])[-1])
    except (OSError, KeyError):
        return -1


def run_variant(cfg, name, path, steps):
    done = _last_step(path)
    if done >= steps:
        return None
    c = cfg.replace({**VARIANTS[name], "run.name": f"{cfg.run.name}_{name}", "run.steps": steps})
    t0 = time.perf_counter()
    fb.run(c, path, restart=path if done >= 0 else None, progress=False)
    return time.perf_counter() - t0, steps - max(done, 0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="configs/paper_bed_cfddem.toml")
    ap.add_argument("--steps", type=int, default=100000)
    ap.add_argument("--only", nargs="+", choices=sorted(VARIANTS), default=None)
    ap.add_argument("--t-start", type=float, default=0.2)
    ap.add_argument("--t-end", type=float, default=None, help="end of the window (s); default: each run's end")
    ap.add_argument("--runs", default="runs")
    ap.add_argument("--table-only", action="store_true")
    ap.add_argument("--out", default="benchmarks/results/cfddem_variants.json")
    a = ap.parse_args(argv)
    cfg = fb.load_config(a.config)
    names = a.only or list(VARIANTS)
    out = Path(a.out)
    results = json.loads(out.read_text()) if out.is_file() else {}
    for name in names:
        path = Path(a.runs) / f"{cfg.run.name}_{name}.h5"
        if not a.table_only:
            timing = run_variant(cfg, name, path, a.steps)
            if timing is not None:
                results.setdefault(name, {})["wall_s_per_simulated_s"] = timing[0] / (timing[1] * cfg.run.dt)
        if _last_step(path) <= 0:
            continue
        stats = bed_statistics(path, t_start=a.t_start, t_end=a.t_end)
        results.setdefault(name, {}).update(changes=VARIANTS[name], run=str(path), stats=stats)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(results, indent=1))
    window = f"{a.t_start} <= t <= {a.t_end}" if a.t_end is not None else f"t >= {a.t_start}"
    print(f"over {window} s; the paper: DEM 26.2 mm, DNS 29.0 mm")
    print("| variant | changes | t (s) | 2<z> (mm) | 99 % height (mm) | porosity | dp / weight | period, spectral / crossings (s) | rms of 2<z> (mm) | h per simulated s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        r = results.get(name)
        if not r or "stats" not in r:
            continue
        s = r["stats"]
        m, sd = s["mean"], s["std"]
        per = "/".join("—" if s[k] is None else f"{s[k]:.3f}" for k in ("bed_height_period_s", "bed_height_period_crossings_s"))
        cost = r.get("wall_s_per_simulated_s")
        ch = ", ".join(f"{k}={v}" for k, v in r["changes"].items()) or "the config"
        print(f"| {name} | {ch} | {s['t_start']:.2f}–{s['t_end']:.2f} | {1e3 * m['bed_height_mean']:.2f} ± {1e3 * sd['bed_height_mean']:.2f} | "
              f"{1e3 * m['bed_height_99']:.2f} | {m['bed_porosity']:.3f} | {s['pressure_drop_over_weight']:.3f} | {per} | "
              f"{1e3 * s['bed_height_rms']:.2f} | {'' if cost is None else f'{cost / 3600:.2f}'} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
