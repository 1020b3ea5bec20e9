"""A bed run's start-up, snapshot by snapshot: height, spheres at the sieve and at the distributor, Δp / W, CFL.

    python benchmarks/bed_snapshots.py RUN.h5 [--every 2] [--high 0.038] [--low 0.005]

For each particle snapshot (every ``--every``-th): the mean bed height 2<z>, the 99th percentile of
the sphere centres' heights, the number of centres above ``--high`` and below ``--low`` (m), and,
from the diagnostic record nearest in time, the pressure drop over the bed's buoyant weight per
cross-section and the CFL number. A bed lifted as a plug shows as few centres near the distributor;
a layer pinned at a top sieve as centres above ``--high`` that stay.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

import fluidbed_jax as fb


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run")
    ap.add_argument("--every", type=int, default=2)
    ap.add_argument("--high", type=float, default=0.038)
    ap.add_argument("--low", type=float, default=0.005)
    a = ap.parse_args(argv)
    with fb.open_run(a.run) as ds:
        cfg = fb.load_config(fb.run_config(ds))
        pt = cfg.particles
        weight = pt.count * (pt.density - cfg.fluid.density) * math.pi * pt.diameter**3 / 6 * abs(pt.gravity[2])
        w_area = weight / (cfg.domain.size[0] * cfg.domain.size[1])
        t = ds["time"].values
        td = ds["diag_time"].values
        dp, cfl = ds["pressure_drop"].values, ds["cfl"].values
        print(f"{a.run}: W = {w_area:.1f} Pa (buoyant weight over the cross-section)")
        print(f"| t (s) | 2<z> (mm) | 99th percentile of z (mm) | centres above {1e3 * a.high:g} mm | centres below {1e3 * a.low:g} mm | dp / W | CFL |")
        print("|---|---|---|---|---|---|---|")
        for i in range(0, len(t), a.every):
            z = ds["particle_position"][i, :, 2].values
            j = int(np.argmin(np.abs(td - t[i])))
            print(f"| {t[i]:.2f} | {2e3 * z.mean():.2f} | {1e3 * np.percentile(z, 99):.2f} | {int(np.sum(z > a.high))} | "
                  f"{int(np.sum(z < a.low))} | {dp[j] / w_area:.2f} | {cfl[j]:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
