"""Scaling of the step: time and compile time against the number of cells and of spheres, with the
fitted exponents.

    python benchmarks/scaling.py                       # both sweeps, ~20 minutes on 2 cores
    python benchmarks/scaling.py --only cells --cubes 32 64 128

Cells: the gas step of an n^3 box with the paper's boundaries (walls on x and y, inflow below,
outflow above), spacing d/6.5, explicit Adams–Bashforth, the Poisson method ``"auto"`` picks (dense
eigenbases, the outflow axis by FFT from 192 cells), float32, from a random velocity field.
Spheres: the full bed step (gas + immersed boundary with one forcing pass + free spheres with
collisions) on a fixed 64 x 64 x 192 grid at d/6.5 with N spheres (d = 1 mm, rho_p = 1000 kg/m^3)
on a lattice of spacing 1.05 d from the bottom, in air at U0 = 0.5 m/s; the fluid step of the same
grid is timed beside it, so the spheres' own cost is the difference.

Each size is a jit-compiled scan of ``--steps`` steps: compile time (AOT lower + compile) apart,
then the median of ``--repeats`` calls. The exponent is the least-squares slope of log(time) against
log(size) over the sizes at or above ``--fit-from``. Writes benchmarks/results/scaling.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _timing import time_jitted  # noqa: E402

from fluidbed_jax.config import load_config  # noqa: E402
from fluidbed_jax.scene import (  # noqa: E402
    initial_state,
    make_step,
    params_from_config,
    scene_from_config,
)

H = 1e-3 / 6.5  # d/6.5, m


def _config(cells, spheres: int) -> dict:
    cfg = {
        "run": {"dt": 1e-5, "precision": "float32"},
        "domain": {"size": [n * H for n in cells], "cells": list(cells)},
        "boundary": {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow",
                     "z_hi": "outflow", "inflow_velocity": 0.5},
        "fluid": {"density": 1.2, "viscosity": 1.8e-5},
    }
    if spheres:
        cfg["particles"] = {"count": spheres, "diameter": 1e-3, "density": 1000.0, "init": "lattice",
                            "lattice_spacing": 1.05, "seed": 1}
        cfg["ib"] = {"iterations": 1}
    return cfg


def _time(cfg: dict, steps: int, repeats: int, noise: bool):
    """``(compile_s, seconds per step)``: median of ``repeats`` calls of a ``steps``-step scan."""
    fn, state, params = _scan_of(cfg, steps, noise)
    compile_s, t, runs = time_jitted(fn, state, params, repeats=repeats)
    return compile_s, t / steps


def _scan_of(cfg: dict, steps: int, noise: bool):
    """The jitted ``steps``-step scan of a config's scene, its initial state and its parameters."""
    c = load_config(cfg)
    scene = scene_from_config(c)
    state = initial_state(c, scene)
    if noise:  # a random velocity field, so the step does not run on zeros
        rng = np.random.default_rng(0)
        fl = state if scene.kind == "fluid" else state.fluid
        vel = tuple(jnp.asarray(0.1 * rng.standard_normal(u.shape), u.dtype) for u in fl.vel)
        fl = type(fl)(vel=vel, p=fl.p, tendency=fl.tendency, time=fl.time, step=fl.step)
        state = fl if scene.kind == "fluid" else dataclasses.replace(state, fluid=fl)
    params = params_from_config(c, scene)
    step = make_step(scene)
    fn = jax.jit(lambda s, p: jax.lax.scan(lambda s, _: (step(s, p), None), s, None, length=steps)[0])
    return fn, state, params


def _slope(x, y, x0):
    sel = [(math.log(a), math.log(b)) for a, b in zip(x, y) if a >= x0]
    if len(sel) < 2:
        return None
    lx, ly = np.asarray(sel).T
    return float(np.polyfit(lx, ly, 1)[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=["cells", "spheres"], default=None)
    ap.add_argument("--cubes", type=int, nargs="+", default=[32, 48, 64, 96, 128, 160, 192])
    ap.add_argument("--spheres", type=int, nargs="+", default=[10, 30, 100, 300, 1000, 2000])
    ap.add_argument("--steps", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--fit-from-cells", type=float, default=64**3)
    ap.add_argument("--fit-from-spheres", type=float, default=100)
    ap.add_argument("--out", default="benchmarks/results/scaling.json")
    a = ap.parse_args(argv)
    # a part run alone (--only) updates its part of an existing results file
    out = json.loads(Path(a.out).read_text()) if a.only and Path(a.out).exists() else {}
    out.update({k: [] for k in ("cells", "spheres") if a.only in (None, k)})
    if a.only in (None, "cells"):
        for n in a.cubes:
            compile_s, t = _time(_config((n, n, n), 0), a.steps, a.repeats, noise=True)
            out["cells"].append({"n": n, "cells": n**3, "ms_per_step": 1e3 * t, "ns_per_cell": 1e9 * t / n**3, "compile_s": compile_s})
            print(f"{n:4d}^3 cells: {1e3 * t:9.2f} ms/step ({1e9 * t / n**3:6.1f} ns/cell), compile {compile_s:5.1f} s", flush=True)
        rows = out["cells"]
        out["cells_exponent"] = _slope([r["cells"] for r in rows], [r["ms_per_step"] for r in rows], a.fit_from_cells)
        out["cells_compile_exponent"] = _slope([r["cells"] for r in rows], [r["compile_s"] for r in rows], a.fit_from_cells)
        print(f"step time ~ cells^{out['cells_exponent']}, compile ~ cells^{out['cells_compile_exponent']}")
    if a.only in (None, "spheres"):
        cells = (64, 64, 192)
        fc, ft = _time(_config(cells, 0), a.steps, a.repeats, noise=False)
        out["spheres_grid"] = {"cells": list(cells), "fluid_ms_per_step": 1e3 * ft, "fluid_compile_s": fc}
        print(f"fluid step of {cells}: {1e3 * ft:.2f} ms/step, compile {fc:.1f} s", flush=True)
        for N in a.spheres:
            compile_s, t = _time(_config(cells, N), a.steps, a.repeats, noise=False)
            out["spheres"].append({"n": N, "ms_per_step": 1e3 * t, "spheres_ms_per_step": 1e3 * (t - ft), "compile_s": compile_s})
            print(f"{N:6d} spheres: {1e3 * t:9.2f} ms/step (spheres {1e3 * (t - ft):8.2f}), compile {compile_s:5.1f} s", flush=True)
        rows = out["spheres"]
        pos = [r for r in rows if r["spheres_ms_per_step"] > 0]
        out["spheres_exponent"] = _slope([r["n"] for r in pos], [r["spheres_ms_per_step"] for r in pos], a.fit_from_spheres)
        out["spheres_compile_exponent"] = _slope([r["n"] for r in rows], [r["compile_s"] for r in rows], a.fit_from_spheres)
        # at a fixed grid the spheres' cost is a fixed part (the transfers pad and fold whole fields)
        # plus a part per sphere: the least-squares line through the sizes up to 1000
        lin = [r for r in rows if r["n"] <= 1000]
        if len(lin) >= 2:
            b, c = np.polyfit([r["n"] for r in lin], [r["spheres_ms_per_step"] for r in lin], 1)
            out["spheres_linear_fit_ms"] = {"fixed": float(c), "per_sphere": float(b)}
        print(f"spheres' cost ~ N^{out['spheres_exponent']}, compile ~ N^{out['spheres_compile_exponent']}")
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
