"""Run driver: chunks of ``lax.scan`` steps, diagnostics and output between chunks.

* The chunk (``n`` steps) is one jit-compiled function, cached per ``(scene, n)``: runs with the same
  scene but other physical parameters (arrays) reuse it without recompiling.
* Between chunks (outside jit): finiteness check, diagnostics, snapshot, checkpoint. If a chunk produced
  NaN/inf, the chunk is replayed step by step from its (kept) starting state to name the first bad step
  and field; the file keeps every earlier chunk and the last good checkpoint.
* A chunk whose CFL number exceeds the hard ceiling stops the run the same way (the step is unstable
  before NaNs appear).
"""

from __future__ import annotations

import functools
import sys
import time as _time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import io
from .config import CFL_CEILING, Config, load_config
from .fluid import operators as ops
from .fluid.step import FluidState
from .grid import INFLOW, OUTFLOW
from .scene import Scene, initial_state, make_step, params_from_config, scene_from_config

DIAGNOSTICS = (
    "max_divergence",
    "relative_divergence",
    "kinetic_energy",
    "max_velocity",
    "cfl",
    "inflow_flux",
    "outflow_flux",
    "outflow_minus_inflow",
)


class SimulationError(RuntimeError):
    """The run went unstable: the message names the step and the quantity."""


@functools.lru_cache(maxsize=64)
def compiled_chunk(scene: Scene, n: int):
    """jit-compiled ``(state, params) -> state`` advancing ``n`` steps (static)."""
    step = make_step(scene)

    def chunk(state, params):
        return jax.lax.scan(lambda s, _: (step(s, params), None), state, None, length=n)[0]

    return jax.jit(chunk)


@functools.lru_cache(maxsize=64)
def compiled_step(scene: Scene):
    return jax.jit(make_step(scene))


def diagnostics(state: FluidState, params, grid) -> dict:
    """Scalar diagnostics of a state (jit-able). Units: SI."""
    vel = state.vel
    div = ops.divergence(vel, grid)
    max_div = jnp.max(jnp.abs(div))
    umax = [jnp.max(jnp.abs(u)) for u in vel]
    vmax = jnp.maximum(jnp.maximum(umax[0], umax[1]), umax[2])
    h = grid.spacing
    centred = [ops.cell_centred(vel[c], c, grid) for c in range(3)]
    ke = 0.5 * params.density * grid.cell_volume * sum(jnp.sum(x * x) for x in centred)
    cfl = params.dt * sum(umax[a] / h[a] for a in range(3))
    flux = ops.boundary_flux(vel, grid)
    kinds = grid.face_kinds()
    zero = jnp.zeros((), div.dtype)
    inflow = sum((-flux[k] for k in flux if kinds[k] == INFLOW), zero)
    outflow = sum((flux[k] for k in flux if kinds[k] == OUTFLOW), zero)
    return {
        "max_divergence": max_div,
        "relative_divergence": max_div * min(h) / jnp.maximum(vmax, jnp.finfo(div.dtype).tiny),
        "kinetic_energy": ke,
        "max_velocity": vmax,
        "cfl": cfl,
        "inflow_flux": inflow,
        "outflow_flux": outflow,
        "outflow_minus_inflow": outflow - inflow,
    }


@functools.lru_cache(maxsize=64)
def compiled_diagnostics(scene: Scene):
    return jax.jit(functools.partial(diagnostics, grid=scene.grid))


def _nonfinite_fields(state: FluidState) -> list[str]:
    names = {"u": state.vel[0], "v": state.vel[1], "w": state.vel[2], "p": state.p}
    return [k for k, v in names.items() if not bool(jnp.all(jnp.isfinite(v)))]


def _find_bad_step(scene: Scene, state: FluidState, params, n: int) -> tuple[int, list[str]]:
    step = compiled_step(scene)
    for _ in range(n):
        state = step(state, params)
        bad = _nonfinite_fields(state)
        if bad:
            return int(state.step), bad
    return int(state.step), []  # pragma: no cover - replay is deterministic


def state_arrays(state: FluidState) -> dict:
    u, v, w = state.vel
    hu, hv, hw = state.tendency
    return {"u": u, "v": v, "w": w, "p": state.p, "hu": hu, "hv": hv, "hw": hw, "time": state.time, "step": state.step}


def state_from_arrays(arrays: dict, scene: Scene) -> FluidState:
    dt = scene.dtype
    expected = {n: scene.grid.component_shape(c) for c, n in enumerate(("u", "v", "w"))}
    for n, shape in expected.items():
        if arrays[n].shape != shape:
            raise io.RunFileError(f"checkpoint field {n} has shape {arrays[n].shape}, the config's grid needs {shape}")
    a = {k: jnp.asarray(v) for k, v in arrays.items()}
    return FluidState(
        vel=(a["u"].astype(dt), a["v"].astype(dt), a["w"].astype(dt)),
        p=a["p"].astype(dt),
        tendency=(a["hu"].astype(dt), a["hv"].astype(dt), a["hw"].astype(dt)),
        time=a["time"].astype(dt),
        step=a["step"].astype(jnp.int32),
    )


_RESTART_FREE_KEYS = {("run", "steps"), ("run", "output"), ("run", "name")}


def _check_restart_compatible(cfg: Config, stored: dict) -> None:
    new = cfg.to_dict()
    for sec, vals in new.items():
        for key, val in vals.items():
            if (sec, key) in _RESTART_FREE_KEYS:
                continue
            old = stored.get(sec, {}).get(key)
            if old != val:
                raise io.RunFileError(
                    f"--restart: {sec}.{key} = {val!r} in the config but {old!r} in the run file; "
                    f"only run.steps, run.output and run.name may change on restart"
                )


class _Progress:
    def __init__(self, total: int, initial: int, enabled: bool):
        self.enabled = enabled
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="step", file=sys.stderr, dynamic_ncols=True)

    def update(self, n, diags):
        if self.bar is not None:
            self.bar.set_postfix(cfl=f"{float(diags['cfl']):.3f}", umax=f"{float(diags['max_velocity']):.3g}")
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def default_output(cfg: Config) -> Path:
    return Path(cfg.run.output) if cfg.run.output else Path("runs") / f"{cfg.run.name}.h5"


def run(
    config,
    out=None,
    *,
    restart=None,
    overwrite: bool = False,
    progress: bool = False,
    params=None,
) -> dict:
    """Run a config to its output file.

    Args:
        config: a :class:`Config`, a TOML path, or a dict.
        out: output path (default ``run.output`` or ``runs/<name>.h5``).
        restart: a run file to continue from (appends to it unless ``out`` names another file).
        overwrite: replace an existing output (never done silently).
        progress: show a progress bar on stderr.
        params: optional :class:`FluidParams` to use instead of the config's (sweeps, gradients).
    Returns:
        summary dict: ``path``, ``steps``, ``wall_s``, ``compile_s``, ``steps_per_s``, final diagnostics.
    """
    cfg = load_config(config)
    scene = scene_from_config(cfg)
    grid = scene.grid
    if params is None:
        params = params_from_config(cfg, scene)
    if restart is not None:
        arrays, stored = io.read_checkpoint(restart)
        _check_restart_compatible(cfg, stored)
        state = state_from_arrays(arrays, scene)
        path = Path(out) if out is not None else Path(restart)
        if path.resolve() != Path(restart).resolve():
            io.copy_run_file(restart, path)
    else:
        path = Path(out) if out is not None else default_output(cfg)
        if overwrite and path.exists():
            path.unlink()
        state = initial_state(cfg, scene)
        io.create_run_file(path, grid, cfg.to_dict(), np.dtype(scene.precision), DIAGNOSTICS)
    diag_fn = compiled_diagnostics(scene)
    start_step = int(state.step)
    total = cfg.run.steps
    if start_step > total:
        raise io.RunFileError(f"--restart: the run file is at step {start_step}, beyond run.steps = {total}")

    def record(state, chunk_index, final, d):
        t, s = float(state.time), int(state.step)
        io.append_diagnostics(path, t, s, d)
        every = cfg.run.snapshot_every
        if every > 0 and (chunk_index % every == 0 or final):
            io.append_snapshot(path, t, s, state.vel, state.p)
        io.write_checkpoint(path, state_arrays(state))
        return d

    diags = {k: float(v) for k, v in diag_fn(state, params).items()}
    if restart is None:
        record(state, 0, total == 0, diags)
    bar = _Progress(total, start_step, progress)
    t0 = _time.perf_counter()
    compile_s = 0.0
    chunk_index = start_step // cfg.run.chunk
    try:
        while int(state.step) < total:
            n = min(cfg.run.chunk, total - int(state.step))
            fn = compiled_chunk(scene, n)
            tc = _time.perf_counter()
            new = fn(state, params)
            jax.block_until_ready(new)
            if chunk_index == start_step // cfg.run.chunk:
                compile_s = _time.perf_counter() - tc  # first call: compile + run (reported apart)
            bad = _nonfinite_fields(new)
            if bad:
                s, fields = _find_bad_step(scene, state, params, n)
                raise SimulationError(
                    f"non-finite {', '.join(fields)} at step {s} (t = {float(state.time):.6g} s + ...); "
                    f"the run file keeps everything up to step {int(state.step)} and its checkpoint"
                )
            d = {k: float(v) for k, v in diag_fn(new, params).items()}
            if d["cfl"] > CFL_CEILING:
                raise SimulationError(
                    f"CFL number {d['cfl']:.3g} > {CFL_CEILING} at step {int(new.step)} (max |u| = "
                    f"{d['max_velocity']:.3g} m/s): the time step is unstable for this flow; reduce run.dt. "
                    f"The run file keeps everything up to step {int(state.step)}"
                )
            state, diags = new, d
            chunk_index += 1
            record(state, chunk_index, int(state.step) >= total, diags)
            bar.update(n, diags)
    finally:
        bar.close()
    wall = _time.perf_counter() - t0
    steps_done = int(state.step) - start_step
    return {
        "path": str(path),
        "steps": steps_done,
        "final_step": int(state.step),
        "time": float(state.time),
        "wall_s": wall,
        "compile_s": compile_s,
        "steps_per_s": steps_done / wall if wall > 0 else float("nan"),
        "diagnostics": diags,
        "state": state,
    }


def advance(scene: Scene, state: FluidState, params, steps: int, chunk: int = 100) -> FluidState:
    """Advance ``steps`` steps in memory (no output): for tests, sweeps and gradients."""
    while steps > 0:
        n = min(chunk, steps)
        state = compiled_chunk(scene, n)(state, params)
        steps -= n
    return state
