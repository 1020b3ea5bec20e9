"""``fluidbed`` command line: a thin layer over :mod:`fluidbed_jax.api`.

    fluidbed run CONFIG [--out PATH] [--restart PATH] [--overwrite] [--no-progress]
    fluidbed plan CONFIG
    fluidbed validate CASE [--option value ...] [--json]

Bad input (config, arguments, files) prints one ``error:`` line and exits with status 2; a run that
goes unstable prints the step and quantity and exits with status 1.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_BAD_INPUT = 2
EXIT_UNSTABLE = 1


def _fail(msg: str, code: int = EXIT_BAD_INPUT):
    print(f"error: {msg}", file=sys.stderr)
    return code


def _cmd_run(args) -> int:
    from .config import ConfigError, load_config
    from .io import RunFileError, open_run
    from .plotting import plot_run
    from .simulate import SimulationError, run

    try:
        cfg = load_config(args.config)
        res = run(cfg, out=args.out, restart=args.restart, overwrite=args.overwrite, progress=not args.no_progress)
    except (ConfigError, RunFileError) as exc:
        return _fail(str(exc))
    except SimulationError as exc:
        return _fail(str(exc), EXIT_UNSTABLE)
    path = Path(res["path"])
    png = path.with_suffix(".png")
    with open_run(path) as ds:
        plot_run(ds, png)
    d = res["diagnostics"]
    print(f"run {cfg.run.name}: {res['steps']} steps to step {res['final_step']} (t = {res['time']:.6g} s)")
    print(f"  wall {res['wall_s']:.2f} s (first chunk incl. compile {res['compile_s']:.2f} s), {res['steps_per_s']:.1f} steps/s")
    print(
        f"  final: max|u| = {d['max_velocity']:.4g} m/s, CFL = {d['cfl']:.3g}, KE = {d['kinetic_energy']:.4g} J, "
        f"max|div u| h/max|u| = {d['relative_divergence']:.2e}, outflow - inflow = {d['outflow_minus_inflow']:.3e} m^3/s"
    )
    print(f"  wrote {path} and {png}")
    return 0


def _cmd_plan(args) -> int:
    from .config import ConfigError, load_config
    from .scene import scene_from_config

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        return _fail(str(exc))
    scene = scene_from_config(cfg)
    g = scene.grid
    nbytes = 8 if cfg.run.precision == "float64" else 4
    # State: u, v, w, p, 3 tendencies; the step holds about 3 padded copies and 3 temporaries more.
    state_bytes = 7 * g.n_cells * nbytes
    peak = 4 * state_bytes
    s = cfg.stability()
    plan = {
        "name": cfg.run.name,
        "cells": list(g.shape),
        "n_cells": g.n_cells,
        "spacing_m": list(g.spacing),
        "boundaries": g.face_kinds(),
        "steps": cfg.run.steps,
        "dt_s": cfg.run.dt,
        "simulated_time_s": cfg.run.steps * cfg.run.dt,
        "chunks": -(-cfg.run.steps // cfg.run.chunk),
        "precision": cfg.run.precision,
        "viscous": scene.viscous,
        "poisson": scene.poisson,
        "state_memory_MB": state_bytes / 1e6,
        "peak_memory_estimate_MB": peak / 1e6,
        "fits_80GB_gpu": peak < 80e9,
        "velocity_scale_m_s": s["velocity_scale"],
        "cfl": s["cfl"],
        "viscous_number": s["viscous_number"],
    }
    if args.json:
        print(json.dumps(plan))
        return 0
    for k, v in plan.items():
        print(f"{k:>24}: {v}")
    return 0


def _cmd_validate(args) -> int:
    from .cases import CASES

    fn, options = CASES[args.case]
    kwargs = {name: getattr(args, name) for name, *_ in options}
    try:
        out = fn(**kwargs)
    except ValueError as exc:
        return _fail(str(exc))
    if args.json:
        print(json.dumps(out))
    else:
        print(f"case {out['case']}  ({out['wall_s']:.2f} s)")
        for key in ("params", "measured", "reference", "error"):
            print(f"  {key}:")
            for k, v in out[key].items():
                print(f"    {k}: {v}")
    return 0


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, no usage dump
        self.exit(EXIT_BAD_INPUT, f"error: {message} (see '{self.prog} --help')\n")


def build_parser():
    from .cases import CASES

    p = _Parser(prog="fluidbed", description="Particle-resolved DNS of gas-fluidized beds (JAX)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a config")
    r.add_argument("config")
    r.add_argument("--out", default=None, help="output .h5 (default: run.output or runs/<name>.h5)")
    r.add_argument("--restart", default=None, help="continue from this run file's checkpoint")
    r.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    r.add_argument("--no-progress", action="store_true")
    pl = sub.add_parser("plan", help="grid, steps, memory and stability numbers, without running")
    pl.add_argument("config")
    pl.add_argument("--json", action="store_true")
    v = sub.add_parser("validate", help="run a named validation case")
    vs = v.add_subparsers(dest="case", required=True, parser_class=_Parser)
    for name, (_, options) in CASES.items():
        c = vs.add_parser(name)
        for opt, typ, default, help_ in options:
            c.add_argument(f"--{opt.replace('_', '-')}", dest=opt, type=typ, default=default, help=help_)
        c.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "run":
        return _cmd_run(args)
    if args.command == "plan":
        return _cmd_plan(args)
    return _cmd_validate(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
