"""How far a gradient through a fluidized bed means something: d(bed height at T)/dU0 by forward-mode
AD against central finite differences, for every T up to the horizon, from a fluidized start.

    python benchmarks/gradient_horizon.py RUN.h5 [--steps 1500] [--rel-step 1e-3 1e-2] [--key boundary.inflow_velocity]

The start is the run file's checkpoint (e.g. the CFD-DEM paper bed after 1 s), cast to float64.
One ``jax.jvp`` of the whole series h(t_k) = bed_height_mean after step k gives dh(t_k)/dU0 for
every k in one pass; the central differences use the same compiled rollout at U0 (1 +- rel). In a
chaotic bed the AD derivative grows exponentially with T (the tangent follows the fastest-growing
perturbation) while the finite difference, which averages over a perturbation of finite size,
stays bounded: the horizon where they part is where single-trajectory gradients stop being useful.
Writes benchmarks/results/gradient_horizon.json.
"""

import argparse
import json
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from fluidbed_jax.scene import make_step
from fluidbed_jax.sensitivity import PARAMETERS, _leaves_of
from fluidbed_jax.simulate import checkpoint_state, diagnostics

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--rel-step", type=float, nargs="+", default=[1e-3, 1e-2])
    ap.add_argument("--key", default="boundary.inflow_velocity")
    ap.add_argument("--objective", default="bed_height_mean")
    a = ap.parse_args(argv)
    jax.config.update("jax_enable_x64", True)
    # the parameters a restart steps with (the clock origin included, if run.dt changed during the run)
    cfg, scene, state0, params0 = checkpoint_state(a.run, {"run.precision": "float64"}, with_params=True)
    step = make_step(scene)
    leaves = _leaves_of(cfg, a.key, [a.key], scene.model)
    scale = PARAMETERS[a.key].scale
    theta0 = float(leaves(params0)[0]) / scale

    def series(theta):
        p = eqx.tree_at(leaves, params0, [jnp.broadcast_to(theta * scale, jnp.shape(x)).astype(jnp.result_type(x)) for x in leaves(params0)])

        def body(s, _):
            s = step(s, p)
            return s, diagnostics(s, p, scene)[a.objective]

        return jax.lax.scan(body, state0, None, length=a.steps)[1]

    primal = jax.jit(series)
    tangent = jax.jit(lambda th: jax.jvp(series, (th,), (jnp.ones_like(th),)))
    th = jnp.asarray(theta0, jnp.float64)
    t0 = time.perf_counter()
    h, dh = jax.block_until_ready(tangent(th))
    jvp_s = time.perf_counter() - t0
    fd = {}
    for rel in a.rel_step:
        d = rel * theta0
        up, dn = primal(th + d), primal(th - d)
        fd[rel] = (np.asarray(up) - np.asarray(dn)) / (2 * d)
    dt = cfg.run.dt
    t = dt * np.arange(1, a.steps + 1)
    picks = sorted({int(k) for k in np.unique(np.geomspace(1, a.steps, 12).astype(int))})
    rows = []
    for k in picks:
        row = {"T_s": float(t[k - 1]), "steps": k, "ad": float(dh[k - 1])}
        for rel, f in fd.items():
            row[f"fd_{rel:g}"] = float(f[k - 1])
        rows.append(row)
        print(json.dumps(row), flush=True)
    # growth rate of |AD| over the second half of the horizon (log-linear fit)
    half = slice(a.steps // 2, a.steps)
    lam = float(np.polyfit(t[half], np.log(np.abs(np.asarray(dh)[half]) + 1e-300), 1)[0])
    out = {"run": a.run, "key": a.key, "objective": a.objective, "theta0": theta0, "dt": dt, "rows": rows,
           "ad_growth_rate_per_s_second_half": lam, "jvp_wall_s_incl_compile": jvp_s}
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}))
    (ROOT / "benchmarks" / "results" / "gradient_horizon.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
