"""Newton–Euler for free spheres with the fixed-substep soft-approximated hard-sphere resolver.

``advance = make_advance(scene)`` returns the pure function

    advance(state, params, ext_force (N, 3), ext_torque (N, 3), dt) -> state

that moves the spheres over one outer (fluid) step ``dt`` in ``scene.substeps`` symplectic-Euler
substeps. ``ext_force``/``ext_torque`` (N, Nm: the IB force and torque plus buoyancy, from the fluid
code) are held constant over the step; gravity ``m g`` is added here; contact forces follow the law
in :mod:`fluidbed_jax.particles.contact`. Translation and rotation of solid spheres
(``I = 2 m R^2 / 5``); orientation is not tracked (a sphere does not need it).

Per outer step (all inside jit, shapes static):

1. Displacement bound ``s = 2 dt (max|v| + max|a_ext + g| dt)`` (the factor 2, ``margin_factor``,
   covers velocity changes by collisions within the step).
2. Cell list only: rebuild the neighbour list (``lax.cond``) if some sphere moved more than
   ``skin/2 - s`` since the last build; contact history is carried over by neighbour id.
3. Per-sphere bounds ``s_i`` (the same with the largest speed among i and its neighbours); compact
   the pairs ``j > i`` closer than ``R_i + R_j + s_i + s_j`` into ``max_contacts`` slots, and the
   sphere–wall pairs closer than ``R + s_i`` into ``max_wall_contacts`` slots; only these enter the
   substeps (the substep cost is O(contacts), not O(N K)).
4. ``substeps`` substeps (``lax.fori_loop``): contact forces per pair (vmapped kernel), scatter-added
   with equal and opposite signs (momentum conserved to round-off), then the symplectic-Euler update.
5. Checks, never silent: capacity bits, a sphere whose path in the step was longer than its ``s_i``
   (a contact left out in 3 might have been missed: ``missed_contact``), a sphere that moved more than skin/2 since the
   build (``stale_list``), centres
   that crossed an open face or went through a wall (``escaped``). Periodic coordinates are wrapped.

A step whose ``state.overflow`` is non-zero is invalid: rerun it from the previous state after
:func:`reallocate` (or use :func:`step_checked`), as in jax_md/partition.py.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._util import cross3, dot3, gathered_distance2, minimum_image, norm3, row, safe_divide, safe_norm
from .contact import contact_coefficients, contact_force
from .neighbours import all_pairs, cell_list, cell_list_jit, host_neighbour_stats, remap_history
from .state import OVERFLOW_BITS, Kinematics, NeighbourList, PairHistory, ParticleParams, ParticleScene, ParticleState, WallHistory

# Successive sizes of the substep loop's buckets shrink by this factor, so a step's loop runs over at
# most twice its contacts (ratio 4 left a fluidized bed with just over a quarter of its slots filled
# on the full list: docs/results/speed.md, "Bed-step speed").
BUCKET_RATIO = 2.0
# Buckets below this many slots (pairs and wall candidates together) are not compiled: there the loop's
# cost is its fixed per-substep work, and each bucket is one more compiled copy of the loop.
MIN_BUCKET_SLOTS = 256

# ---------------------------------------------------------------------------------------------
# The kernel for one contact, vmapped over the per-step contact list


class Body(NamedTuple):
    """One side of a contact: centre, velocity, spin (3 each) and radius (for a wall: a's foot point on
    the wall plane, at rest, radius 0)."""

    x: jnp.ndarray
    v: jnp.ndarray
    w: jnp.ndarray
    R: jnp.ndarray


class History(NamedTuple):
    """A contact's state carried between substeps and steps (:func:`contact.contact_force`): substeps
    since impact, the impact velocity, the tangential spring, the normal frozen at impact."""

    age: jnp.ndarray
    impact: jnp.ndarray
    spring: jnp.ndarray
    normal: jnp.ndarray


# One packed kernel output per contact, (19,): XLA's CPU fusion then computes the kernel once instead of
# once per output (measured 2-3x faster for 1 500-20 000 contacts). Rows: force on a, torque on a,
# torque on b, then the history (age, impact, spring, normal).
def _pack(F, Ta, Tb, age, impact, spring, n):
    """The outputs of one contact in one array; the normal ``n`` is kept while the contact is open."""
    return jnp.concatenate([F, Ta, Tb, age[None].astype(F.dtype), impact, spring, jnp.where(age > 0, n, 0.0)])


def _unpack(out):
    """``(F, Ta, Tb, History)`` of packed outputs (19, C)."""
    return out[0:3], out[3:6], out[6:9], History(out[9].astype(jnp.int32), out[10:13], out[13:16], out[16:19])


def _contact_kernel(a: Body, b: Body, valid, hist: History, coeffs, h, n_c, box, periodic):
    """Force and torques at one contact between body a and body b (a sphere, or a wall's foot point),
    packed with the contact's new history (:func:`_pack`)."""
    d = minimum_image(a.x - b.x, box, periodic)
    dist = norm3(d)
    # During the collision phase the contact plane is frozen at its orientation at impact (as in the
    # hard-sphere model): normal ``n0`` stored at onset, overlap measured along it. Otherwise the line of
    # centres turns by ~|v_t| t_c / (R_a + R_b) during the contact and the outcome errs by that order;
    # frozen, the error is that of the first in-contact substep, ~|v_t| h / (R_a + R_b) (n_c times less).
    frozen = (hist.age > 0) & (hist.age < n_c)
    n = jnp.where(frozen, hist.normal, safe_divide(d, dist))
    overlap = a.R + b.R - jnp.where(frozen, dot3(d, hist.normal), dist)
    v_ab = a.v - b.v - cross3(a.R * a.w + b.R * b.w, n)
    F, age, impact, spring = contact_force(n, overlap, v_ab, valid & (dist > 0), coeffs, h, n_c, hist.age, hist.impact,
                                           hist.spring)
    nF = cross3(n, F)
    return _pack(F, -a.R * nF, -b.R * nF, age, impact, spring, n)


def _wall_geometry(scene: ParticleScene):
    """Static unit normals (into the domain) and offsets so that gap = n . x + offset."""
    normals, offsets = [], []
    for a, s in scene.walls:
        nrm = [0.0, 0.0, 0.0]
        nrm[a] = 1.0 if s == 0 else -1.0
        normals.append(nrm)
        offsets.append(0.0 if s == 0 else scene.box[a])
    return np.asarray(normals, np.float64).reshape(-1, 3), np.asarray(offsets, np.float64)


def _bit(cond, name):
    return jnp.where(cond, OVERFLOW_BITS[name], 0).astype(jnp.int32)


# ---------------------------------------------------------------------------------------------
# One step in stages: bodies, bounds, neighbour list, contact lists, substeps, histories and flags


@dataclasses.dataclass(frozen=True)
class _Layout:
    """The static shape of a scene's step: counts, capacities, the walls, what is switched on."""

    scene: ParticleScene
    N: int
    K: int
    W: int
    P: int
    Q: int
    pairs_on: bool
    walls_on: bool
    normals: np.ndarray
    offsets: np.ndarray

    @classmethod
    def of(cls, scene: ParticleScene) -> "_Layout":
        pairs_on = scene.search != "none" and scene.max_neighbours > 0 and scene.max_contacts > 0
        walls_on = len(scene.walls) > 0 and scene.max_wall_contacts > 0
        normals, offsets = _wall_geometry(scene)
        return cls(scene, scene.n, scene.max_neighbours, len(scene.walls), scene.max_contacts if pairs_on else 0,
                   scene.max_wall_contacts if walls_on else 0, pairs_on, walls_on, normals, offsets)


class _Bodies(NamedTuple):
    """The spheres' constants and accelerations over one step; the ``_p`` arrays have one padding row
    (index N: zero inverse mass and inertia, the body b of a wall contact)."""

    p: ParticleParams
    dt: jnp.ndarray
    h: jnp.ndarray
    R: jnp.ndarray
    inv_m: jnp.ndarray
    inv_I: jnp.ndarray
    acc: jnp.ndarray
    alpha: jnp.ndarray
    R_p: jnp.ndarray
    im_p: jnp.ndarray
    iI_p: jnp.ndarray
    acc_T: jnp.ndarray = None  # (3, N): the substeps' layout
    alpha_T: jnp.ndarray = None


def _pad(x):
    return jnp.concatenate([x, jnp.zeros((1,) + x.shape[1:], x.dtype)], axis=0)


def _bodies(lay: _Layout, state: ParticleState, params: ParticleParams, ext_force, ext_torque, dt) -> _Bodies:
    dtype = state.pos.dtype
    p = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    dt = jnp.asarray(dt, dtype)
    h = dt / lay.scene.substeps
    R = p.radii(lay.N, dtype)
    m = p.masses(lay.N, dtype)
    inv_m = 1.0 / m
    inv_I = 1.0 / (0.4 * m * R * R)
    acc = jnp.asarray(ext_force, dtype) * inv_m[:, None] + p.gravity[None, :]
    alpha = jnp.asarray(ext_torque, dtype) * inv_I[:, None]
    return _Bodies(p, dt, h, R, inv_m, inv_I, acc, alpha, None, None, None)


class _Bounds(NamedTuple):
    """Displacement bounds of a step: the speed bound ``u`` per sphere, the global ``s``, the gaps of
    the listed pairs and to the walls at the step's start, the largest overlap so far, the flags."""

    u: jnp.ndarray
    s: jnp.ndarray
    amag: jnp.ndarray
    gap0: jnp.ndarray
    wgap0: jnp.ndarray
    max_overlap: jnp.ndarray
    bits: jnp.ndarray
    normals: jnp.ndarray  # (W, 3) the walls' unit normals into the box, and offsets: gap = n . x + offset
    offsets: jnp.ndarray


def _pair_gap(lay: _Layout, sp, b: _Bodies, nbr):
    sg = jax.lax.stop_gradient
    return jnp.sqrt(gathered_distance2(sp, nbr, lay.scene.box, lay.scene.periodic)) - sg(b.R[:, None] + b.R_p[nbr])


def _bounds(lay: _Layout, state: ParticleState, b: _Bodies, sp) -> _Bounds:
    """Bounds on each sphere's displacement during this step (they only select: no gradient):
    ``s_i = margin dt (u_i + |a_i| dt)``. ``u_i = |v_i| + (pi / t_c) delta_i`` bounds the speed i can
    reach from its own motion and the elastic energy of its open contacts (delta_i its largest
    overlap; pi / t_c >= the contact frequency), maximised over i and its listed neighbours
    (:func:`_local_bounds`: a sphere can be hit and move at a neighbour's speed); the margin factor
    (default 2) covers further speed-ups by collisions within the step. A sphere whose path is longer
    is caught after the step (missed_contact). The floor (1 % of the largest radius) keeps near-rest
    packings from tripping that check."""
    sg, scene, dt, dtype = jax.lax.stop_gradient, lay.scene, b.dt, sp.dtype
    speed = jnp.sqrt(jnp.sum(sg(state.vel) ** 2, axis=1))
    amag = jnp.sqrt(jnp.sum(sg(b.acc) ** 2, axis=1))
    overlap = jnp.zeros((lay.N,), dtype)
    gap0 = wgap0 = normals = offsets = None
    if lay.pairs_on:
        nbr = state.neighbours.idx
        gap0 = _pair_gap(lay, sp, b, nbr)  # the current list holds every open contact
        overlap = jnp.maximum(overlap, jnp.max(jnp.where(nbr < lay.N, -gap0, 0.0), axis=1))
    if lay.walls_on:
        normals = jnp.asarray(lay.normals, dtype)
        offsets = jnp.asarray(lay.offsets, dtype)
        wgap0 = sp @ normals.T + offsets[None, :] - sg(b.R)[:, None]  # (N, W)
        overlap = jnp.maximum(overlap, jnp.max(-wgap0, axis=1))
    u = speed + (math.pi * scene.substeps / (scene.contact_substeps * dt)) * overlap
    max_overlap = jnp.maximum(state.max_overlap, jnp.max(overlap / (2.0 * sg(b.R))))
    floor = 0.01 * scene.radius_max
    s = jnp.maximum(scene.margin_factor * dt * (jnp.max(u) + jnp.max(amag) * dt), floor)
    bits = state.overflow | _bit(jnp.max(sg(b.R)) > scene.radius_max * (1.0 + 1e-12), "radius")
    return _Bounds(u, s, amag, gap0, wgap0, max_overlap, bits, normals, offsets)


def _refresh_list(lay: _Layout, state: ParticleState, b: _Bodies, bd: _Bounds, sp, hist):
    """Cell list only: rebuild the neighbour list (``lax.cond``) if some sphere moved more than
    ``skin/2 - s`` since the last build, carrying the contact histories over by neighbour id.
    Returns ``(nbr, nbr_pos, hist, bits, gap0)``."""
    scene = lay.scene
    nbr, nbr_pos, bits, gap0 = state.neighbours.idx, state.neighbours.reference, bd.bits, bd.gap0
    if not (lay.pairs_on and scene.search == "cells"):
        return nbr, nbr_pos, hist, bits, gap0
    disp = jnp.max(safe_norm(minimum_image(sp - nbr_pos, scene.box, scene.periodic)))

    def rebuilt(nbr, hist, gap0):
        new, _, _, bits = cell_list(sp, scene)
        return new, sp, remap_history(nbr, new, lay.N, *hist), bits, _pair_gap(lay, sp, b, new)

    nbr, nbr_pos, hist, bn, gap0 = jax.lax.cond(
        disp + bd.s >= 0.5 * scene.skin,
        rebuilt,
        lambda nbr, hist, gap0: (nbr, nbr_pos, hist, jnp.zeros((), jnp.int32), gap0),
        nbr, hist, gap0,
    )  # fmt: skip
    return nbr, nbr_pos, hist, bits | bn, gap0


def _pair_list(lay: _Layout, b: _Bodies, nbr, gap0, s_i, hist, bits):
    """The pairs ``j > i`` closer than ``R_i + R_j + s_i + s_j``, compacted into the front of
    ``max_contacts`` slots: ``(part, slot, count, bits)``, ``bits`` with the capacity's overflow bit.
    A part's fields: ia, ib (body ids; N = the padding
    row), wall (bool), wn/woff (wall plane), e/mu/beta0, valid, hist."""
    N, K, P, dtype = lay.N, lay.K, lay.P, s_i.dtype
    ids = jnp.arange(N, dtype=jnp.int32)[:, None]
    upper = (nbr > ids) & (nbr < N)
    close = upper & (gap0 < s_i[:, None] + _pad(s_i)[nbr])
    n_close = jnp.sum(close, dtype=jnp.int32)
    bits = bits | _bit(n_close > P, "max_contacts")
    (slot,) = jnp.nonzero(close.reshape(-1), size=P, fill_value=N * K)
    valid = jnp.arange(P) < jnp.minimum(n_close, P)
    get = lambda x: x.reshape((N * K,) + x.shape[2:]).at[slot].get(mode="fill", fill_value=0)  # noqa: E731
    one = jnp.ones((P,), dtype)
    p = b.p
    part = dict(
        ia=jnp.where(valid, slot // K, N).astype(jnp.int32),
        ib=jnp.where(valid, nbr.reshape(-1).at[slot].get(mode="fill", fill_value=N), N).astype(jnp.int32),
        wall=jnp.zeros((P,), bool), wn=jnp.zeros((3, P), dtype), woff=jnp.zeros((P,), dtype),
        e=p.restitution * one, mu=p.friction * one, beta0=p.tangential_restitution * one, valid=valid,
        hist=History(get(hist[0]), *(get(x).T for x in hist[1:])),
    )  # fmt: skip
    return part, slot, n_close, bits


def _wall_list(lay: _Layout, state: ParticleState, b: _Bodies, bd: _Bounds, s_i, bits):
    """The sphere–wall pairs closer than ``R + s_i``, compacted into ``max_wall_contacts`` slots:
    ``(part, slot, count, bits)`` (as :func:`_pair_list`'s; ib = N, the wall's foot point)."""
    N, W, Q, dtype = lay.N, lay.W, lay.Q, s_i.dtype
    normals, offsets = bd.normals, bd.offsets
    wclose = bd.wgap0 < s_i[:, None]
    n_wclose = jnp.sum(wclose, dtype=jnp.int32)
    bits = bits | _bit(n_wclose > Q, "max_wall_contacts")
    (wslot,) = jnp.nonzero(wclose.reshape(-1), size=Q, fill_value=N * W)
    wvalid = jnp.arange(Q) < jnp.minimum(n_wclose, Q)
    wf = jnp.where(wvalid, wslot % W, 0).astype(jnp.int32)
    wn = normals[wf].T
    wget = lambda x: x.reshape((N * W,) + x.shape[2:]).at[wslot].get(mode="fill", fill_value=0)  # noqa: E731
    one, wh = jnp.ones((Q,), dtype), state.wall_history
    p = b.p
    part = dict(
        ia=jnp.where(wvalid, wslot // W, N).astype(jnp.int32), ib=jnp.full((Q,), N, jnp.int32),
        wall=jnp.ones((Q,), bool), wn=wn, woff=offsets[wf],
        e=p.wall_restitution * one, mu=p.wall_friction * one, beta0=p.wall_tangential_restitution * one,
        valid=wvalid, hist=History(wget(wh.age), wget(wh.impact).T, wget(wh.spring).T, wn),
    )  # fmt: skip
    return part, wslot, n_wclose, bits


def _substeps(lay: _Layout, kernel, b: _Bodies, state: ParticleState, parts, sizes):
    """The substep loop over the first ``sizes[k]`` slots of each part (the valid ones are in front), in
    structure-of-arrays layout ((3, N) state, (k, C) contact arrays): contact forces per pair,
    scatter-added with equal and opposite signs, then the symplectic-Euler update. Returns
    ``(x, v, w, histories per part (full length), path)``, ``path`` the distance each sphere went."""
    N, n_sub, n_c, dtype, sg = lay.N, lay.scene.substeps, lay.scene.contact_substeps, state.pos.dtype, jax.lax.stop_gradient
    acc_T, alpha_T = b.acc_T, b.alpha_T
    padT = lambda x: jnp.concatenate([x, jnp.zeros((3, 1), x.dtype)], axis=1)  # noqa: E731
    heads = [jax.tree.map(lambda a: a[..., :n], part) for part, n in zip(parts, sizes)]
    c = jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=-1), *heads)
    ia, ib, wall = c["ia"], c["ib"], c["wall"]
    Ra, Rb = b.R_p[ia], b.R_p[ib]
    # Per-contact constants, computed once per step (not per substep).
    inv_mass = jnp.where(c["valid"], b.im_p[ia] + b.im_p[ib], 1.0)
    coef = contact_coefficients(c["e"], c["mu"], c["beta0"], inv_mass, Ra * Ra * b.iI_p[ia] + Rb * Rb * b.iI_p[ib], b.h, n_c)

    def substep(_, carry):
        x, v, w, hc, path = carry  # (3, N) each
        # Index N (padding; the body b of a wall contact) reads a zero column, and its forces go to a
        # column that is dropped. (Measured: this (3, N) layout beats row-packed (N, 9) gathers/scatters
        # by ~20 % at 500-7 000 spheres.)
        xp, vp, wp = padT(x), padT(v), padT(w)
        xa = xp[:, ia]
        foot = xa - (dot3(c["wn"], xa) + c["woff"])[None, :] * c["wn"]  # a's foot point on its wall
        xb = jnp.where(wall[None, :], foot, xp[:, ib])
        va, vb, wa, wb = vp[:, ia], vp[:, ib], wp[:, ia], wp[:, ib]
        F, Ta, Tb, hc = _unpack(kernel(Body(xa, va, wa, Ra), Body(xb, vb, wb, Rb), c["valid"], hc, coef, b.h))
        f = jnp.zeros((3, N + 1), dtype).at[:, ia].add(F).at[:, ib].add(-F)
        tau = jnp.zeros((3, N + 1), dtype).at[:, ia].add(Ta).at[:, ib].add(Tb)
        v = v + b.h * (acc_T + f[:, :N] * b.inv_m[None, :])
        w = w + b.h * (alpha_T + tau[:, :N] * b.inv_I[None, :])
        x = x + b.h * v
        path = path + b.h * jnp.sqrt(sg(v[0] ** 2 + v[1] ** 2 + v[2] ** 2))  # bounds every displacement
        return x, v, w, hc, path

    init = (state.pos.T, state.vel.T, state.omega.T, c["hist"], jnp.zeros((N,), dtype))
    x, v, w, hc, path = jax.lax.fori_loop(0, n_sub, substep, init)
    out, start = [], 0
    for part, n in zip(parts, sizes):
        full = part["valid"].shape[0]
        out.append(History(*(
            jnp.concatenate([a[..., start : start + n], jnp.zeros(a.shape[:-1] + (full - n,), a.dtype)], axis=-1)
            for a in hc
        )))  # fmt: skip
        start += n
    return x, v, w, tuple(out), path


def _move(lay: _Layout, kernel, b: _Bodies, state: ParticleState, parts, counts):
    """The substeps of one step: in closed form where nothing can touch, else the loop over the
    smallest static bucket that holds this step's contacts. Static buckets: full, 1/2, 1/4, ... of the
    capacities, ``scene.loop_buckets`` of them, and none but the full one under MIN_BUCKET_SLOTS; each
    is one more compiled copy of the loop (~1-2 s of compile time on the 2-core CPU), and under vmap a
    batched switch runs every branch, so ensembles use one (fluidbed_jax.ensemble)."""
    if not parts:  # nothing can touch: the substeps' free flight in closed form
        dt, n_sub, acc_T = b.dt, lay.scene.substeps, b.acc_T
        x = state.pos.T + dt * state.vel.T + dt * dt * (1.0 + 1.0 / n_sub) / 2.0 * acc_T
        return x, state.vel.T + dt * acc_T, state.omega.T + dt * b.alpha_T, (), jnp.zeros((lay.N,), state.pos.dtype)
    caps = [part["valid"].shape[0] for part in parts]
    sizes = [tuple(math.ceil(cap * BUCKET_RATIO**-k) for cap in caps) for k in range(lay.scene.loop_buckets)]
    buckets = sorted({sz for k, sz in enumerate(sizes) if k == 0 or sum(sz) >= MIN_BUCKET_SLOTS}, reverse=True)
    if len(buckets) == 1:
        return _substeps(lay, kernel, b, state, parts, buckets[0])
    fits = [functools.reduce(jnp.logical_and, [cnt <= n for cnt, n in zip(counts, sz)]) for sz in buckets[1:]]
    index = sum(f.astype(jnp.int32) for f in fits)
    return jax.lax.switch(index, [functools.partial(_substeps, lay, kernel, b, state, parts, sz) for sz in buckets])


def _store(like, slot, x):
    """Contact histories back into their (N, K, ...) or (N, W, ...) arrays, in place. A slot outside
    this step's list had no contact at its start (an open contact is always close), so its history is
    already zero; rewriting whole arrays every step would cost ~3 ms at 20 000 spheres."""
    return like.reshape((like.shape[0] * like.shape[1],) + like.shape[2:]).at[slot].set(x, mode="drop").reshape(like.shape)


def make_advance(scene: ParticleScene):
    """Build ``advance(state, params, ext_force, ext_torque, dt) -> state`` for a static scene.

    Args of ``advance``:
        state: :class:`ParticleState`. params: :class:`ParticleParams`.
        ext_force: (N, 3) N, held constant over the step (IB force + buoyancy; gravity is added here).
        ext_torque: (N, 3) N m. dt: outer step (s), array or float (traced: no recompilation).
    """
    lay = _Layout.of(scene)
    box, periodic = scene.box, scene.periodic
    per = np.asarray(periodic)
    sg = jax.lax.stop_gradient
    # The one-contact kernel lifted over the last axis of (3, C) arrays (structure of arrays).
    kernel = jax.vmap(
        functools.partial(_contact_kernel, n_c=scene.contact_substeps, box=box, periodic=periodic),
        in_axes=(Body(1, 1, 1, 0), Body(1, 1, 1, 0), 0, History(0, 1, 1, 1), 0, None),
        out_axes=1,
    )

    def advance(state: ParticleState, params: ParticleParams, ext_force, ext_torque, dt) -> ParticleState:
        b = _bodies(lay, state, params, ext_force, ext_torque, dt)
        sp = sg(state.pos)
        b = b._replace(R_p=_pad(b.R), im_p=_pad(b.inv_m), iI_p=_pad(b.inv_I))
        bd = _bounds(lay, state, b, sp)
        ph = state.pair_history
        hist = (ph.age, ph.impact, ph.spring, ph.normal)
        nbr, nbr_pos, hist, bits, gap0 = _refresh_list(lay, state, b, bd, sp, hist)
        local = jnp.maximum(bd.u, jnp.max(_pad(bd.u)[nbr], axis=1)) if lay.pairs_on else bd.u
        s_i = jnp.maximum(scene.margin_factor * b.dt * (local + bd.amag * b.dt), 0.01 * scene.radius_max)  # (N,)
        n_close = n_wclose = jnp.zeros((), jnp.int32)
        parts, counts = [], []
        if lay.pairs_on:
            part, slot, n_close, bits = _pair_list(lay, b, nbr, gap0, s_i, hist, bits)
            parts.append(part), counts.append(n_close)
        if lay.walls_on:
            part, wslot, n_wclose, bits = _wall_list(lay, state, b, bd, s_i, bits)
            parts.append(part), counts.append(n_wclose)
        b = b._replace(acc_T=b.acc.T, alpha_T=b.alpha.T)
        x, v, w, hists, path = _move(lay, kernel, b, state, parts, counts)
        pos1, vel, omega = x.T, v.T, w.T
        # No contact can have been missed if no sphere's path in this step was longer than its s_i.
        bits = bits | _bit(jnp.any(path > s_i), "missed_contact")
        hists = list(hists)
        if lay.pairs_on:
            ph = hists.pop(0)
            hist = (_store(hist[0], slot, ph[0]),) + tuple(_store(like, slot, x.T) for x, like in zip(ph[1:], hist[1:]))
            if scene.search == "cells":
                disp = jnp.max(safe_norm(minimum_image(sg(pos1) - nbr_pos, box, periodic)))
                bits = bits | _bit(disp >= 0.5 * scene.skin, "stale_list")
        wh = state.wall_history
        if lay.walls_on:
            h = hists.pop(0)
            wh = WallHistory(_store(wh.age, wslot, h[0]), _store(wh.impact, wslot, h[1].T), _store(wh.spring, wslot, h[2].T))
        L = row(jnp.asarray(box, pos1.dtype), 2)
        outside = jnp.any(row(~per, 2) & ((pos1 < 0) | (pos1 > L)), axis=1)
        pos = jnp.where(row(per, 2), jnp.mod(pos1, L), pos1) if any(periodic) else pos1
        return ParticleState(
            kinematics=Kinematics(pos, vel, omega), neighbours=NeighbourList(nbr, nbr_pos), pair_history=PairHistory(*hist),
            wall_history=wh, escaped=state.escaped | outside, overflow=bits, contacts=jnp.stack([n_close, n_wclose]),
            max_overlap=bd.max_overlap,
        )  # fmt: skip

    return advance


@functools.lru_cache(maxsize=32)
def jitted_advance(scene: ParticleScene):
    """``jax.jit(make_advance(scene))``, cached per (hashable) scene."""
    return jax.jit(make_advance(scene))


# ---------------------------------------------------------------------------------------------
# Host side: sizing, initial state, overflow handling


def _dense_bounds(scene: ParticleScene):
    """Cell and neighbour capacities that hold for any packing of equal spheres (phi <= 0.7405)."""
    R = scene.radius_max
    v = 4.0 / 3.0 * math.pi * R**3
    side = max(L / n for L, n in zip(scene.box, scene.cells))  # centres in a cell lie in (side + 2R)^3
    cell_cap = int(math.ceil(0.7405 * (side + 2 * R) ** 3 / v)) + 1
    nbr_cap = int(math.ceil(0.7405 * (4.0 / 3.0 * math.pi * (scene.cutoff + R) ** 3) / v))
    return cell_cap, nbr_cap


def particle_scene(
    n: int,
    box,
    faces,
    radius_max: float,
    positions=None,
    *,
    substeps: int = 10,
    contact_substeps: int = 10,
    skin: float | None = None,
    search: str = "auto",
    capacity_factor: float = 1.5,
    max_contacts: int | None = None,
    max_wall_contacts: int | None = None,
    max_neighbours: int | None = None,
    cell_capacity: int | None = None,
    loop_buckets: int = 3,
) -> ParticleScene:
    """Build a :class:`ParticleScene`, sizing the static capacities (host side).

    Args:
        n: number of spheres. box: (3,) lengths, m. faces: per axis (lo, hi) kinds ("wall", "periodic",
            "open"); see :func:`fluidbed_jax.particles.faces_from_bc` for the fluid grid's kinds.
        radius_max: largest radius, m.
        positions: (n, 3) initial centres; capacities are measured on them times ``capacity_factor``.
            Without positions the capacities are the bounds for the densest packing.
        substeps, contact_substeps: collision substeps per outer step, and the contact duration in
            substeps (``t_c = contact_substeps dt / substeps``; max overlap ~ v_n t_c / pi).
        skin: neighbour-list skin (m), default 0.2 of the largest diameter.
        search: "auto" (none for one sphere, "all" up to 16 spheres, else "cells"), "cells", "all", "none".
        max_contacts, max_wall_contacts: override the sizes of the per-step contact lists.
        max_neighbours, cell_capacity: lower bounds for the measured neighbour-list capacities (for a
            configuration that will densify, e.g. settling).
        loop_buckets: compiled sizes of the substep loop (see :class:`ParticleScene`).
    """
    box = tuple(float(x) for x in box)
    faces = tuple(tuple(f) for f in faces)
    skin = 0.4 * radius_max if skin is None else float(skin)
    if search == "auto":
        search = "none" if n == 1 else ("all" if n <= 16 else "cells")
    if search not in ("cells", "all", "none"):
        raise ValueError(f"search {search!r}; allowed: auto, cells, all, none")
    base = ParticleScene(n, box, faces, float(radius_max), substeps, contact_substeps, skin, search, loop_buckets=loop_buckets)
    walls = base.walls
    pos = None if positions is None else np.asarray(positions, np.float64).reshape(n, 3)
    K = M = 0
    close = 0
    if search == "all":
        K = n - 1
        if pos is not None:
            d = pos[:, None, :] - pos[None, :, :]
            L = np.asarray(box)
            d = np.where(np.asarray(base.periodic), d - L * np.round(d / L), d)
            close = int(np.sum(np.triu(np.sum(d * d, axis=-1) < (2.05 * radius_max) ** 2, k=1)))
    elif search == "cells":
        if pos is None:
            M, K = _dense_bounds(base)
        else:
            occ, count, close = host_neighbour_stats(pos, base, 2.05 * radius_max)
            M = min(int(math.ceil(capacity_factor * occ)) + 1, n)
            K = min(int(math.ceil(capacity_factor * int(np.max(count)))) + 2, n - 1)
        M = min(max(M, cell_capacity or 0), n)
        K = min(max(K, max_neighbours or 0), n - 1)
    if max_contacts is None:
        if K == 0:
            max_contacts = 0
        else:
            # Pairs closer than 2.05 R_max now (contacts and near-contacts), times the factor, with a
            # floor of n/2 (a fluidized bed has ~0.5-1 close pair per sphere; a packing ~3).
            floor = n * K // 2 if search == "all" else max(16, n // 2)
            max_contacts = min(n * K // 2, max(floor, int(math.ceil(capacity_factor * close)) + 8))
    if max_wall_contacts is None:
        if not walls:
            max_wall_contacts = 0
        else:
            near = 0
            if pos is not None:
                for a, s_ in walls:
                    gap = pos[:, a] if s_ == 0 else box[a] - pos[:, a]
                    near += int(np.sum(gap < 1.05 * radius_max))
            max_wall_contacts = min(n * len(walls), max(8, n // 8, int(math.ceil(capacity_factor * near)) + 4))
    return dataclasses.replace(
        base, max_neighbours=K, cell_capacity=M, max_contacts=int(max_contacts), max_wall_contacts=int(max_wall_contacts)
    )


def init_state(scene: ParticleScene, pos, vel=None, omega=None, dtype=None) -> ParticleState:
    """Initial state: given centres (m), velocities (m/s, default 0), spins (rad/s, default 0); no contact
    history. The neighbour list is built here (check :func:`did_overflow` if capacities were guessed)."""
    N, K, W = scene.n, scene.max_neighbours, len(scene.walls)
    pos = jnp.asarray(pos) if dtype is None else jnp.asarray(pos, dtype)
    dtype = pos.dtype
    if pos.shape != (N, 3):
        raise ValueError(f"positions have shape {pos.shape}; the scene has {N} spheres, need ({N}, 3)")
    vel = jnp.zeros_like(pos) if vel is None else jnp.asarray(vel, dtype).reshape(N, 3)
    omega = jnp.zeros_like(pos) if omega is None else jnp.asarray(omega, dtype).reshape(N, 3)
    bits = jnp.zeros((), jnp.int32)
    if scene.search == "cells":
        nbr, _, _, bits = cell_list_jit(pos, scene)
    elif scene.search == "all":
        nbr = jnp.asarray(all_pairs(N))
    else:
        nbr = jnp.zeros((N, 0), jnp.int32)
    pos = jnp.where(row(scene.periodic, 2), jnp.mod(pos, row(jnp.asarray(scene.box, dtype), 2)), pos)
    return ParticleState(
        kinematics=Kinematics(pos, vel, omega), neighbours=NeighbourList(nbr, pos),
        pair_history=PairHistory(jnp.zeros((N, K), jnp.int32), jnp.zeros((N, K, 3), dtype), jnp.zeros((N, K, 3), dtype),
                                 jnp.zeros((N, K, 3), dtype)),
        wall_history=WallHistory(jnp.zeros((N, W), jnp.int32), jnp.zeros((N, W, 3), dtype), jnp.zeros((N, W, 3), dtype)),
        escaped=jnp.zeros((N,), bool), overflow=jnp.asarray(bits, jnp.int32), contacts=jnp.zeros((2,), jnp.int32),
        max_overlap=jnp.zeros((), dtype),
    )  # fmt: skip


def did_overflow(state: ParticleState) -> bool:
    """True if the step that produced ``state`` must be rerun after :func:`reallocate` (host)."""
    return bool(np.asarray(state.overflow) != 0)


def overflow_reasons(state: ParticleState) -> list:
    """Names of the overflow bits set in ``state`` (host)."""
    b = int(np.asarray(state.overflow))
    return [k for k, v in OVERFLOW_BITS.items() if b & v]


def did_escape(state: ParticleState) -> bool:
    """True if any centre crossed an open face or went through a wall (host)."""
    return bool(np.any(np.asarray(state.escaped)))


def reallocate(scene: ParticleScene, state: ParticleState, failed: ParticleState | None = None, factor: float = 1.5):
    """Grow the capacities that ``failed`` (the overflowed result of a step from ``state``; default
    ``state`` itself) ran out of, and rebuild the neighbour list of ``state``.

    Pass the state from BEFORE the failed step: its contact history is still valid and is carried
    over to the new neighbour slots by neighbour id. Cell and neighbour capacities are re-measured on
    ``state.pos`` (host, numpy); the per-step contact lists are sized from the failed step's counts;
    a stale list grows the skin and a sphere that outran the margin grows ``margin_factor``, by
    ``factor``. Returns ``(scene, state)``.
    """
    failed = state if failed is None else failed
    reasons = overflow_reasons(failed)
    if "radius" in reasons:
        raise ValueError("a radius exceeds scene.radius_max: rebuild the scene with a larger radius_max")
    n_close, n_wclose = (int(x) for x in np.asarray(failed.contacts))
    kw = {}
    if "stale_list" in reasons:
        kw["skin"] = scene.skin * factor
    if "missed_contact" in reasons:
        kw["margin_factor"] = scene.margin_factor * factor
    if "max_contacts" in reasons:
        kw["max_contacts"] = int(math.ceil(factor * max(n_close, scene.max_contacts + 1)))
    if "max_wall_contacts" in reasons:
        kw["max_wall_contacts"] = int(math.ceil(factor * max(n_wclose, scene.max_wall_contacts + 1)))
    if "device_spheres" in reasons:
        kw["device_spheres"] = min(scene.n, int(math.ceil(factor * scene.device_spheres)) + 1)
    new = dataclasses.replace(scene, **kw)
    bits = jnp.zeros((), jnp.int32)
    if scene.search == "cells":
        occ, count, _ = host_neighbour_stats(state.pos, new, 0.0)
        M = max(scene.cell_capacity, min(int(math.ceil(factor * occ)) + 1, scene.n))
        K = max(scene.max_neighbours, min(int(math.ceil(factor * int(np.max(count)))) + 2, scene.n - 1))
        # A capacity that overflowed grows by ``factor`` even where ``state`` (the start of the failed
        # steps) still fits it: over a chunk of many steps a bed densifies after its start, and a
        # capacity re-measured on the start alone would not change (the redo would fail again).
        if "cell_capacity" in reasons:
            M = max(M, min(int(math.ceil(factor * scene.cell_capacity)), scene.n))
        if "max_neighbours" in reasons:
            K = max(K, min(int(math.ceil(factor * scene.max_neighbours)), scene.n - 1))
        new = dataclasses.replace(new, cell_capacity=M, max_neighbours=K)
        nbr, _, _, bits = cell_list_jit(state.pos, new)
        ph = state.pair_history
        ph = PairHistory(*remap_history(state.neighbours.idx, nbr, scene.n, ph.age, ph.impact, ph.spring, ph.normal))
        state = dataclasses.replace(state, neighbours=NeighbourList(nbr, state.pos), pair_history=ph)
    return new, dataclasses.replace(state, overflow=jnp.asarray(bits, jnp.int32))


def step_checked(scene: ParticleScene, state: ParticleState, params, ext_force, ext_torque, dt, *, max_tries: int = 6):
    """Host driver for one step: run it; on overflow reallocate from ``state`` and rerun.

    Returns ``(scene, new_state)``; the scene changes (and recompiles) only after an overflow.
    """
    for _ in range(max_tries):
        new = jitted_advance(scene)(state, params, ext_force, ext_torque, dt)
        if not did_overflow(new):
            return scene, new
        scene, state = reallocate(scene, state, new)
    raise RuntimeError(f"particle step still overflows after {max_tries} reallocations: {overflow_reasons(new)}")


def kinetic_energy(state: ParticleState, params: ParticleParams):
    """Translational plus rotational kinetic energy (J)."""
    N, dtype = state.pos.shape[0], state.pos.dtype
    m = params.masses(N, dtype)
    I = params.inertia(N, dtype)
    return 0.5 * jnp.sum(m * jnp.sum(state.vel**2, axis=1)) + 0.5 * jnp.sum(I * jnp.sum(state.omega**2, axis=1))


def contact_duration(dt, scene: ParticleScene):
    """Binary contact duration ``t_c = contact_substeps dt / substeps`` (s)."""
    return dt * scene.contact_substeps / scene.substeps


__all__ = [
    "contact_duration",
    "did_escape",
    "did_overflow",
    "init_state",
    "jitted_advance",
    "kinetic_energy",
    "make_advance",
    "overflow_reasons",
    "particle_scene",
    "reallocate",
    "step_checked",
]
