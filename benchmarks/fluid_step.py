"""Fluid step speed: compile time and steady ns/cell/step, ours (paper boundaries) vs jax-cfd (periodic).

    python benchmarks/fluid_step.py [--grids 64,64,64 128,128,128 96,36,272] [--repeats 5] [--rounds 9]
                                    [--steps 12] [--short-steps 2] [--precisions float32 float64]

Prints a markdown table and writes benchmarks/results/fluid_step.json. Ours: walls on four sides,
uniform inflow at the bottom, constant-pressure outflow at the top (the paper's box), explicit AB2
step with the pressure method ``numerics.poisson = "auto"`` picks there (dense eigenbases, or the
outflow axis by FFT -- "dct-fft" -- from 192 cells along z), plus Crank–Nicolson and the
all-periodic FFT variant for the scheme choices. jax-cfd:
``semi_implicit_navier_stokes`` with its defaults (van Leer advection, forward Euler, fast-diagonal
pressure), periodic, in the same process.

Our explicit step and jax-cfd's are each compiled as a ``lax.scan`` of ``--short-steps`` and of
``--steps`` steps and timed interleaved (per round one call of each of the four), so that the
machine's load drifts over both alike. The steady per-step time of a round is the difference of the
two scans over the difference of their lengths: it leaves out what a call costs once (copying the
carried state into the loop -- ours carries the Adams–Bashforth tendency, 7 fields against jax-cfd's
3 --, allocating the outputs, dispatch), which a run's 500-step chunks amortise. The speed-up is the
median of the per-round ratios; the table also gives the per-call figure (one ``--steps`` scan over
its steps, per-call cost included). The CN and FFT columns and the Poisson solves are medians over
``--repeats`` calls of one scan (per-call cost included).
"""

import argparse
import json
import os
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import compiled, copy_bandwidth, interleaved_marginal, time_jitted  # noqa: E402

from fluidbed_jax.fluid.poisson import PressureSolver, dct_fft_applicable, default_poisson_method  # noqa: E402
from fluidbed_jax.fluid.step import FluidParams, make_fluid_step, zero_state  # noqa: E402
from fluidbed_jax.grid import Grid  # noqa: E402

BED_BC = (("wall", "wall"), ("wall", "wall"), ("inflow", "outflow"))
PER_BC = (("periodic", "periodic"),) * 3


def ours(shape, dtype, bc, viscous, poisson, steps, repeats):
    h = 1.0 / 6500  # the paper's d/6.5 spacing, m
    g = Grid(shape, tuple(n * h for n in shape), bc)
    step = make_fluid_step(g, dtype, viscous=viscous, poisson=poisson)
    params = FluidParams(*(jnp.asarray(x, dtype) for x in (1.2, 1.8e-5, 1e-5, np.zeros(3), 0.5 if g.has("inflow") else 0.0)))
    rng = np.random.default_rng(0)
    st = zero_state(g, dtype)
    st = type(st)(vel=tuple(jnp.asarray(0.1 * rng.standard_normal(u.shape), dtype) for u in st.vel), p=st.p,
                  tendency=st.tendency, time=st.time, step=st.step)
    fn = jax.jit(lambda s, p: jax.lax.scan(lambda s, _: (step(s, p), None), s, None, length=steps)[0])
    if repeats is None:  # compiled, for interleaved timing
        return compiled(fn, st, params)
    c, t, _ = time_jitted(fn, st, params, repeats=repeats)
    return c, t / steps


def poisson_only(shape, dtype, bc, method, repeats):
    g = Grid(shape, tuple(float(n) for n in shape), bc)
    s = PressureSolver(g, method, dtype)
    r = jnp.asarray(np.random.default_rng(0).standard_normal(shape), dtype)
    c, t, _ = time_jitted(jax.jit(s.__call__), r, repeats=repeats)
    return t


def jax_cfd(shape, dtype, steps):
    import jax_cfd.base as cfd

    grid = cfd.grids.Grid(shape, domain=tuple((0.0, 2 * np.pi) for _ in shape))
    bc = cfd.boundaries.periodic_boundary_conditions(3)
    rng = np.random.default_rng(0)
    v0 = tuple(
        cfd.grids.GridVariable(cfd.grids.GridArray(jnp.asarray(0.1 * rng.standard_normal(shape), dtype), off, grid), bc)
        for off in grid.cell_faces
    )
    dt = 1e-3
    step = cfd.equations.semi_implicit_navier_stokes(density=1.0, viscosity=1e-3, dt=dt, grid=grid)
    fn = jax.jit(cfd.funcutils.repeated(step, steps))
    return compiled(fn, v0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grids", nargs="+", default=["64,64,64", "128,128,128", "96,36,272"])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=12, help="steps of the long scan")
    ap.add_argument("--short-steps", type=int, default=2, help="steps of the short scan (per-step time = difference / difference of steps)")
    ap.add_argument("--rounds", type=int, default=9, help="interleaved rounds of ours vs jax-cfd")
    ap.add_argument("--precisions", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "fluid_step.json"))
    args = ap.parse_args()
    rows = []
    for gs in args.grids:
        shape = tuple(int(x) for x in gs.split(","))
        n = int(np.prod(shape))
        for dname in args.precisions:
            dtype = {"float32": jnp.float32, "float64": jnp.float64}[dname]
            row = {"grid": "x".join(map(str, shape)), "precision": dname, "cells": n}
            bw = copy_bandwidth(shape, dtype)
            row["copy_GBps"] = bw / 1e9
            # the pressure method "auto" picks for the bed's boundaries (dense or dct-fft by the z length)
            method = default_poisson_method(Grid(shape, tuple(float(k) for k in shape), BED_BC))
            row["poisson_method"] = method
            variants = {
                "ours": lambda k, shape=shape, dtype=dtype: ours(shape, dtype, BED_BC, "explicit", method, k, None),
                "jaxcfd": lambda k, shape=shape, dtype=dtype: jax_cfd(shape, dtype, k),
            }
            t, ratio, per_call, comp = interleaved_marginal(variants, args.rounds, args.short_steps, args.steps)
            row.update(ours_compile_s=comp["ours"], ours_ns=t["ours"] / n * 1e9, ours_ms=t["ours"] * 1e3)
            row.update(jaxcfd_compile_s=comp["jaxcfd"], jaxcfd_ns=t["jaxcfd"] / n * 1e9, jaxcfd_ms=t["jaxcfd"] * 1e3)
            row["speedup_vs_jaxcfd"] = ratio["jaxcfd"]["ours"]
            # the same including what one call costs once, over a --steps scan (what earlier versions reported)
            row.update(ours_call_ms=per_call["ours"] / args.steps * 1e3, jaxcfd_call_ms=per_call["jaxcfd"] / args.steps * 1e3)
            row["speedup_per_call"] = per_call["jaxcfd"] / per_call["ours"]
            c, t = ours(shape, dtype, BED_BC, "crank-nicolson", method, args.steps, args.repeats)
            row.update(ours_cn_ns=t / n * 1e9)
            c, t = ours(shape, dtype, PER_BC, "explicit", "fft", args.steps, args.repeats)
            row.update(ours_periodic_fft_ns=t / n * 1e9)
            row["poisson_dense_bed_ms"] = poisson_only(shape, dtype, BED_BC, "dense", args.repeats) * 1e3
            applies = dct_fft_applicable(Grid(shape, tuple(float(k) for k in shape), BED_BC)) is None
            row["poisson_dctfft_bed_ms"] = poisson_only(shape, dtype, BED_BC, "dct-fft", args.repeats) * 1e3 if applies else float("nan")
            row["poisson_dense_periodic_ms"] = poisson_only(shape, dtype, PER_BC, "dense", args.repeats) * 1e3
            row["poisson_fft_periodic_ms"] = poisson_only(shape, dtype, PER_BC, "fft", args.repeats) * 1e3
            # Bandwidth bound: the state (u, v, w, p and three AB2 tendencies) read once and written once.
            itemsize = np.dtype(dname).itemsize
            bytes_cell = 14 * itemsize
            row["bound_ns"] = bytes_cell / bw * 1e9
            row["ratio_to_bound"] = row["ours_ns"] / row["bound_ns"]
            rows.append(row)
            print(json.dumps(row), flush=True)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"jax": jax.__version__, "cpus": os.cpu_count(), "rows": rows}, indent=1))
    print()
    print("| grid | precision | pressure (auto) | ours compile s | ours ns/cell/step (ms/step) | CN ns/cell | periodic+FFT ns/cell | jax-cfd ns/cell/step (ms) | jax-cfd compile s | speed-up | per call: ours / jax-cfd ms (speed-up) | Poisson dense bed / dct-fft bed / dense per / FFT per (ms) | copy GB/s | bound ns/cell | ours / bound |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['grid']} | {r['precision']} | {r['poisson_method']} | {r['ours_compile_s']:.2f} | {r['ours_ns']:.1f} ({r['ours_ms']:.1f}) | {r['ours_cn_ns']:.1f} | "
            f"{r['ours_periodic_fft_ns']:.1f} | {r['jaxcfd_ns']:.1f} ({r['jaxcfd_ms']:.1f}) | {r['jaxcfd_compile_s']:.2f} | "
            f"{r['speedup_vs_jaxcfd']:.2f}x | {r['ours_call_ms']:.1f} / {r['jaxcfd_call_ms']:.1f} ({r['speedup_per_call']:.2f}x) | {r['poisson_dense_bed_ms']:.1f} / {r['poisson_dctfft_bed_ms']:.1f} / {r['poisson_dense_periodic_ms']:.1f} / {r['poisson_fft_periodic_ms']:.1f} | "
            f"{r['copy_GBps']:.1f} | {r['bound_ns']:.2f} | {r['ratio_to_bound']:.1f} |"
        )


if __name__ == "__main__":
    main()
