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
from pathlib import Path


from fluidbed_jax.cases import suspension
from fluidbed_jax.cases.suspension import frozen_drag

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
    rows = []
    for at in a.at:
        f = frozen_drag(r, at, a.window)
        rows.append({"phi": a.phi, "re": a.re, "d_over_dx": r["params"]["d_over_dx"], "spheres": a.spheres, "seed": a.seed,
                     "t": f["t"], "window_s": a.window, "static_over_beetstra": f["static_over_beetstra"],
                     "moving_over_beetstra": f["moving_over_beetstra"],
                     "moving_run_mean_over_beetstra": r["measured"]["F"] / r["reference"]["beetstra"], "converged": f["converged"]})
        print(f"t = {f['t']:.3f} s: frozen static {f['static_over_beetstra']:.3f}, moving (±{a.window:g} s) "
              f"{f['moving_over_beetstra']:.3f} x Beetstra")
    with open(ROOT / "benchmarks" / "results" / "suspension_frozen.jsonl", "a") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
