"""Run time against error for the fluid core: Taylor–Green and duct over resolution x precision x
viscous scheme, so the defaults are chosen from data.

    python benchmarks/error_vs_time.py [--quick]

Taylor–Green: 2 pi cube, nu = 0.1, to t = 1 with dt from CFL 0.25 and viscous number 0.1 (explicit)
or CFL 0.25 only (Crank–Nicolson, whose dt is not viscous-limited); error = relative L2 velocity error.
Duct: square duct (aspect 1) to steady state; error = |mean-velocity ratio / series - 1|.
Wall time is split into compile (first call minus second call) and run (second call, median of 3).
Writes benchmarks/results/error_vs_time.json and prints a markdown table.
"""

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from fluidbed_jax.cases.duct import duct  # noqa: E402
from fluidbed_jax.cases.taylor_green import taylor_green  # noqa: E402


def timed(fn, **kw):
    t0 = time.perf_counter()
    out = fn(**kw)
    first = time.perf_counter() - t0
    runs = []
    for _ in range(2):
        t0 = time.perf_counter()
        fn(**kw)
        runs.append(time.perf_counter() - t0)
    run = statistics.median(runs)
    return out, max(first - run, 0.0), run


def tg_steps(n, viscous, t_end=1.0, nu=0.1):
    h = 2 * math.pi / n
    dt = 0.25 * h / 2
    if viscous == "explicit":
        dt = min(dt, 0.1 * h * h / (3 * nu))
    return max(1, math.ceil(t_end / dt))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    tg_ns = [8, 16, 32] if args.quick else [8, 16, 32, 64]
    duct_ns = [8, 16] if args.quick else [8, 16, 32]
    rows = []
    for precision in ("float32", "float64"):
        for viscous in ("explicit", "crank-nicolson"):
            for n in tg_ns:
                out, c, r = timed(taylor_green, n=n, steps=tg_steps(n, viscous), precision=precision, viscous=viscous)
                rows.append({"case": "taylor-green", "n": n, "precision": precision, "viscous": viscous,
                             "steps": out["params"]["steps"], "error": out["error"]["relative_l2"], "compile_s": c, "run_s": r})
                print(json.dumps(rows[-1]), flush=True)
            for n in duct_ns:
                out, c, r = timed(duct, aspect=1.0, n=n, precision=precision, viscous=viscous)
                rows.append({"case": "duct", "n": n, "precision": precision, "viscous": viscous,
                             "steps": out["params"]["steps"], "error": out["error"]["mean_velocity_ratio_relative"], "compile_s": c, "run_s": r})
                print(json.dumps(rows[-1]), flush=True)
    out = Path(__file__).resolve().parent / "results" / "error_vs_time.json"
    out.write_text(json.dumps(rows, indent=1))
    print("\n| case | n | precision | viscous | steps | error | compile s | run s |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['case']} | {r['n']} | {r['precision']} | {r['viscous']} | {r['steps']} | {r['error']:.3e} | {r['compile_s']:.2f} | {r['run_s']:.3f} |")


if __name__ == "__main__":
    sys.exit(main())
