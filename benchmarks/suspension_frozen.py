"""The freely evolving suspension's configurations frozen into static arrays: does the moving drag
follow the static drag of the spheres' instantaneous arrangement?

    python benchmarks/suspension_frozen.py --phi 0.3 --re 20 --d-over-dx 8 --spheres 27 --seed 1 --time 0.4 \\
        --at 0.3 0.4

Runs ``fluidbed validate suspension`` with the given state (the carried default, dt = 1e-5 s), keeps
the sphere centres after each chunk, and at each time of ``--at`` solves the steady flow through
the same spheres held fixed (``fluidbed validate random-array``'s solver, the same grid, kernel and
retraction, the flow turned from z to x). Prints, per time, the static drag of the frozen
configuration and the moving drag of the chunks within ``--window`` of it, both over Beetstra's
F(phi, Re); appends the rows to ``benchmarks/results/suspension_frozen.jsonl``.
"""

import argparse
import json
import math
from pathlib import Path

import numpy as np

from fluidbed_jax.cases import suspension
from fluidbed_jax.cases._arrays import steady_periodic

ROOT = Path(__file__).resolve().parent.parent


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phi", type=float, default=0.3)
    ap.add_argument("--re", type=float, default=20.0)
    ap.add_argument("--d-over-dx", type=float, default=8.0)
    ap.add_argument("--spheres", type=int, default=27)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--time", type=float, default=0.4)
    ap.add_argument("--at", type=float, nargs="+", default=[0.3, 0.4], help="times (s) whose configurations are frozen")
    ap.add_argument("--window", type=float, default=0.01, help="half-width (s) of the moving drag's mean around each time")
    a = ap.parse_args()
    r = suspension(phi=a.phi, re=a.re, d_over_dx=a.d_over_dx, spheres=a.spheres, seed=a.seed, time=a.time,
                   keep_positions=True)
    par, beetstra = r["params"], r["reference"]["beetstra"]
    L, n, t = par["box_over_d"], par["cells"], r["positions_time"]
    mu = 1.0 / a.re  # the static solver's units: d = 1, rho = 1, U = 1
    rows = []
    for at in a.at:
        k = int(np.argmin(np.abs(t - at)))
        x = (r["positions"][k][:, [2, 0, 1]] / 1e-3) % L  # the suspension flows along z, the solver along x
        st = steady_periodic(x, 0.5, (L, L, L), (n, n, n), density=1.0, viscosity=mu, velocity=1.0, kernel=par["kernel"],
                             retraction=par["retraction"], iterations=par["mdf"], scheme=par["scheme"], dtype=par["precision"],
                             tol=1e-4, cfl=0.25)
        static = (1.0 - a.phi) * st["force_mean"] / (3.0 * math.pi * mu) / beetstra
        near = np.abs(t - 0.5 * (t[1] - t[0]) - t[k]) <= a.window  # chunk centres within the window
        moving = float(np.mean(r["F_chunks"][near])) / beetstra
        rows.append({"phi": a.phi, "re": a.re, "d_over_dx": par["d_over_dx"], "spheres": a.spheres, "seed": a.seed,
                     "t": float(t[k]), "window_s": a.window, "static_over_beetstra": static, "moving_over_beetstra": moving,
                     "moving_run_mean_over_beetstra": r["measured"]["F"] / beetstra, "converged": st["converged"]})
        print(f"t = {t[k]:.3f} s: frozen static {static:.3f}, moving (±{a.window:g} s) {moving:.3f} x Beetstra")
    with open(ROOT / "benchmarks" / "results" / "suspension_frozen.jsonl", "a") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
