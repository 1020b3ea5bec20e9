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

import dataclasses
import functools
import json
import sys
import time as _time
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from . import distributed, guards, io, parts, starts
from .config import CFL_CEILING, STORED_ABSENT, Config, ConfigAdvisory, advisories, load_config
from .driver import final
from .models import key_path_names, state_from_checkpoint
from .models import model_for_config as scene_model
from .models import diagnostics as dg
from .models._common import WALL_HISTORY_FIELDS
from .models.diagnostics import BED_DIAGNOSTICS as BED_DIAGNOSTICS
from .models.diagnostics import CONTACT_DIAGNOSTICS as CONTACT_DIAGNOSTICS
from .models.diagnostics import DIAGNOSTICS as DIAGNOSTICS
from .models.diagnostics import PARTICLE_DIAGNOSTICS as PARTICLE_DIAGNOSTICS
from .models.diagnostics import bed_diagnostics as bed_diagnostics
from .models.diagnostics import fluid_diagnostics as fluid_diagnostics
from .particles import faces_from_bc, reallocate
from .particles.state import WallHistory, add_walls, wall_faces
from .recorder import Recorder
from .recorder import state_arrays as state_arrays  # the checkpoint contents (re-exported)
from .scene import (
    Scene,
    clock,
    fluid_of,
    initial_state,
    make_step,
    params_from_config,
    particle_faces,
    particles_of,
    scene_from_config,
    spheres_above_sieve,
    with_time_origin,
)
from .sharding import place

class SimulationError(RuntimeError):
    """The run went unstable: the message names the step and the quantity."""


@functools.lru_cache(maxsize=64)
def compiled_chunk(scene: Scene, n: int):
    """jit-compiled ``(state, params) -> state`` advancing ``n`` steps (static)."""
    return jax.jit(final(make_step(scene), n))


@functools.lru_cache(maxsize=64)
def compiled_step(scene: Scene):
    return jax.jit(make_step(scene))


def diagnostic_names(scene: Scene) -> tuple:
    """The names of a scene's diagnostics, in the run file's order."""
    return dg.names(scene.model.diagnostic_groups)


def diagnostics(state, params, scene: Scene) -> dict:
    """Scalar diagnostics of a scene's state (jit-able; its model's). Units: SI."""
    return scene.model.diagnostics(state, params, scene)


@functools.lru_cache(maxsize=64)
def scene_diagnostics(scene: Scene):
    """``(state, params) -> diagnostics`` of a scene (un-jitted)."""
    return functools.partial(diagnostics, scene=scene)


@functools.lru_cache(maxsize=64)
def compiled_diagnostics(scene: Scene):
    return jax.jit(scene_diagnostics(scene))


def _nonfinite_fields(state) -> list[str]:
    fluid = fluid_of(state)
    bad = []
    if fluid is not None:
        names = {"u": fluid.vel[0], "v": fluid.vel[1], "w": fluid.vel[2], "p": fluid.p}
        bad = [k for k, v in names.items() if not bool(jnp.all(jnp.isfinite(v)))]
    kin = particles_of(state)
    if kin is not None:
        for name, arr in zip(("particle position", "particle velocity", "particle spin"), kin):
            if not bool(jnp.all(jnp.isfinite(arr))):
                bad.append(name)
    return bad


def _find_bad_step(scene: Scene, state, params, n: int) -> tuple[int, list[str]]:
    step = compiled_step(scene)
    for _ in range(n):
        state = step(state, params)
        bad = _nonfinite_fields(state)
        if bad:
            return int(clock(state)[1]), bad
    return int(clock(state)[1]), []  # pragma: no cover - replay is deterministic


def _find_cfl_step(scene: Scene, state, params, n: int) -> tuple[int, float, float]:
    """Replay a chunk step by step: the first step whose CFL number exceeds the ceiling, that CFL
    number and the largest velocity then."""
    step, diag = compiled_step(scene), compiled_diagnostics(scene)
    for _ in range(n):
        state = step(state, params)
        d = diag(state, params)
        if float(d["cfl"]) > CFL_CEILING:
            return int(clock(state)[1]), float(d["cfl"]), float(d["max_velocity"])
    return int(clock(state)[1]), float(d["cfl"]), float(d["max_velocity"])  # pragma: no cover - deterministic


def stable_checkpoint(model, arrays: dict, fmt: int) -> dict:
    """Checkpoint ``arrays`` of format ``fmt`` under the model's stable names: files of formats up
    to :data:`io.KEY_PATH_FORMAT` named their fields by the state's key paths
    (:func:`fluidbed_jax.models.key_path_names`); their derived fields (fixed spheres' stencils)
    are dropped, a restart rebuilds them."""
    if fmt > io.KEY_PATH_FORMAT:
        return dict(arrays)
    legacy = key_path_names(model)
    return {legacy[k]: v for k, v in arrays.items() if k in legacy}


# keys a restart may change: the run's length and output, its time step (the clock goes on from the
# checkpoint's time: _clock_origin), and a particle sieve below the outflow (it adds walls for the
# spheres with empty contact histories, _add_sieve_walls) or its height (spheres above it are refused),
# and the IB transfers' implementation (the same values to round-off)
_RESTART_FREE_KEYS = {("run", "steps"), ("run", "output"), ("run", "name"), ("run", "devices"), ("run", "shard_axis"), ("run", "processes"),
                      ("run", "dt"), ("particles", "top_sieve"), ("particles", "sieve_gap"), ("ib", "transfer")}


def _clock_origin(cfg: Config, stored: dict, attrs: dict, state) -> tuple[float, float | None]:
    """``(time_origin, old_dt)`` for a restart: the clock reads ``time_origin + step * dt``.

    The checkpoint records the ``dt`` and origin it was written with (``clock`` attribute; files
    without it ran at their config's ``dt`` from origin 0). With the same ``run.dt`` the recorded
    origin is kept, so that a restart of a restart is bitwise the uninterrupted run; with another
    ``run.dt`` the origin becomes ``t - step * dt`` at the checkpoint (``old_dt`` is then the previous
    step, else ``None``)."""
    rec = json.loads(attrs.get("clock", "") or "{}")
    dt_ck = float(rec.get("dt", stored.get("run", {}).get("dt", cfg.run.dt)))
    origin = float(rec.get("time_origin", 0.0))
    t, s = (np.asarray(x) for x in clock(state))
    if cfg.run.dt == dt_ck:
        # A clock that is not origin + step * dt to within a tenth of a step (or float32 rounding) was
        # a running sum (CFD-DEM files written before its clock was made exact): it goes on from
        # the checkpoint's time, so that the record's time never steps back.
        if abs(float(t) - (origin + int(s) * dt_ck)) > max(0.1 * dt_ck, 1e-6 * abs(float(t))):
            return float(t) - int(s) * dt_ck, None
        return origin, None
    return float(t) - int(s) * cfg.run.dt, dt_ck


def _add_sieve_walls(cfg: Config, arrays: dict) -> dict:
    """A sieve added on restart: insert an empty contact history (zeros) for each new sphere wall,
    at its place in the wall order (:attr:`ParticleScene.walls`: by axis, then side).

    Decided from the checkpoint's wall histories, not from the run file's first config: a sieve
    added on an earlier restart is already there."""
    hist = {k: np.asarray(arrays[k]) for k in WALL_HISTORY_FIELDS if k in arrays}
    if not cfg.has_particles or not hist:
        return arrays
    have = next(iter(hist.values())).shape[1]
    plain, want = wall_faces(faces_from_bc(cfg.bc)), wall_faces(particle_faces(cfg))
    if have == len(want):
        return arrays
    if not cfg.particles.top_sieve or have != len(plain):
        raise io.RunFileError(
            f"--restart: the checkpoint's spheres have {have} walls, the config {len(want)}: particles.top_sieve "
            "may be added on restart, not removed (spheres may rest on it)"
        )
    walls = add_walls(WallHistory(**{a: hist[k] for k, a in WALL_HISTORY_FIELDS.items()}), plain, want)
    return {**arrays, **{k: np.asarray(getattr(walls, a)) for k, a in WALL_HISTORY_FIELDS.items()}}


def _check_restart_compatible(cfg: Config, stored: dict) -> None:
    """Refuse a restart whose config differs from the run file's in a key that shapes the run.

    A key the run file does not record (it was added to the schema after the file was written) is
    compared with its schema default: a new key's default is the behaviour of the code before it."""
    new = cfg.to_dict()
    defaults = Config().to_dict()
    for sec, vals in new.items():
        for key, val in vals.items():
            if (sec, key) in _RESTART_FREE_KEYS:
                continue
            old = stored.get(sec, {}).get(key, STORED_ABSENT.get((sec, key), defaults[sec][key]))
            if old != val:
                raise io.RunFileError(
                    f"--restart: {sec}.{key} = {val!r} in the config but {old!r} in the run file; "
                    f"only {', '.join(f'{a}.{b}' for a, b in sorted(_RESTART_FREE_KEYS))} may change on restart"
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
            post = {}
            if "cfl" in diags:
                post.update(cfl=f"{float(diags['cfl']):.3f}", umax=f"{float(diags['max_velocity']):.3g}")
            if "particle_mean_height" in diags:
                post.update(zp=f"{1e3 * float(diags['particle_mean_height']):.2f}mm")
            self.bar.set_postfix(**post)
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _Log:
    """One line per snapshot chunk (and at the last step) on ``stream``: the step, the simulated time,
    the wall seconds per step over the chunks since the last line (the first line's include the
    compile, and say so; chunks redone with larger capacities count to the steps they redid) and,
    with gas, the CFL number and max|u|."""

    def __init__(self, stream, total: int, every: int):
        self.stream, self.total, self.every = stream, total, every
        self.steps, self.seconds, self.first = 0, 0.0, True

    def spent(self, seconds: float):
        """A chunk call's seconds, kept or redone."""
        self.seconds += seconds

    def chunk(self, index: int, state, n: int, diags: dict):
        if self.stream is None:
            return
        self.steps += n
        step, t = int(clock(state)[1]), float(clock(state)[0])
        if index % self.every and step < self.total:
            return
        rate = f"{self.seconds / self.steps:.4g} s per step over {self.steps} steps" + (" (incl. compile)" if self.first else "")
        gas = f", CFL {diags['cfl']:.3f}, max|u| {diags['max_velocity']:.3g} m/s" if "cfl" in diags else ""
        print(f"fluidbed: step {step} of {self.total} (t = {t:.6g} s): {rate}{gas}", file=self.stream, flush=True)
        self.steps, self.seconds, self.first = 0, 0.0, False


def default_output(cfg: Config) -> Path:
    return Path(cfg.run.output) if cfg.run.output else Path("runs") / f"{cfg.run.name}.h5"


@dataclasses.dataclass
class RunStart:
    """Where a run starts: its config, scene, state and parameters, the run file it writes (``path``,
    created or continued) and its clock (``time_origin``; the step is the state's)."""

    cfg: Config
    scene: Scene
    state: object
    params: object
    path: Path
    time_origin: float
    segment: int | None = None  # the run file's part-file segment (several processes: fluidbed_jax.parts)
    fresh: bool = True  # a new run file (a new run, or one from a start file): its first state is recorded


def start_run(config, restart=None, *, out=None, overwrite: bool = False, params=None) -> RunStart:
    """Load ``config``, build the scene and its state (fresh, or from the checkpoint of the run file
    ``restart``), and open the output: a new run file, or the restarted one (copied to ``out`` where
    ``out`` names another file). Refuses bad output names, an existing output without ``overwrite``,
    a restart that changes a key that shapes the run, and a run file beyond ``run.steps``; warns of
    settings where the stability map lost accuracy and of a changed time step."""
    cfg = load_config(config)
    if out is not None and Path(out).suffix not in (".h5", ".nc"):
        raise io.RunFileError(f"output {str(out)!r}: must end with .h5 or .nc")
    main = distributed.is_main()  # process 0 writes the run file (several processes: fluidbed_jax.distributed)
    fresh = restart is None or starts.is_start_file(restart)  # a new run file is created
    if restart is not None and fresh:  # a start file (fluidbed_jax.starts): its state, into a new run file
        arrays, stored, attrs, dropped = starts.read_start(restart)
        _check_restart_compatible(cfg, stored)
        scene, state = _restart_state(cfg, arrays, attrs, dropped)
        origin, old_dt = _clock_origin(cfg, stored, attrs, state)
        path = Path(out) if out is not None else default_output(cfg)
        if path.exists() and not overwrite:
            raise io.RunFileError(f"output {str(path)!r} exists: choose another --out or pass --overwrite "
                                  f"(a run from a start file writes a new run file)")
        io.check_output_dir(path)
    elif restart is not None:
        arrays, stored, attrs = io.read_checkpoint(restart, with_attrs=True)
        _check_restart_compatible(cfg, stored)
        scene, state = _restart_state(cfg, arrays, attrs)
        origin, old_dt = _clock_origin(cfg, stored, attrs, state)
        path = Path(out) if out is not None else Path(restart)
        distributed.barrier("fluidbed-restart-read")  # every process has read the checkpoint
        if main and path.resolve() != Path(restart).resolve():
            io.copy_run_file(restart, path)
    else:
        origin, old_dt = 0.0, None
        scene = scene_from_config(cfg)
        path = Path(out) if out is not None else default_output(cfg)
        if path.exists() and not overwrite:
            raise io.RunFileError(f"output {str(path)!r} exists: choose another --out, pass --overwrite, or --restart from it")
        io.check_output_dir(path)  # before the initial state, which may settle a packing and cache it beside the output
        state = _initial_state_once(cfg, scene)
    if params is None:
        params = params_from_config(cfg, scene)
    if origin != 0.0:
        params = with_time_origin(params, origin, scene)
    if fresh and main:
        if overwrite and path.exists():
            for part in parts.part_files(path):
                part.unlink()
            path.unlink()
        io.create_run_file(path, scene.grid, cfg.to_dict(), np.dtype(scene.precision), diagnostic_names(scene),
                           fluid=scene.fluid, n_particles=cfg.particles.count)
    if scene.devices > 1:
        state = place(state, scene.devices, scene.shard_axis)
    start_step = int(clock(state)[1])
    if start_step > cfg.run.steps:
        raise io.RunFileError(f"--restart: the run file is at step {start_step}, beyond run.steps = {cfg.run.steps}")
    for msg in advisories(cfg):  # the input is valid; settings where the stability map lost accuracy
        warnings.warn(msg, ConfigAdvisory, stacklevel=3)
    if old_dt is not None:
        warnings.warn(
            f"run.dt changes from {old_dt:g} s to {cfg.run.dt:g} s at step {start_step} (t = {float(clock(state)[0]):.6g} s): "
            "the clock goes on from the checkpoint's time. The first step extrapolates the old step's gas tendency "
            "as if the step had not changed (first order for that one step), and the contact duration "
            "(collisions.contact_substeps * dt / substeps) and stiffness follow the new step, for contacts in progress too",
            RuntimeWarning, stacklevel=3)
    if not fresh and main:
        io.update_config(path, cfg.to_dict())  # the config in effect from here on (the earlier ones kept)
        io.drop_records_after(path, start_step)  # a chunk recorded but not checkpointed (a kill in between)
    return RunStart(cfg, scene, state, params, path, origin, _segment(scene, path), fresh)


def _initial_state_once(cfg: Config, scene: Scene):
    """The initial state; over several processes process 0 builds it first (a packing it settles
    is cached beside the output), and the others then read the cache instead of settling it too."""
    if not distributed.is_main():
        distributed.barrier("fluidbed-initial-state")
    state = initial_state(cfg, scene)
    if distributed.is_main():
        distributed.barrier("fluidbed-initial-state")
    return state


def _segment(scene: Scene, path: Path) -> int | None:
    """The part-file segment this run writes (:mod:`fluidbed_jax.parts`): one per (re)start of a run
    over several processes, or of a run file once written by several; ``None``: one process writes
    the run file alone."""
    procs = distributed.process_count()
    distributed.barrier("fluidbed-run-file")  # process 0 has created or updated the run file
    if not scene.fluid or (procs == 1 and not parts.is_parts_file(path)):
        return None
    if distributed.is_main():
        parts.begin_segment(path, procs, scene.shard_axis)
    distributed.barrier("fluidbed-segment")
    return parts.segment_count(path) - 1


def run(
    config,
    out=None,
    *,
    restart=None,
    overwrite: bool = False,
    progress: bool = False,
    params=None,
    log=None,
) -> dict:
    """Run a config to its output file.

    Args:
        config: a :class:`Config`, a TOML path, or a dict.
        out: output path (default ``run.output`` or ``runs/<name>.h5``).
        restart: a run file to continue from (appends to it unless ``out`` names another file).
        overwrite: replace an existing output (never done silently).
        progress: show a progress bar on stderr.
        params: optional :class:`FluidParams` to use instead of the config's (sweeps, gradients).
        log: a text stream that gets one line per snapshot (:class:`_Log`: step, simulated time,
            wall seconds per step since the last line, CFL), for runs in the background.
    Returns:
        summary dict: ``path``, ``steps``, ``wall_s``, ``compile_s``, ``steps_per_s``, final diagnostics.
    """
    st = start_run(config, restart, out=out, overwrite=overwrite, params=params)
    cfg, scene, state, params, total = st.cfg, st.scene, st.state, st.params, st.cfg.run.steps
    recorder = Recorder(st.path, cfg.run.snapshot_every, cfg.run.dt, st.time_origin, segment=st.segment)
    start_step = int(clock(state)[1])
    diags = _diagnostics_of(scene, state, params)
    if st.fresh:  # the first state (a start file's too) with a snapshot
        recorder.record(scene, state, 0, start_step >= total, diags)
    bar = _Progress(total, start_step, progress)
    logger = _Log(log, total, cfg.run.snapshot_every)
    t0 = _time.perf_counter()
    compile_s, chunk_index, redo = None, start_step // cfg.run.chunk, 0
    try:
        while int(clock(state)[1]) < total:
            n = min(cfg.run.chunk, total - int(clock(state)[1]))
            state = _reset_max_overlap(scene, state)
            chunk, seconds = _run_chunk(scene, state, params, n, redo)
            compile_s = seconds if compile_s is None else compile_s  # first call: compile + run (reported apart)
            logger.spent(seconds)
            verdict = guards.judge(chunk)
            if verdict.action == "redo":
                if progress:
                    print(f"fluidbed: {verdict.message}", file=sys.stderr)
                else:
                    warnings.warn(verdict.message, RuntimeWarning, stacklevel=2)
                scene, state = _reallocate(scene, state, verdict.grown, factor=verdict.factor)
                redo += 1
                continue
            if verdict.action == "stop":
                raise SimulationError(verdict.message)
            state, diags, redo = chunk.new, chunk.diagnostics, 0
            chunk_index += 1
            recorder.record(scene, state, chunk_index, int(clock(state)[1]) >= total, diags)
            bar.update(n, diags)
            logger.chunk(chunk_index, state, n, diags)
    finally:
        bar.close()
    wall = _time.perf_counter() - t0
    steps_done = int(clock(state)[1]) - start_step
    return {"path": str(st.path), "steps": steps_done, "final_step": int(clock(state)[1]), "time": float(clock(state)[0]),
            "wall_s": wall, "compile_s": compile_s or 0.0, "steps_per_s": steps_done / wall if wall > 0 else float("nan"),
            "diagnostics": diags, "state": state, "scene": scene}


def _diagnostics_of(scene: Scene, state, params) -> dict:
    return {k: float(v) for k, v in compiled_diagnostics(scene)(state, params).items()}


def _run_chunk(scene: Scene, state, params, n: int, redo: int):
    """``n`` steps from ``state``: the :class:`guards.Chunk` the guards judge, and the call's seconds."""
    fn = compiled_chunk(scene, n)
    tc = _time.perf_counter()
    new = fn(state, params)
    jax.block_until_ready(new)
    seconds = _time.perf_counter() - tc
    bad = _nonfinite_fields(new)
    return guards.Chunk(
        model=scene.model, old=state, new=new, params=params, first_step=int(clock(state)[1]), steps=n, fluid=scene.fluid, bad=bad,
        diagnostics=None if bad else _diagnostics_of(scene, new, params), redo=redo, max_redo=MAX_REDO,
        replay_nonfinite=lambda: _find_bad_step(scene, state, params, n),
        replay_cfl=lambda: _find_cfl_step(scene, state, params, n)), seconds


def _reset_max_overlap(scene: Scene, state):
    ps = scene.model.particle_state(state)
    if ps is None:
        return state
    return scene.model.with_particle_state(state, dataclasses.replace(ps, max_overlap=jnp.zeros_like(ps.max_overlap)))


def _reallocate(scene: Scene, state, failed, factor: float = 1.5):
    model = scene.model
    pscene, ps = reallocate(scene.particles, model.particle_state(state), failed, factor)
    return model.with_particle_scene(scene, pscene), model.with_particle_state(state, ps)


# reallocations of one chunk before the run stops (each grows the short capacities by 1.5)
MAX_REDO = 5


def _restart_scene(cfg: Config, arrays: dict, attrs: dict) -> Scene:
    # free spheres: size the particle scene from the checkpointed positions (no packing is redone)
    pos = np.asarray(arrays["sphere_position"]) if "sphere_position" in arrays and scene_model(cfg).scene_needs_positions else None
    if pos is not None and cfg.particles.top_sieve:
        top = cfg.particle_box()
        above = spheres_above_sieve(cfg, pos)
        if above.size:
            raise io.RunFileError(f"--restart with particles.top_sieve: sphere(s) {above[:10].tolist()} of the checkpoint "
                                  f"are above the sieve at {[round(1e3 * b, 4) for b in top]} mm")
    scene = scene_from_config(cfg, positions=pos)
    caps = json.loads(attrs.get("particle_scene", "{}") or "{}")
    if scene.particles is not None and caps:
        scene = scene.model.with_particle_scene(scene, dataclasses.replace(scene.particles, **caps))
    return scene


def _restart_state(cfg: Config, arrays: dict, attrs: dict, dropped: tuple = ()):
    """``(scene, state)`` from checkpoint ``arrays``; the fields a checkpoint's format lacks and those
    in ``dropped`` (a start file's, :data:`starts.DROPPED_FIELDS`) start as in a new run."""
    fmt = attrs.get("checkpoint_format", io.CHECKPOINT_FORMAT)
    arrays = _add_sieve_walls(cfg, stable_checkpoint(scene_model(cfg), arrays, fmt))
    scene = _restart_scene(cfg, arrays, attrs)
    added = io.fields_added_since(fmt) + tuple(dropped)
    return scene, state_from_checkpoint(scene.model, arrays, _template(cfg, scene, arrays), added, error=io.RunFileError)


def checkpoint_state(path, changes: dict | None = None, with_params: bool = False):
    """``(config, scene, state)`` of a run file's checkpoint: the state a ``--restart`` continues
    from, e.g. a fluidized start for short-horizon gradients. ``changes``: dotted config keys to
    override (e.g. ``{"run.precision": "float64"}``: the state is cast to the new precision).
    ``with_params``: also return the parameters a restart would step with (``params_from_config``
    with the clock's origin, which is nonzero once ``run.dt`` changed during the run), as a fourth item."""
    arrays, stored, attrs = io.read_checkpoint(path, with_attrs=True)
    cfg = load_config(stored)
    if changes:
        cfg = cfg.replace(changes)
    scene, state = _restart_state(cfg, arrays, attrs)
    if not with_params:
        return cfg, scene, state
    origin, _ = _clock_origin(cfg, stored, attrs, state)
    params = params_from_config(cfg, scene)
    return cfg, scene, state, (with_time_origin(params, origin, scene) if origin != 0.0 else params)


def _template(cfg: Config, scene: Scene, arrays: dict):
    pos = np.asarray(arrays["sphere_position"]) if "sphere_position" in arrays else None
    return initial_state(cfg, scene, positions=pos)


def advance(scene: Scene, state, params, steps: int, chunk: int = 100):
    """Advance ``steps`` steps in memory (no output): for tests, sweeps and gradients."""
    while steps > 0:
        n = min(chunk, steps)
        state = compiled_chunk(scene, n)(state, params)
        steps -= n
    return state
