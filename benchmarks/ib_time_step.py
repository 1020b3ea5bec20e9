"""Why the direct-forcing drag depends on the time step, and the carried scheme's drag does not.

    python benchmarks/ib_time_step.py [--d-over-dx 8] [--seed 0] [--u-dt-over-h 0.02 0.04 0.083 0.12]
        [--out benchmarks/results/ib_time_step.jsonl] [--figure benchmarks/figures/ib_time_step.png]

A static random array (phi = 0.437, Re = 33.3, 64 spheres, r_d = 0.3 h, roma3, float32) is run to a
steady state for each forcing (direct with 1 and 3 passes, carried with 1 pass), each U dt/h, and
two drivings:

* ``hold``: the box-mean velocity held at U by a uniform shift (the periodic validation cases; for
  the direct scheme the shift comes after the projection, as it always has, for the carried
  scheme before the correcting passes);
* ``body-force``: a fixed uniform body force, nothing acting after the forcing (the setting of a
  bed); the superficial velocity is then the box mean reached, and the drag is compared with
  Beetstra at the Reynolds number it gives.

Each row holds F_DNS / F_Beetstra (convention A) and the marker slip left after the last step,
|V_l - I[u](X_l)| over the markers (rms and max, in units of U). Rows already in ``--out`` are not
rerun. The figure plots both against U dt/h.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from fluidbed_jax.cases._arrays import steady_periodic
from fluidbed_jax.cases.random_array import random_array_positions
from fluidbed_jax.closures import beetstra
from fluidbed_jax.ib.transfer import interpolate_all

PHI, RE, SPHERES = 0.437, 33.3, 64
FORCINGS = (("direct", 1), ("direct", 3), ("carried", 1))


def run_point(d_over_dx, seed, scheme, passes, drive, x):
    pos, L = random_array_positions(SPHERES, PHI, seed, 1.0)
    n = max(8, round(d_over_dx * L))
    mu, eps = 1.0 / RE, 1.0 - PHI
    g = None
    if drive == "body-force":  # the force balance at Beetstra's drag: U then comes out near 1
        f_total = float(beetstra(eps, RE)) * 3 * math.pi * mu / eps
        g = SPHERES * f_total / L**3
    base = {"target_d_over_dx": d_over_dx, "seed": seed, "scheme": scheme, "passes": passes, "drive": drive, "u_dt_over_h": x}
    try:
        r = steady_periodic(pos, 0.5, (L,) * 3, (n,) * 3, density=1.0, viscosity=mu, velocity=1.0, retraction=0.3,
                            iterations=passes, scheme=scheme, dtype="float32", u_dt_over_h=x, tol=3e-5, body_force=g)
    except RuntimeError as e:  # diverged: recorded as unstable
        return {**base, "stable": False, "error": str(e), "F_over_beetstra": None, "slip_rms": None, "slip_max": None,
                "re": None, "steps": None, "wall_s": None}
    U = r["velocity"]
    re = RE * U
    F = eps * r["force_mean"] / (3 * math.pi * mu * U)
    st = r["state"]
    slip = np.linalg.norm(np.asarray(interpolate_all(st.fluid.vel, st.stencils, r["grid"])), axis=-1) / U
    return {**base, "stable": True, "d_over_dx": r["d_over_dx"], "U": U, "re": re, "F_over_beetstra": F / float(beetstra(eps, re)),
            "slip_rms": float(np.sqrt(np.mean(slip**2))), "slip_max": float(np.max(slip)), "steps": r["steps"],
            "converged": r["converged"], "wall_s": r["wall_s"], "dt": r["dt"], "driving_g": g}


def figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for (scheme, passes) in FORCINGS:
        for drive, ls in (("hold", "-"), ("body-force", "--")):
            rs = sorted((r for r in rows if r["scheme"] == scheme and r["passes"] == passes and r["drive"] == drive
                         and r.get("stable", True)),
                        key=lambda r: r["u_dt_over_h"])
            if not rs:
                continue
            x = [r["u_dt_over_h"] for r in rs]
            lab = f"{scheme}, {passes} pass{'es' if passes > 1 else ''}, {drive}"
            ax[0].plot(x, [r["F_over_beetstra"] for r in rs], ls, marker="o", label=lab)
            ax[1].loglog(x, [max(r["slip_rms"], 1e-8) for r in rs], ls, marker="o", label=lab)
    ax[0].set_xlabel("U dt / h")
    ax[0].set_ylabel("F_DNS / F_Beetstra")
    ax[1].set_xlabel("U dt / h")
    ax[1].set_ylabel("rms marker slip after the step / U")
    ax[0].legend(fontsize=7)
    ax[0].set_title("steady drag, phi 0.437, Re 33.3, d/8")
    ax[1].set_title("slip left at the markers")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--d-over-dx", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--u-dt-over-h", type=float, nargs="+", default=[0.02, 0.04, 0.083, 0.12])
    ap.add_argument("--drive", nargs="+", choices=("hold", "body-force"), default=["hold", "body-force"])
    ap.add_argument("--out", default="benchmarks/results/ib_time_step.jsonl")
    ap.add_argument("--figure", default="benchmarks/figures/ib_time_step.png")
    a = ap.parse_args(argv)
    out = Path(a.out)
    rows = [json.loads(s) for s in out.read_text().splitlines() if s.strip()] if out.is_file() else []
    key = lambda r: (r["target_d_over_dx"], r["seed"], r["scheme"], r["passes"], r["drive"], round(r["u_dt_over_h"], 6))  # noqa: E731
    done = {key(r) for r in rows}
    for drive in a.drive:
        for scheme, passes in FORCINGS:
            for x in a.u_dt_over_h:
                if (a.d_over_dx, a.seed, scheme, passes, drive, round(x, 6)) in done:
                    continue
                r = run_point(a.d_over_dx, a.seed, scheme, passes, drive, x)
                rows.append(r)
                with out.open("a") as fh:
                    fh.write(json.dumps(r) + "\n")
                print(json.dumps(r), flush=True)
    print("| forcing | passes | driving | U dt/h | Re | F_DNS/F_Beetstra | rms slip / U | max slip / U |")
    print("|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["drive"], r["scheme"], r["passes"], r["u_dt_over_h"])):
        if not r.get("stable", True):
            print(f"| {r['scheme']} | {r['passes']} | {r['drive']} | {r['u_dt_over_h']:g} | | diverged ({r['error']}) | | |")
            continue
        print(f"| {r['scheme']} | {r['passes']} | {r['drive']} | {r['u_dt_over_h']:g} | {r['re']:.2f} | {r['F_over_beetstra']:.4f} | "
              f"{r['slip_rms']:.2e} | {r['slip_max']:.2e} |")
    if a.figure:
        figure(rows, a.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
