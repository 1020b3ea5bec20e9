"""Granular settling without fluid: random dense packings for initial beds.

Spheres start on a jittered simple-cubic lattice (non-overlapping by construction, random subset of
the top layer, small random velocities), then fall under gravity with the collision resolver of
:mod:`.resolver` and a viscous damping force ``-m v / tau`` and torque ``-I w / tau`` passed as the
external force (held constant over each outer step, as the fluid force would be), until the largest
speed drops below ``rest_speed``. The damping bounds every speed by the terminal value ``g tau``, so
the contact duration is chosen from it to keep the largest overlap near ``overlap`` d.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..driver import final
from .resolver import did_overflow, init_state, make_advance, overflow_reasons, particle_scene, reallocate
from .state import PERIODIC, WALL, ParticleParams, check_params


def lattice_positions(n, radius, box, faces, *, spacing=1.15, seed=0):
    """``n`` non-overlapping centres on a jittered simple-cubic lattice filling the box from z = 0 up."""
    rng = np.random.default_rng(seed)
    a = spacing * 2.0 * radius
    axes, counts = [], []
    for ax in range(2):
        L = box[ax]
        if faces[ax][0] == PERIODIC:
            k = int(L // a)
            if k < 1:
                raise ValueError(f"box side {'xy'[ax]} = {L} m is below one lattice spacing {a} m")
            axes.append((np.arange(k) + 0.5) * (L / k))
        else:
            # centres in [a/2, L - a/2]: a wall is at least half a lattice gap away, so the jitter
            # below (at most 0.45 of the gap) never pushes a sphere into it
            if L < a:
                raise ValueError(f"box side {'xy'[ax]} = {L} m is narrower than one lattice spacing {a} m")
            k = int((L - a) // a) + 1
            axes.append(a / 2 + (L - a - (k - 1) * a) / 2 + np.arange(k) * a)
        counts.append(k)
    per_layer = counts[0] * counts[1]
    layers = -(-n // per_layer)
    z0 = a / 2  # half a lattice gap above the floor (see the lateral walls)
    top = z0 + (layers - 1) * a + radius
    if top > box[2]:
        raise ValueError(f"box height {box[2]} m too small: {n} spheres need {top:.6g} m at lattice spacing {spacing} d")
    X, Y = np.meshgrid(axes[0], axes[1], indexing="ij")
    layer = np.stack([X.ravel(), Y.ravel()], axis=1)
    pos = []
    for k in range(layers):
        pts = np.concatenate([layer, np.full((per_layer, 1), z0 + k * a)], axis=1)
        pos.append(pts)
    pos = np.concatenate(pos)
    full = per_layer * (layers - 1)
    last = full + rng.permutation(per_layer)[: n - full]
    pos = np.concatenate([pos[:full], pos[last]])
    # Jitter within the gaps: minimum lattice gap a - 2R (periodic spacing >= a); keep 10 % of it.
    pos = pos + rng.uniform(-0.45, 0.45, pos.shape) * (a - 2.0 * radius)
    return pos


def packing_fraction(pos, radius, area, z_lo, z_hi):
    """Solid fraction of the slab ``z_lo < z < z_hi`` of cross-section ``area`` (exact sphere–slab volumes)."""
    z = np.asarray(pos)[:, 2]
    R = radius

    def below(t):  # volume of a sphere of radius R centred at 0 below height t
        t = np.clip(t, -R, R)
        return math.pi * (R * R * t - t**3 / 3.0 + 2.0 * R**3 / 3.0)

    vol = below(z_hi - z) - below(z_lo - z)
    return float(np.sum(vol) / (area * (z_hi - z_lo)))


def settle_packing(
    n: int,
    radius: float,
    box,
    *,
    faces=None,
    density: float = 1000.0,
    restitution: float = 0.5,
    friction: float = 0.1,
    gravity: float = 9.81,
    damping_time: float | None = None,
    overlap: float = 0.0025,
    rest_speed: float | None = None,
    max_time: float = 2.0,
    substeps: int = 8,
    contact_substeps: int = 8,
    chunk: int = 200,
    seed: int = 0,
    dtype=jnp.float64,
    return_state: bool = False,
):
    """Settle ``n`` spheres of radius ``radius`` (m) under gravity in ``box`` (m) until at rest.

    Args:
        faces: per axis (lo, hi) kinds; default periodic x and y, walls at the bottom and top.
        density, restitution, friction: sphere properties (the settling value of e only sets how fast
            the bed comes to rest; tangential restitution is 0.33).
        damping_time: ``tau`` of the damping (s), default ``2 sqrt(d / g)``; terminal speed ``g tau``.
        overlap: target largest overlap / d at the terminal speed (sets the contact duration).
        rest_speed: stop when every speed is below this (m/s), default ``1e-3 sqrt(g d)``.
        max_time: give up (RuntimeError) after this much simulated time (s).
        substeps, contact_substeps: resolver substeps per outer step and contact duration in substeps.
        chunk: outer steps per jitted chunk between host checks.
    Returns:
        (n, 3) numpy positions, or ``(positions, state, scene, params, info)`` with ``return_state``.
    """
    box = tuple(float(x) for x in box)
    if faces is None:
        faces = ((PERIODIC, PERIODIC), (PERIODIC, PERIODIC), (WALL, WALL))
    if faces[2][0] != WALL:
        raise ValueError("settle_packing needs a wall at the bottom (z = 0)")
    d = 2.0 * radius
    tau = 2.0 * math.sqrt(d / gravity) if damping_time is None else float(damping_time)
    v_term = gravity * tau
    t_c = overlap * d * math.pi / v_term
    dt = t_c * substeps / contact_substeps
    rest = 1e-3 * math.sqrt(gravity * d) if rest_speed is None else float(rest_speed)

    pos0 = lattice_positions(n, radius, box, faces, seed=seed)
    rng = np.random.default_rng(seed + 1)
    vel0 = 0.05 * v_term * rng.standard_normal(pos0.shape)
    # Capacities for the final dense packing (the lattice start is looser), so no reallocation is needed.
    scene = particle_scene(
        n, box, faces, radius, pos0, substeps=substeps, contact_substeps=contact_substeps,
        max_contacts=max(16, 4 * n), max_neighbours=20, cell_capacity=8,
    )  # fmt: skip
    params = ParticleParams(radius, density, restitution, friction, 0.33, gravity=(0.0, 0.0, -gravity))
    check_params(params)
    state = init_state(scene, pos0, vel0, dtype=dtype)

    def make_chunk(scene):
        advance = make_advance(scene)

        def damped(st, params):
            m = params.masses(n, dtype)
            inertia = params.inertia(n, dtype)
            f = -(m / tau)[:, None] * st.vel
            t = -(inertia / tau)[:, None] * st.omega
            return advance(st, params, f, t, dt)

        roll = final(damped, chunk)
        return jax.jit(lambda st: roll(st, params))

    run = make_chunk(scene)
    steps = 0
    reallocations = []
    while True:
        new = run(state)
        if did_overflow(new):
            reallocations.append(overflow_reasons(new))
            scene, state = reallocate(scene, state, new)
            run = make_chunk(scene)
            continue
        state = new
        steps += chunk
        speed = float(jnp.max(jnp.sqrt(jnp.sum(state.vel**2, axis=1))))
        if speed < rest:
            break
        if steps * dt > max_time:
            raise RuntimeError(f"settle_packing: not at rest after {steps * dt:.3g} s (max speed {speed:.3g} m/s)")
    pos = np.asarray(state.pos)
    info = {"steps": steps, "time": steps * dt, "dt": dt, "reallocations": reallocations}
    if return_state:
        return pos, state, scene, params, info
        return pos, state, scene, params
    return pos
