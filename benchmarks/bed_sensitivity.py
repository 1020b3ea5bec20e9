"""Sensitivity of a fluidized bed's mean gas-solid force and bed height to U0, rho_p and e_n: short
horizons averaged over an ensemble of starts, forward-mode AD against central differences.

    python benchmarks/bed_sensitivity.py RUN.h5 [--members 8] [--spacing 1000] [--steps 100]
        [--keys boundary.inflow_velocity particles.density particles.restitution]
        [--objectives particle_mean_force_z bed_height_mean] [--rel-step 1e-2]
        [--out benchmarks/results/bed_sensitivity_<run>.json]

The starts are the run file's checkpoint (cast to float64) and the states ``--spacing`` steps apart
after it (the bed decorrelates in ~15 ms, docs/results/differentiability.md, "Differentiability"). From each start, the
objective is the mean of a diagnostic over the next ``--steps`` steps (a window below the horizon
where a single trajectory's derivative is still the derivative of the finite-size response); its
derivative with respect to each key by one ``jax.jvp`` through one compiled function for all
members (``sensitivity.make_objective`` with the start as an argument), and by central differences
(key x (1 +- rel)) through the same function. Reported per key and objective: the ensemble mean and
standard error of both, and their relative difference per member. Derivatives are in SI units per
unit of the key (e.g. N per (m/s) for the force, m per (kg/m^3) for the height).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from fluidbed_jax.sensitivity import make_objective  # noqa: E402
from fluidbed_jax.simulate import advance, checkpoint_state  # noqa: E402


def _stats(v):
    v = np.asarray(v, float)
    return {"mean": float(v.mean()), "standard_error": float(v.std(ddof=1) / math.sqrt(len(v))) if len(v) > 1 else None}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run")
    ap.add_argument("--members", type=int, default=8)
    ap.add_argument("--spacing", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--keys", nargs="+", default=["boundary.inflow_velocity", "particles.density", "particles.restitution"])
    ap.add_argument("--objectives", nargs="+", default=["particle_mean_force_z", "bed_height_mean"])
    ap.add_argument("--rel-step", type=float, default=1e-2)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    out = Path(a.out) if a.out else Path(__file__).parent / "results" / f"bed_sensitivity_{Path(a.run).stem}.json"
    cfg, scene, state, params = checkpoint_state(a.run, {"run.precision": "float64"}, with_params=True)
    t0 = time.perf_counter()
    starts = [state]
    for _ in range(a.members - 1):
        starts.append(advance(scene, starts[-1], params, a.spacing, chunk=min(a.spacing, 500)))
    jax.block_until_ready(starts[-1])
    t_starts = time.perf_counter() - t0
    res = {"run": str(a.run), "model": cfg.run.model, "members": a.members, "spacing_steps": a.spacing, "steps": a.steps,
           "dt": cfg.run.dt, "rel_step": a.rel_step, "starts_s": t_starts, "objectives": {}}
    for obj in a.objectives:
        f, theta0 = make_objective(cfg, obj, a.keys, steps=a.steps, start=(scene, state, params))
        th = {k: jnp.asarray(v, jnp.float64) for k, v in theta0.items()}
        value = jax.jit(f)
        jvp = jax.jit(lambda t, tan, s: jax.jvp(lambda x: f(x, s), (t,), (tan,)))
        t0 = time.perf_counter()
        jax.block_until_ready(jvp(th, {k: jnp.asarray(0.0, jnp.float64) for k in a.keys}, starts[0]))
        jax.block_until_ready(value(th, starts[0]))
        t_compile = time.perf_counter() - t0
        rows = {k: {"ad": [], "fd": []} for k in a.keys}
        values = []
        t0 = time.perf_counter()
        for s in starts:
            for k in a.keys:
                tan = {j: jnp.asarray(1.0 if j == k else 0.0, jnp.float64) for j in a.keys}
                v, d = jvp(th, tan, s)
                rows[k]["ad"].append(float(d))
                h = a.rel_step * theta0[k]
                hi = float(value({**th, k: th[k] + h}, s))
                lo = float(value({**th, k: th[k] - h}, s))
                rows[k]["fd"].append((hi - lo) / (2 * h))
            values.append(float(v))
        entry = {"value": _stats(values), "theta0": theta0, "compile_s": t_compile, "wall_s": time.perf_counter() - t0, "keys": {}}
        for k in a.keys:
            ad, fd = np.asarray(rows[k]["ad"]), np.asarray(rows[k]["fd"])
            entry["keys"][k] = {"ad": _stats(ad), "fd": _stats(fd), "ad_per_member": ad.tolist(), "fd_per_member": fd.tolist(),
                                "ad_over_fd_minus_1_per_member": (ad / fd - 1).tolist(),
                                "elasticity_ad": float(ad.mean() * theta0[k] / np.mean(values))}
        res["objectives"][obj] = entry
        print(json.dumps({obj: {k: {"ad": e["ad"], "fd": e["fd"]} for k, e in entry["keys"].items()}}, indent=1), flush=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
