"""Gradients of a run's time-averaged diagnostics with respect to its physical parameters.

    value, grad = sensitivity(cfg, "kinetic_energy", ["fluid.viscosity"], window=(0.0, 1e-3))

The objective is the mean of one diagnostic of the run file schema (:func:`fluidbed_jax.simulate.diagnostics`:
``kinetic_energy``, ``particle_mean_force_z``, ``bed_height_mean``, ``pressure_drop``, ...) over the
steps whose end time lies in the window, for ``steps`` steps from the config's initial state; the
gradient is taken with respect to config keys (:data:`PARAMETERS`), each a leaf of the model's parameter
pytree, in SI units per unit of the key (e.g. per Pa s for ``fluid.viscosity``).

Memory: reverse mode stores the states it needs for the backward pass. The steps are grouped into
segments of ``segment`` steps (default about ``sqrt(steps)``, a divisor of ``steps`` where one is near); each segment is a ``jax.checkpoint``
of a ``lax.scan``, so the forward pass keeps one state per segment and the backward pass recomputes
one segment at a time: memory ~ (steps / segment + segment) states instead of ``steps``.
``segment = 0`` stores every step (no recomputation). Forward mode (``mode="forward"``, one
``jvp`` per key) needs no stored states and is cheaper for one or two keys.

Where gradients mean something: contacts, kernels and closures are differentiable (finite
gradients at contact onset, kernel support edges and the Ergun/Wen–Yu switch); over long windows
a fluidized bed is chaotic and the gradient of an instantaneous quantity grows exponentially with
the horizon. Short horizons are the usable form there (averaged over start states, e.g. seeds,
by calling this per start). The initial state is built from the config and held fixed: keys that
also shape it (the diameter of fixed IB spheres or of CFD-DEM particles, the inflow velocity
without a start-up ramp) are refused.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .config import Config, ConfigError
from .models import MODELS, model_for_config
from .scene import (
    initial_state,
    make_step,
    params_from_config,
    scene_from_config,
)
from .simulate import diagnostic_names, scene_diagnostics


def _all_keys() -> dict:
    out = {}
    for model in reversed(list(MODELS.values())):  # CFD-DEM's keys first: the gas's, the spheres', its own
        for key, d in model.differentiable.items():
            out.setdefault(key, d)
    return out


# Every differentiable config key of any model (:attr:`fluidbed_jax.models.AbstractModel.differentiable`
# says which model has which), with its unit scale: e.g. ``PARAMETERS["particles.diameter"].scale == 0.5``.
PARAMETERS = _all_keys()


def allowed_keys(model) -> list[str]:
    """The differentiable config keys of a model, in :data:`PARAMETERS` order."""
    return [k for k in PARAMETERS if k in model.differentiable]


_WALL_TWIN = {
    "particles.restitution": ("wall_restitution", -1.0),
    "particles.friction": ("wall_friction", -1.0),
    "particles.tangential_restitution": ("wall_tangential_restitution", -2.0),
}


def _leaves_of(cfg: Config, key: str, wrt=(), model=None):
    """The getter of the leaves ``key`` sets in the params of ``model`` (default: the config's): with
    its wall twin when the config leaves the wall's value at "same as the spheres" and the twin is
    not itself among the keys ``wrt``."""
    par = (model or model_for_config(cfg)).differentiable[key]
    twin = _WALL_TWIN.get(key)
    if twin is not None and f"particles.{twin[0]}" in wrt:
        twin = None

    def get(p):
        out = list(par.leaves(p))
        if twin is not None and getattr(cfg.particles, twin[0]) == twin[1]:
            out.append(getattr(p.particles, twin[0]))
        return out

    return get


def check_request(cfg: Config, objective: str, wrt, window=None, steps: int | None = None) -> tuple[int, tuple[float, float]]:
    """Validate an objective, keys, window and step count against the config's model.

    Returns ``(steps, (t0, t1))``. Raises :class:`ConfigError` naming what is wrong and what is allowed.
    """
    if cfg.run.devices > 1:
        raise ConfigError("run.devices: gradients run on one device (set run.devices = 1)")
    scene = scene_from_config(cfg)
    model = scene.model
    kind = model.name
    names = diagnostic_names(scene)
    if objective not in names:
        raise ConfigError(f"--objective {objective!r}: not a diagnostic of this {kind} run; allowed: {', '.join(names)}")
    if not wrt:
        raise ConfigError(f"--wrt: give at least one key; allowed for a {kind} run: {', '.join(allowed_keys(model))}")
    for key in wrt:
        if key not in model.differentiable:
            raise ConfigError(f"--wrt {key!r}: not a differentiable parameter of a {kind} run; allowed: {', '.join(allowed_keys(model))}")
    # The initial state is built once from the config and held fixed; keys that also shape it would
    # get a derivative without that dependence, so they are refused there.
    for key in wrt:
        if key in model.fixed_start_keys:
            raise ConfigError(f"--wrt {key}: a {kind} run's initial state depends on it ({model.fixed_start_keys[key]}), "
                              "which the gradient holds fixed; not available")
        if key == "boundary.inflow_velocity" and cfg.boundary.inflow_ramp_time == 0:
            raise ConfigError("--wrt boundary.inflow_velocity: without boundary.inflow_ramp_time the initial state's inflow "
                              "faces carry U0, which the gradient holds fixed; set an inflow ramp (> 0)")
    n = cfg.run.steps if steps is None else int(steps)
    if n < 1:
        raise ConfigError(f"--steps {n}: must be >= 1")
    t_end = n * cfg.run.dt
    t0, t1 = (0.0, t_end) if window is None else (float(window[0]), float(window[1]))
    if not (0.0 <= t0 < t1):
        raise ConfigError(f"--window {t0:g} {t1:g}: need 0 <= T0 < T1 (s)")
    if t0 >= t_end:
        raise ConfigError(f"--window {t0:g} {t1:g}: starts after the last step's time {t_end:g} s ({n} steps of {cfg.run.dt:g} s)")
    return n, (t0, min(t1, t_end))  # a window past the run's end is cut at it (reported so)


def _segments(n: int, segment: int | None) -> tuple[int, int, int]:
    """``(segment, full segments, remainder)``: ``segment = 0`` means no recomputation."""
    if segment is None:
        # about sqrt(n); a divisor of n where one is near (one compiled segment, no remainder)
        root = math.sqrt(n)
        near = [d for d in range(max(2, int(root / 2)), int(2 * root) + 1) if n % d == 0]
        segment = min(near, key=lambda d: abs(d - root)) if near else max(1, math.isqrt(n - 1) + 1)
    if segment <= 0 or segment >= n:
        return n, 1, 0
    return segment, n // segment, n % segment


class _StepSolver(diffrax.AbstractSolver):
    """A diffrax solver whose step is one call of ``step_fn(y, args)`` (here: one step of a model,
    with ``y = (objective sum, encoded (state, step index))``); the vector field is unused. It lets
    diffrax's :class:`RecursiveCheckpointAdjoint` (online binomial checkpointing, Stumm & Walther
    2010) drive the rollout: the same steps in the same order (fixed step size 1, ``max_steps`` of them)."""

    step_fn: Callable = eqx.field(static=True)
    term_structure = diffrax.AbstractTerm
    interpolation_cls = diffrax.LocalLinearInterpolation

    def order(self, terms):
        return 1

    def init(self, terms, t0, t1, y0, args):
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        y1 = self.step_fn(y0, args)
        return y1, None, dict(y0=y0, y1=y1), None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):  # pragma: no cover - no vector field
        raise NotImplementedError


CHECKPOINTING = ("segments", "recursive", "store")


def _float_codec(template, dtype):
    """``(encode, decode)`` between a pytree and one whose integer and boolean leaves are stored as
    floats of ``dtype`` (exact up to 2^24 in float32, 2^53 in float64; the layout is fixed by ``template``)."""
    kinds = [jnp.asarray(x).dtype for x in jax.tree.leaves(template)]
    treedef = jax.tree.structure(template)

    def enc(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if (x.dtype == jnp.bool_ or jnp.issubdtype(x.dtype, jnp.integer)) else x

    def dec(y):
        out = []
        for x, kind in zip(jax.tree.leaves(y), kinds):
            if kind == jnp.bool_:
                out.append(jax.lax.stop_gradient(x) > 0.5)
            elif jnp.issubdtype(kind, jnp.integer):
                out.append(jnp.round(jax.lax.stop_gradient(x)).astype(kind))
            else:
                out.append(x)
        return jax.tree.unflatten(treedef, out)

    return (lambda tree: jax.tree.map(enc, tree)), dec


def make_objective(cfg: Config, objective: str, wrt, window=None, steps: int | None = None, segment: int | None = None,
                   checkpointing: str = "segments", checkpoints: int | None = None, start=None):
    """``(f, theta0)``: ``f(theta, state=None) -> scalar``, ``theta`` a dict ``key -> value`` (SI, the config's units).

    ``f`` is pure and jit-able; differentiate it with :func:`jax.grad`, :func:`jax.jvp` or vmap it.
    ``state``: the start (a state of the config's scene, e.g. a run file's checkpoint, or the members
    of an ensemble of starts through one compiled ``f``); ``None``: the state of ``start``.
    ``start``: ``(scene, state)`` or ``(scene, state, params)``, e.g.
    ``simulate.checkpoint_state(run_file, with_params=True)[1:]`` (the parameters a restart steps
    with, whose clock origin is not zero once ``run.dt`` changed during the run; without them the
    config's); ``None``: the config's scene and initial state.
    ``checkpointing``: ``"segments"`` (``jax.checkpoint`` per segment of ``segment`` steps),
    ``"store"`` (every step kept) or ``"recursive"`` (diffrax's ``RecursiveCheckpointAdjoint`` with
    ``checkpoints`` stored states, default diffrax's; reverse mode only).
    """
    if checkpointing not in CHECKPOINTING:
        raise ConfigError(f"checkpointing {checkpointing!r}: allowed {', '.join(CHECKPOINTING)}")
    if checkpointing == "store":
        segment = 0
    n, (t0, t1) = check_request(cfg, objective, wrt, window, steps)
    scene, state0, params0 = (scene_from_config(cfg), None, None) if start is None else (tuple(start) + (None,))[:3]
    step = make_step(scene)
    if state0 is None:
        state0 = initial_state(cfg, scene)
    if params0 is None:
        params0 = params_from_config(cfg, scene)
    dt = cfg.run.dt
    # weight of each step's diagnostic: 1 / count for the steps whose end time is inside the window
    t_end = dt * np.arange(1, n + 1)
    inside = (t_end >= t0 - 1e-12 * dt) & (t_end <= t1 + 1e-12 * dt)
    if not inside.any():
        raise ConfigError(f"--window {t0:g} {t1:g}: no step ends inside it (dt = {dt:g} s)")
    weights = np.where(inside, 1.0 / inside.sum(), 0.0)
    seg, full, rest = _segments(n, segment)
    getters = {k: _leaves_of(cfg, k, wrt, scene.model) for k in wrt}
    scales = {k: PARAMETERS[k].scale for k in wrt}
    theta0 = {k: float(getters[k](params0)[0]) / scales[k] for k in wrt}
    state0_dtype = scene.dtype

    diag = scene_diagnostics(scene)

    def observe(s, p):
        return diag(s, p)[objective]

    def segment_fn(length):
        def run(carry, w, p):
            def body(c, wk):
                s, acc = c
                s = step(s, p)
                return (s, acc + wk * observe(s, p)), None

            return jax.lax.scan(body, carry, w)[0]

        return jax.checkpoint(run) if seg < n else run

    def with_theta(theta):
        p = params0
        for k in wrt:
            leaves = getters[k]
            value = jnp.asarray(theta[k]) * scales[k]
            p = eqx.tree_at(leaves, p, [jnp.broadcast_to(value, jnp.shape(x)).astype(jnp.result_type(x)) for x in leaves(p)])
        return p

    if checkpointing == "recursive":
        # diffrax casts every leaf of y to the time's floating dtype: integer and boolean state leaves
        # (step counters, neighbour lists, flags) travel as floats of the state's precision, and the
        # time is given in that precision so that no float leaf is promoted
        encode, decode = _float_codec((state0, jnp.zeros((), jnp.int32)), state0_dtype)
        if n >= 2 ** (24 if jnp.dtype(state0_dtype) == jnp.float32 else 53):
            raise ConfigError(f"checkpointing 'recursive': {n} steps exceed the exactly representable step count")

        def one_step(y, p):
            acc, (s, k) = y[0], decode(y[1])
            s = step(s, p)
            return acc + jnp.asarray(weights, state0_dtype)[k] * observe(s, p), encode((s, k + 1))

        solver = _StepSolver(one_step)

        def f_recursive(theta, state=None):
            start = state0 if state is None else state
            y0 = (jnp.zeros((), state0_dtype), encode((start, jnp.zeros((), jnp.int32))))
            sol = diffrax.diffeqsolve(
                diffrax.ODETerm(lambda t, y, a: y), solver, t0=jnp.asarray(0, state0_dtype), t1=jnp.asarray(n, state0_dtype),
                dt0=jnp.asarray(1, state0_dtype), y0=y0, args=with_theta(theta),
                saveat=diffrax.SaveAt(t1=True), stepsize_controller=diffrax.ConstantStepSize(), max_steps=n,
                adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=checkpoints), throw=False,
            )
            return sol.ys[0][-1]

        return f_recursive, theta0

    def f(theta, state=None):
        p = with_theta(theta)
        acc0 = jnp.zeros((), state0_dtype)
        carry = (state0 if state is None else state, acc0)
        w = jnp.asarray(weights, state0_dtype)
        if full > 0:
            ws = w[: full * seg].reshape(full, seg)
            run = segment_fn(seg)
            carry = jax.lax.scan(lambda c, wk: (run(c, wk, p), None), carry, ws)[0]
        if rest:
            carry = segment_fn(rest)(carry, w[full * seg:], p)
        return carry[1]

    return f, theta0


def sensitivity(cfg: Config, objective: str, wrt, window=None, steps: int | None = None, *, mode: str = "reverse",
                segment: int | None = None, checkpointing: str = "segments", checkpoints: int | None = None) -> dict:
    """The objective's value and its gradient with respect to the keys ``wrt``.

    Args:
        cfg: the run's config. objective: a diagnostic name (:func:`fluidbed_jax.simulate.diagnostic_names`).
        wrt: config keys of :data:`PARAMETERS`. window: ``(t0, t1)`` s (default: the whole run).
        steps: steps to run (default ``run.steps``). mode: ``"reverse"`` (one backward pass for all
            keys) or ``"forward"`` (one ``jvp`` per key). segment: steps per recomputed segment
            (default about ``sqrt(steps)``; 0: store every step). checkpointing, checkpoints: see
            :func:`make_objective` (``"recursive"`` is reverse mode only).

    Returns:
        ``{"objective", "value", "gradient": {key: d value / d key}, "wall_s", "mode", "steps", "window"}``;
        ``wall_s`` includes the compilation; ``window`` is the one used (cut at the run's end).
    """
    if mode not in ("reverse", "forward"):
        raise ConfigError(f"mode {mode!r}: allowed 'reverse' or 'forward'")
    if mode == "forward" and checkpointing == "recursive":
        raise ConfigError("checkpointing 'recursive' is reverse mode only: use mode 'reverse', or 'segments' for forward mode")
    n, win = check_request(cfg, objective, wrt, window, steps)
    f, theta0 = make_objective(cfg, objective, wrt, win, n, segment, checkpointing, checkpoints)
    dtype = jnp.float64 if cfg.run.precision == "float64" else jnp.float32
    theta = {k: jnp.asarray(v, dtype) for k, v in theta0.items()}
    t0 = time.perf_counter()
    if mode == "reverse":
        value, grad = jax.jit(jax.value_and_grad(f))(theta)
        grad = {k: float(v) for k, v in grad.items()}
    else:
        jvp = jax.jit(lambda th, tangent: jax.jvp(f, (th,), (tangent,)))
        grad = {}
        for k in wrt:
            tangent = {j: jnp.asarray(1.0 if j == k else 0.0, dtype) for j in wrt}
            value, d = jvp(theta, tangent)
            grad[k] = float(d)
    wall = time.perf_counter() - t0
    return {"objective": objective, "value": float(value), "gradient": grad, "wall_s": wall, "mode": mode,
            "steps": n, "window": list(win)}
