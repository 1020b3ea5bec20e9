"""Time of one fluidized-bed step from a config, broken into its parts, with a reference run in the same process.

    python benchmarks/bed_step.py [--config configs/cpu_bed.toml] [--from runs/cpu_bed.h5] [--steps 100] [--repeats 3]
        [--set particles.init=random ...] [--no-host]

Variants, each a jit-compiled ``lax.scan`` of ``--steps`` steps (compile time reported apart), timed
interleaved (one call of each per round, ``--repeats`` rounds) so that the machine's load drifts
over all of them alike; medians and the ratio to the reference:

* ``bed``: the step as the run driver compiles it with the config's ``ib.transfer`` (fluid + IB +
  particles): the reference;
* ``bed_host`` (where numba loads, unless ``--no-host``): the same step with the IB transfers as the compiled host loops
  of ``fluidbed_jax.ib.host`` (``ib.transfer = "host"``); the final states of the two are compared;
* ``bed_direct`` (where the config's ``ib.scheme`` is ``"carried"``): the same step with Uhlmann's
  direct forcing and the same number of passes (the cost of carrying the marker forces and of the
  inner-fluid integral);
* ``fluid``: the fluid step alone on the same grid;
* ``particles``: the particle advance alone (collisions, zero hydrodynamic force).

The state is the checkpoint of ``--from`` (a fluidized bed) or the config's initial state. Hours per
simulated second = ms/step x (1 / dt) / 3.6e6. Writes benchmarks/results/bed_step.json.
"""

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from fluidbed_jax import io, simulate
from fluidbed_jax.cli import _parse_overrides
from fluidbed_jax.config import ConfigError, load_config
from fluidbed_jax.fluid.step import make_fluid_step
from fluidbed_jax.ib import host
from fluidbed_jax.particles import make_advance
from fluidbed_jax.scene import initial_state, make_step, params_from_config, scene_from_config


def _scan(step, n):
    return jax.jit(lambda s, p: jax.lax.scan(lambda s, _: (step(s, p), None), s, None, length=n)[0])


def time_parts(cfg, scene, state, steps: int = 100, repeats: int = 3, reference: bool = True) -> dict:
    """Median ms per step of the variants above (``reference=False``: without ``bed_host``),
    compile times apart, the IB share ``1 - (fluid + particles) / bed``, and the largest difference
    between the final states of ``bed`` and ``bed_host`` relative to each field's largest value."""
    params = params_from_config(cfg, scene)
    n = steps
    zero = jnp.zeros_like(state.particles.pos)
    advance = make_advance(scene.particles)
    fluid_step = make_fluid_step(scene.grid, scene.dtype, viscous=scene.viscous, poisson=scene.poisson)

    variants = {}
    variants["bed"] = (_scan(make_step(scene), n), (state, params))
    reference = reference and host.available() and scene.ib.transfer != "host"
    if reference:
        other = dataclasses.replace(scene, ib=dataclasses.replace(scene.ib, transfer="host"))
        variants["bed_host"] = (_scan(make_step(other), n), (state, params))
    if scene.ib.scheme == "carried":
        direct = dataclasses.replace(scene, ib=dataclasses.replace(scene.ib, scheme="direct"))
        variants["bed_direct"] = (_scan(make_step(direct), n), (state, params))
    variants["fluid"] = (_scan(fluid_step, n), (state.fluid, params.fluid))
    p_dt = params.fluid.dt
    variants["particles"] = (_scan(lambda s, p: advance(s, p, zero, zero, p_dt), n), (state.particles, params.particles))

    compiled, compile_s, final = {}, {}, {}
    for k, (fn, args) in variants.items():
        t0 = time.perf_counter()
        compiled[k] = fn.lower(*args).compile()
        compile_s[k] = time.perf_counter() - t0
        final[k] = jax.block_until_ready(compiled[k](*args))
    runs = {k: [] for k in variants}
    for _ in range(repeats):
        for k, c in compiled.items():
            args = variants[k][1]
            t0 = time.perf_counter()
            jax.block_until_ready(c(*args))
            runs[k].append((time.perf_counter() - t0) / n)
    ms = {k: 1e3 * statistics.median(v) for k, v in runs.items()}
    dt = float(cfg.run.dt)
    out = {
        "grid": list(scene.grid.shape), "spheres": scene.particles.n, "markers_per_sphere": scene.ib.layout.count,
        "dt": dt, "steps_per_call": n, "repeats": repeats,
        "ms_per_step": ms, "all_ms": {k: [1e3 * x for x in v] for k, v in runs.items()},
        "compile_s": compile_s,
        "ib_ms": ms["bed"] - ms["fluid"] - ms["particles"],
        "ib_share": 1.0 - (ms["fluid"] + ms["particles"]) / ms["bed"],
        "hours_per_simulated_second": ms["bed"] / dt / 3.6e6,
    }
    if "bed_direct" in ms:
        out["carried_over_direct"] = ms["bed"] / ms["bed_direct"]
    if reference:
        out["speedup_host_transfers"] = ms["bed"] / ms["bed_host"]
        diff = 0.0
        for a, b in zip(jax.tree_util.tree_leaves(final["bed_host"]), jax.tree_util.tree_leaves(final["bed"])):
            if jnp.issubdtype(a.dtype, jnp.floating) and a.size:
                scale = float(jnp.max(jnp.abs(b))) or 1.0
                diff = max(diff, float(jnp.max(jnp.abs(a - b))) / scale)
        out["final_state_max_relative_difference"] = diff
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/cpu_bed.toml")
    ap.add_argument("--from", dest="src", default=None, help="run file whose checkpoint is the state (default: the config's initial state)")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/bed_step.json")
    ap.add_argument("--no-host", action="store_true", help="leave out the bed_host variant")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key as `fluidbed run --set` does, e.g. particles.init=random "
                         "to time a config without settling its packing first")
    a = ap.parse_args(argv)
    try:
        cfg = load_config(a.config)
        if a.set:
            cfg = cfg.replace(_parse_overrides(a.set))
    except ConfigError as e:
        ap.error(str(e))  # exit status 2
    if a.src:
        arrays, _, attrs = io.read_checkpoint(a.src, with_attrs=True)
        scene, state = simulate._restart_state(cfg, arrays, attrs)
    else:
        scene = scene_from_config(cfg)
        state = initial_state(cfg, scene)
    if scene.kind != "bed":
        sys.exit(f"bed_step.py: {a.config} is a {scene.kind!r} scene; this benchmark needs free spheres in a fluid")
    out = {"config": a.config, "overrides": a.set, "state_from": a.src or "initial state"}
    out.update(time_parts(cfg, scene, state, a.steps, a.repeats, reference=not a.no_host))
    ms, runs = out["ms_per_step"], out["all_ms"]
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=1))
    for k in ms:
        print(f"{k:18s} {ms[k]:8.2f} ms/step (min {min(runs[k]):.2f}), compile {out['compile_s'][k]:.1f} s")
    if "speedup_host_transfers" in out:
        print(f"host transfers: x{out['speedup_host_transfers']:.2f} on the bed step (final states differ by "
              f"{out['final_state_max_relative_difference']:.1e} of each field's largest value)")
    if "carried_over_direct" in out:
        print(f"carried scheme: x{out['carried_over_direct']:.3f} the direct scheme's step time")
    print(f"IB share {out['ib_share']:.0%}; "
          f"{out['hours_per_simulated_second']:.2f} h per simulated second (dt = {out['dt']:g} s)")


if __name__ == "__main__":
    main()
