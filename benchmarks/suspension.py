"""Freely evolving suspensions at the paper's bed-average state against static arrays of the same spheres.

    python benchmarks/suspension.py [--phi 0.437] [--re 33.3] [--d-over-dx 8 10] [--seeds 3] [--first-seed 0]
        [--spheres 64] [--time 0.3] [--dt 1e-5] [--scheme carried] [--out benchmarks/results/suspension.jsonl]

Each (scheme, d/dx, seed) is one ``fluidbed validate suspension`` run (float32, one forcing pass,
dt = 1e-5 s unless ``--dt`` is given, the retraction calibrated at the d/h for ``carried`` and 0.3 h for ``direct``, means
over the second half of ``--time``), appended to ``--out`` as a JSON line (rows without a scheme are
the direct scheme's); rows already there are skipped, so the sweep continues where it stopped. Seeds ``--first-seed`` … ``--seeds`` - 1 run
here, so that two processes (one per core) can share a sweep and append to the same file. The
seeds start from the same random arrays as ``benchmarks/static_arrays.py`` (same phi, spheres and
seed), so the table sets the moving suspension's drag beside the static array's of the same
scheme, retraction, d/dx and seed at the U dt/h nearest the suspension's U_s dt / h:
for ``carried`` from ``benchmarks/ib_convergence.py``'s rows, for ``direct`` from ``--static``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from fluidbed_jax.cases.suspension import D, MU, RHO_F, suspension


def _rows(path: Path) -> list:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.is_file() else []


def _forcing(r):
    return r["params"].get("scheme", "direct")


def _scheme(r):
    """The forcing scheme, and for carried rows made before the inner fluid's integral followed the
    spheres (no ``inner_fluid`` key) "carried, fixed-volume inner"."""
    s = _forcing(r)
    return s + ", fixed-volume inner" if s == "carried" and "inner_fluid" not in r["params"] else s


def _static_match(r, static):
    """The static row of the same scheme, passes, retraction, target d/dx and seed as the suspension row
    ``r``, at the U dt/h nearest the suspension's (``None`` where there is none)."""
    p = r["params"]
    x = p["dt"] * p["re"] * MU / (RHO_F * D) * p["d_over_dx"] / D  # U_s dt / h
    same = [s for s in static if _forcing(s) == _forcing(r) and s["params"]["target_d_over_dx"] == p["target_d_over_dx"]
            and s["params"]["seed"] == p["seed"] and s["params"]["mdf"] == p["mdf"]
            and abs(s["params"]["retraction"] - p["retraction"]) < 1e-6]
    return min(same, key=lambda s: abs(s["params"].get("u_dt_over_h", 0.083) - x), default=None)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phi", type=float, default=0.437)
    ap.add_argument("--re", type=float, default=33.3)
    ap.add_argument("--d-over-dx", type=float, nargs="+", default=[8.0, 10.0])
    ap.add_argument("--seeds", type=int, default=3, help="seeds 0 .. SEEDS - 1 make the table")
    ap.add_argument("--first-seed", type=int, default=0, help="run seeds from this one on (the table has them all)")
    ap.add_argument("--spheres", type=int, default=64)
    ap.add_argument("--time", type=float, default=0.3)
    ap.add_argument("--dt", type=float, default=1e-5, help="s (the beds' 1e-5 s; finer grids than d/13 need less: CFL)")
    ap.add_argument("--out", default="benchmarks/results/suspension.jsonl")
    ap.add_argument("--scheme", default="carried", choices=["carried", "direct"])
    ap.add_argument("--static", nargs="+", default=["benchmarks/results/static_arrays.jsonl", "benchmarks/results/ib_convergence.jsonl"],
                    help="static-array rows to compare with")
    ap.add_argument("--table-only", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out)
    rows = _rows(out)
    rows = [r for r in rows if r["params"]["spheres"] == a.spheres and round(r["params"]["phi"], 6) == round(a.phi, 6)]
    done = {(_scheme(r), r["params"]["target_d_over_dx"], r["params"]["seed"], r["params"]["dt"]) for r in rows}
    if not a.table_only:
        out.parent.mkdir(parents=True, exist_ok=True)
        for res in a.d_over_dx:
            for seed in range(a.first_seed, a.seeds):
                if (a.scheme, res, seed, a.dt) in done:
                    continue
                r = suspension(phi=a.phi, re=a.re, d_over_dx=res, spheres=a.spheres, seed=seed, time=a.time, dt=a.dt,
                               scheme=a.scheme)
                r["params"]["scheme"] = a.scheme
                r["params"]["target_d_over_dx"] = res
                rows.append(r)
                with out.open("a") as fh:
                    fh.write(json.dumps(r) + "\n")
                m = r["measured"]
                print(f"{a.scheme} d/dx {r['params']['d_over_dx']:.2f} seed {seed}: F = {m['F']:.3f} +- {m['F_standard_error']:.3f}, "
                      f"F/W = {m['force_over_weight']:.3f}, ratio_eq1 = {m['ratio_eq1']:.3f}, "
                      f"T/U_s^2 = {m['granular_temperature_over_us2']:.2e} ({r['wall_s']:.0f} s)", flush=True)
    static = [r for f in a.static for r in _rows(Path(f))
              if r["params"]["spheres"] == a.spheres and round(r["params"]["phi"], 6) == round(a.phi, 6)]
    print("| scheme | d/dx | dt (s) | retraction (h) | seeds | F (moving) | F (static, same seeds) | static U dt/h | "
          "moving / static | F/W | ratio_eq1 (Beetstra) | T / U_s^2 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for scheme, res, dt in sorted({(_scheme(r), r["params"]["target_d_over_dx"], r["params"]["dt"]) for r in rows}):
        rs = [r for r in rows if _scheme(r) == scheme and r["params"]["target_d_over_dx"] == res and r["params"]["dt"] == dt]
        f = np.array([r["measured"]["F"] for r in rs])
        se = np.std(f, ddof=1) / math.sqrt(len(f)) if len(f) > 1 else math.nan
        st = [_static_match(r, static) for r in rs]
        fs = np.array([s["measured"]["F"] for s in st if s is not None])
        xs = sorted({round(s["params"].get("u_dt_over_h", 0.083), 4) for s in st if s is not None})
        pair = np.array([r["measured"]["F"] / s["measured"]["F"] for r, s in zip(rs, st) if s is not None])
        col = lambda k: np.mean([r["measured"][k] for r in rs])  # noqa: E731
        ps = f"{np.mean(fs):.2f} ({fs.size})" if fs.size else "n/a"
        pm = f"{np.mean(pair):.3f} +- {np.std(pair, ddof=1) / math.sqrt(pair.size):.3f}" if pair.size > 1 else "n/a"
        print(f"| {scheme} | {rs[0]['params']['d_over_dx']:.2f} | {dt:.3g} | {rs[0]['params']['retraction']:.3f} | {len(rs)} | "
              f"{np.mean(f):.2f} +- {se:.2f} | {ps} | {', '.join(map(str, xs)) or 'n/a'} | {pm} | "
              f"{col('force_over_weight'):.3f} | {col('ratio_eq1'):.3f} | {col('granular_temperature_over_us2'):.2e} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
