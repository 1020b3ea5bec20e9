"""Collision resolver speed: time per fluid step against N, and its share of a paper-bed step.

    python benchmarks/collisions.py [--sizes 3 5 8 12 17] [--phis 0.4 0.6] [--precisions float32 float64]
                                    [--repeats 5] [--steps 10] [--warmup 100] [--no-bed]

Periodic cube, N = 4 k^3 spheres (d = 1 mm, rho_p = 1000 kg/m^3) started on a jittered FCC lattice at
solid fraction phi with Gaussian velocities (0.3 m/s per component) and spins, then ``warmup`` steps
(dt = 1e-5 s, the paper's fluid step; host driver with reallocation) so the contacts are those of a
random granular gas; the scene is then sized on that state (capacities x 1.5). Timed: ``steps`` resolver
steps in one ``lax.scan`` (default 10 substeps, contact duration 10 substeps), compile time by AOT
``lower().compile()`` reported apart, median over ``repeats`` calls (after one warm-up call).
Also the paper's bed: 2000 spheres in 14.8 x 5.6 x 42 mm with walls on four sides and the bottom, open
top, fluidized-like (phi = 0.415 over the lower 30 mm), against the fluid-only step of the paper's grid
(96 x 36 x 272, d/dx = 6.5, explicit, dense Poisson) measured in the same process.
Writes benchmarks/results/collisions.json (collisions_bed.json with --no-gas).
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
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # fluid_step.ours for the bed comparison

from fluidbed_jax.particles import (  # noqa: E402
    ParticleParams,
    init_state,
    lattice_positions,
    make_advance,
    particle_scene,
    reallocate,
    step_checked,
)

D = 1e-3
R = D / 2
RHO = 1000.0
DT = 1e-5
PER = (("periodic", "periodic"),) * 3


def fcc_gas(k, phi, seed=0, sigma=0.3):
    """4 k^3 centres on a jittered FCC lattice at solid fraction phi (never overlapping), random velocities."""
    rng = np.random.default_rng(seed)
    a_nn = D * (math.pi / (3 * math.sqrt(2)) / phi) ** (1 / 3)  # nearest-neighbour distance
    a = math.sqrt(2) * a_nn
    base = np.array([[0, 0, 0], [0.5, 0.5, 0], [0.5, 0, 0.5], [0, 0.5, 0.5]])
    cells = np.stack(np.meshgrid(*[np.arange(k)] * 3, indexing="ij"), -1).reshape(-1, 1, 3)
    pos = ((cells + base[None]) * a).reshape(-1, 3) + 0.25 * a
    jit = 0.9 * (a_nn - D) / (2 * math.sqrt(3))
    pos = pos + rng.uniform(-jit, jit, pos.shape)
    vel = sigma * rng.standard_normal(pos.shape)
    vel -= vel.mean(axis=0)
    omega = (sigma / R) * rng.standard_normal(pos.shape)
    return pos, vel, omega, (k * a,) * 3


def warm(scene, pos, vel, omega, params, steps, dtype):
    st = init_state(scene, pos, vel, omega, dtype=dtype)
    z = jnp.zeros((scene.n, 3), dtype)
    for _ in range(steps):
        scene, st = step_checked(scene, st, params, z, z, DT)
    return scene, st


def time_scene(scene, st, params, steps, repeats, dtype):
    """Compile apart, median steady time per step; on an overflow in the timed steps, reallocate from the
    initial state and time again (the capacities were sized on the state at the start)."""
    z = jnp.zeros((scene.n, 3), dtype)
    for _ in range(4):
        advance = make_advance(scene)

        def run(s, advance=advance):
            def body(s, _):
                new = advance(s, params, z, z, DT)
                return new, (new.contacts, jnp.any(new.neighbours.reference != s.neighbours.reference), new.overflow)

            return jax.lax.scan(body, s, None, length=steps)

        t0 = time.perf_counter()
        compiled = jax.jit(run).lower(st).compile()  # AOT: compile time apart from the runs
        compile_s = time.perf_counter() - t0
        final, (contacts, rebuilt, overflow) = compiled(st)
        if not np.any(np.asarray(overflow)):
            break
        scene, st = reallocate(scene, st, final)  # overflow bits are sticky: final holds them all
    else:
        raise RuntimeError("overflow during the timed steps after 4 reallocations")
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(st))
        runs.append(time.perf_counter() - t0)
    t = statistics.median(runs)
    return scene, compile_s, t / steps, np.asarray(contacts), float(np.mean(np.asarray(rebuilt)))


def gas_row(k, phi, precision, steps, repeats, warmup):
    dtype = jnp.float32 if precision == "float32" else jnp.float64
    pos, vel, omega, box = fcc_gas(k, phi)
    n = pos.shape[0]
    params = ParticleParams(R, RHO, gravity=(0.0, 0.0, 0.0))
    scene0 = particle_scene(n, box, PER, R, pos)
    _, st = warm(scene0, pos, vel, omega, params, warmup, jnp.float64)
    pos1 = np.asarray(st.pos)
    scene = particle_scene(n, box, PER, R, pos1, max_contacts=max(16, int(1.5 * int(st.contacts[0])) + 8))
    st = init_state(scene, pos1, np.asarray(st.vel), np.asarray(st.omega), dtype=dtype)
    scene, compile_s, t, contacts, rebuilt = time_scene(scene, st, params, steps, repeats, dtype)
    return {
        "n": n, "phi": phi, "precision": precision, "compile_s": compile_s, "ms_per_step": 1e3 * t,
        "us_per_sphere_step": 1e6 * t / n, "close_pairs_mean": float(contacts[:, 0].mean()),
        "max_contacts": scene.max_contacts, "max_neighbours": scene.max_neighbours, "rebuild_fraction": rebuilt,
    }  # fmt: skip


BED_BOX = (14.8e-3, 5.6e-3, 42e-3)
BED_FACES = (("wall", "wall"), ("wall", "wall"), ("wall", "open"))


def bed_row(precision, steps, repeats, warmup):
    """The paper's 2000 spheres, fluidized-like: a jittered lattice of spacing 1.05 d from the bottom (the
    lower 30.4 mm: phi = 0.415; the paper's fluidized bed averages 0.437 over 29 mm), 0.3 m/s velocities."""
    dtype = jnp.float32 if precision == "float32" else jnp.float64
    n = 2000
    pos = lattice_positions(n, R, BED_BOX, BED_FACES, spacing=1.05, seed=1)
    vel = 0.3 * np.random.default_rng(1).standard_normal(pos.shape)
    params = ParticleParams(R, RHO)
    scene0 = particle_scene(n, BED_BOX, BED_FACES, R, pos)
    _, st = warm(scene0, pos, vel, np.zeros_like(vel), params, warmup, jnp.float64)
    pos1 = np.asarray(st.pos)
    c = np.asarray(st.contacts)
    scene = particle_scene(
        n, BED_BOX, BED_FACES, R, pos1, max_contacts=max(16, int(1.5 * c[0]) + 8), max_wall_contacts=max(8, int(1.5 * c[1]) + 8)
    )
    st = init_state(scene, pos1, np.asarray(st.vel), np.asarray(st.omega), dtype=dtype)
    scene, compile_s, t, contacts, rebuilt = time_scene(scene, st, params, steps, repeats, dtype)
    out = {
        "n": n, "precision": precision, "compile_s": compile_s, "ms_per_step": 1e3 * t,
        "close_pairs_mean": float(contacts[:, 0].mean()), "wall_candidates_mean": float(contacts[:, 1].mean()),
        "max_contacts": scene.max_contacts, "max_wall_contacts": scene.max_wall_contacts, "rebuild_fraction": rebuilt,
    }  # fmt: skip
    try:  # the fluid-only step of the paper's grid, same process (the other half of a DNS step)
        from fluid_step import BED_BC, ours

        fc, ft = ours((96, 36, 272), dtype, BED_BC, "explicit", "dense", 2, repeats)
        out.update(fluid_ms_per_step=1e3 * ft, fluid_compile_s=fc, share_of_fluid_step=t / (t + ft))
    except Exception as exc:  # noqa: BLE001 - the fluid API belongs to another module; report, do not fail
        out["fluid_error"] = repr(exc)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 5, 8, 12, 17], help="FCC cells per side k (N = 4 k^3)")
    ap.add_argument("--phis", type=float, nargs="+", default=[0.4, 0.6])
    ap.add_argument("--precisions", nargs="+", default=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--no-bed", action="store_true")
    ap.add_argument("--no-gas", action="store_true", help="only the paper-bed rows")
    args = ap.parse_args()
    rows = []
    print("| N | phi | precision | compile s | ms/step | us/sphere/step | close pairs | P | K | rebuilds/step |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for precision in [] if args.no_gas else args.precisions:
        for phi in args.phis:
            for k in args.sizes:
                r = gas_row(k, phi, precision, args.steps, args.repeats, args.warmup)
                rows.append(r)
                print(
                    f"| {r['n']} | {phi} | {precision} | {r['compile_s']:.2f} | {r['ms_per_step']:.3f} | "
                    f"{r['us_per_sphere_step']:.3f} | {r['close_pairs_mean']:.0f} | {r['max_contacts']} | "
                    f"{r['max_neighbours']} | {r['rebuild_fraction']:.2f} |",
                    flush=True,
                )
    fits = {}
    for precision in args.precisions:
        for phi in args.phis:
            sel = [r for r in rows if r["precision"] == precision and r["phi"] == phi and r["n"] >= 500]
            if len(sel) >= 2:
                n, t = np.log([r["n"] for r in sel]), np.log([r["ms_per_step"] for r in sel])
                fits[f"{precision}_phi{phi}"] = float(np.polyfit(n, t, 1)[0])
    print("log-log slope of time vs N (N >= 500):", json.dumps(fits))
    bed = [] if args.no_bed else [bed_row(p, args.steps, args.repeats, args.warmup) for p in args.precisions]
    for b in bed:
        print("paper bed:", json.dumps(b))
    out = Path(__file__).resolve().parent / "results" / ("collisions_bed.json" if args.no_gas else "collisions.json")
    out.write_text(json.dumps({"gas": rows, "slopes": fits, "bed": bed}, indent=1))
    print("wrote", out)


if __name__ == "__main__":
    main()
