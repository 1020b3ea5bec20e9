"""Soft-approximated hard-sphere resolver: binary and wall collisions against the three-parameter
hard-sphere model, momentum, energy, gradients, overlap, escape flags and granular settling.

Tolerances follow from the method (fluidbed_jax/particles/contact.py): the normal restitution is exact
for the discrete map, the tangential impulse is exactly |c| J_n, and the only approximation is that the
impact normal is taken at the first in-contact substep, up to one substep h after the true impact; it
is misaligned by at most |v_t| h / (R_a + R_b). Sphere–sphere errors are therefore bounded by
(1 + e) |v| h / (R_a + R_b) of the impact speed (2e-3 at the defaults), walls (a fixed normal) are exact
to round-off.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.cases.collision import collision
from fluidbed_jax.particles import (
    ParticleParams,
    did_escape,
    did_overflow,
    hard_sphere_collision,
    hard_sphere_wall_collision,
    init_state,
    jitted_advance,
    kinetic_energy,
    make_advance,
    particle_scene,
    settle_packing,
)
from fluidbed_jax.particles.packing import packing_fraction

R = 5e-4  # m (d = 1 mm)
RHO = 1000.0  # kg/m^3
DT = 1e-5  # s
# The resolver's defaults: 10 substeps per fluid step, contact duration 10 substeps, so every contact
# spans two outer steps (its history crosses a step boundary). The same scenes as the validation case.
SUB, NC = 10, 10
H = DT / SUB
BOX = (40 * R, 40 * R, 40 * R)
PAIR_SCENE = particle_scene(2, BOX, (("open", "open"),) * 3, R, search="all")
WALL_FACES = (("open", "open"), ("open", "open"), ("wall", "open"))
WALL_SCENE = particle_scene(1, BOX, WALL_FACES, R, search="none")
assert (PAIR_SCENE.substeps, PAIR_SCENE.contact_substeps) == (SUB, NC)


def _mass(r, rho):
    return rho * 4.0 / 3.0 * math.pi * r**3


def _run(scene, pos, vel, omega, params, steps):
    st = init_state(scene, pos, vel, omega)
    adv = jitted_advance(scene)
    z = jnp.zeros((scene.n, 3))
    for _ in range(steps):
        st = adv(st, params, z, z, DT)
    assert not did_overflow(st)
    return st


def collide_pair(va, vb, wa, wb, n, *, ra=R, rb=R, rho_a=RHO, rho_b=RHO, e=0.97, mu=0.1, beta0=0.33, lead=3.37):
    """Spheres a and b touch after ``lead`` substeps of free flight, with unit normal ``n`` (b to a)."""
    va, vb, wa, wb, n = (np.asarray(x, np.float64) for x in (va, vb, wa, wb, n))
    xb = np.array([20 * R, 20 * R, 20 * R])
    xa = xb + (ra + rb) * n
    t = lead * H
    pos = np.stack([xa - va * t, xb - vb * t])
    params = ParticleParams(jnp.asarray([ra, rb]), jnp.asarray([rho_a, rho_b]), e, mu, beta0, gravity=(0.0, 0.0, 0.0))
    st = _run(PAIR_SCENE, pos, np.stack([va, vb]), np.stack([wa, wb]), params, steps=2)
    assert not np.any(np.asarray(st.pair_history.age)), "contact still open"
    ref = hard_sphere_collision(
        *(jnp.asarray(x) for x in (va, vb, wa, wb, n)),
        mass_a=_mass(ra, rho_a), mass_b=_mass(rb, rho_b), radius_a=ra, radius_b=rb, e=e, mu=mu, beta0=beta0,
    )  # fmt: skip
    return st, params, ref


def _pair(angle, speed=1.0):
    th = math.radians(angle)
    return speed * np.array([math.cos(th), math.sin(th), 0.0]), np.zeros(3), np.array([-1.0, 0.0, 0.0])


# name, (va, vb, wa, wb, n), keyword args, expected regime (True = sticking)
_v, _z, _n = _pair(0.0)
PAIR_CASES = [
    ("head-on", (*_pair(0.0)[:2], _z, _z, _n), {}, True),
    ("sticking-10", (*_pair(10.0)[:2], _z, _z, _n), {}, True),
    ("sticking-25", (*_pair(25.0)[:2], _z, _z, _n), {}, True),
    ("sliding-45", (*_pair(45.0)[:2], _z, _z, _n), {}, False),
    ("sliding-80", (*_pair(80.0)[:2], _z, _z, _n), {}, False),
    ("sliding-2m/s", (*_pair(60.0, 2.0)[:2], _z, _z, _n), {}, False),
    (
        "spinning",
        (np.array([0.8, 0.1, -0.2]), np.array([-0.1, 0.0, 0.05]), np.array([0.0, 0.0, 300.0]), np.array([100.0, -200.0, 50.0]),
         np.array([-0.8, 0.0, 0.6])),
        {},
        None,
    ),
    (
        "unequal",
        (*_pair(30.0)[:2], np.array([0.0, 50.0, 0.0]), _z, _n),
        dict(rb=0.6 * R, rho_b=2500.0, e=0.8, mu=0.3, beta0=0.1),
        None,
    ),
    ("late-impact", (*_pair(40.0)[:2], _z, _z, _n), dict(lead=3.98), None),
]  # fmt: skip


@pytest.mark.parametrize("name,vel,kw,stick", PAIR_CASES, ids=[c[0] for c in PAIR_CASES])
def test_pair_matches_hard_sphere(name, vel, kw, stick):
    va, vb, wa, wb, n = vel
    st, params, ref = collide_pair(va, vb, wa, wb, n, **kw)
    if stick is not None:
        assert bool(ref[4]) == stick
    ra, rb = kw.get("ra", R), kw.get("rb", R)
    e = kw.get("e", 0.97)
    v_ab = va - vb - np.cross(ra * wa + rb * wb, n)
    scale = np.linalg.norm(v_ab)
    v_t = np.linalg.norm(np.cross(va - vb, n))
    tol = (1.0 + e) * v_t * H / (ra + rb) + 1e-11  # impact normal lag, see the module docstring
    got = (st.vel[0], st.vel[1], ra * st.omega[0], rb * st.omega[1])
    want = (ref[0], ref[1], ra * ref[2], rb * ref[3])
    errs = [float(jnp.linalg.norm(g - w)) / scale for g, w in zip(got, want)]
    assert max(errs) < tol, (name, errs, tol)
    assert max(errs) < 0.01  # 1 % of the speed
    # independent of the reference model: the normal relative velocity is reversed times e (to the
    # same impact-normal lag)
    vn0 = float((va - vb) @ n)
    vn1 = float((np.asarray(st.vel[0]) - np.asarray(st.vel[1])) @ n)
    assert abs(vn1 + e * vn0) / scale < tol, (name, vn1, -e * vn0, tol)
    # Momentum to round-off; energy never increases.
    ma, mb = _mass(ra, kw.get("rho_a", RHO)), _mass(rb, kw.get("rho_b", RHO))
    p0 = ma * va + mb * vb
    p1 = ma * np.asarray(st.vel[0]) + mb * np.asarray(st.vel[1])
    assert np.linalg.norm(p1 - p0) <= 1e-14 * (ma + mb) * scale, np.linalg.norm(p1 - p0) / ((ma + mb) * scale)
    st0 = init_state(PAIR_SCENE, np.zeros((2, 3)), np.stack([va, vb]), np.stack([wa, wb]))
    assert float(kinetic_energy(st, params)) <= float(kinetic_energy(st0, params)) * (1 + 1e-13)


def test_elastic_smooth_collision_conserves_energy():
    """e = 1, beta0 = -1 (no tangential impulse): kinetic energy is conserved to round-off."""
    va, vb, _ = _pair(35.0)
    wa = np.array([0.0, 0.0, 200.0])
    st, params, ref = collide_pair(va, vb, wa, np.zeros(3), np.array([-1.0, 0.0, 0.0]), e=1.0, beta0=-1.0)
    st0 = init_state(PAIR_SCENE, np.zeros((2, 3)), np.stack([va, vb]), np.stack([wa, np.zeros(3)]))
    k0, k1 = float(kinetic_energy(st0, params)), float(kinetic_energy(st, params))
    assert abs(k1 / k0 - 1.0) < 1e-12
    np.testing.assert_allclose(np.asarray(st.omega[0]), wa, rtol=1e-12)  # spin untouched without friction


WALL_CASES = [
    ("head-on", 0.0, np.zeros(3), True),
    ("sticking-10", 10.0, np.zeros(3), True),
    ("sticking-20", 20.0, np.zeros(3), True),
    ("sliding-60", 60.0, np.zeros(3), False),
    ("backspin-30", 30.0, np.array([0.0, -2000.0, 0.0]), None),
]


@pytest.mark.parametrize("name,angle,w0,stick", WALL_CASES, ids=[c[0] for c in WALL_CASES])
def test_wall_matches_hard_sphere(name, angle, w0, stick):
    """The wall normal does not turn: the outcome is exact to round-off."""
    th = math.radians(angle)
    v0 = np.array([math.sin(th), 0.0, -math.cos(th)])
    pos = (np.array([20 * R, 20 * R, R]) - v0 * 3.37 * H)[None, :]
    params = ParticleParams(R, RHO, 0.97, 0.1, 0.33, gravity=(0.0, 0.0, 0.0))
    st = _run(WALL_SCENE, pos, v0[None, :], w0[None, :], params, steps=2)
    assert not np.any(np.asarray(st.wall_history.age))
    rv, rw, st_ref = hard_sphere_wall_collision(
        jnp.asarray(v0), jnp.asarray(w0), jnp.array([0.0, 0.0, 1.0]), mass=_mass(R, RHO), radius=R, e=0.97, mu=0.1, beta0=0.33
    )
    if stick is not None:
        assert bool(st_ref) == stick
    scale = float(np.linalg.norm(v0 - np.cross(R * w0, [0.0, 0.0, 1.0])))
    assert float(jnp.linalg.norm(st.vel[0] - rv)) / scale < 1e-10
    assert R * float(jnp.linalg.norm(st.omega[0] - rw)) / scale < 1e-10
    st0 = init_state(WALL_SCENE, pos, v0[None, :], w0[None, :])
    assert float(kinetic_energy(st, params)) <= float(kinetic_energy(st0, params))
    # the three-parameter model's own statements, independent of hard_sphere_wall_collision:
    # contact-point velocity c = v - R w x n; normal part reversed times e; a solid sphere on a wall
    # has B2 = 1/m + R^2/I = 7/(2m), so it sticks iff (2/7)(1 + beta0)|c_t| <= mu (1 + e)|c_n|, and
    # then c_t' = -beta0 c_t; otherwise it slides with |J_t| = mu |J_n| against c_t.
    e, mu, beta0 = 0.97, 0.1, 0.33
    nrm = np.array([0.0, 0.0, 1.0])
    v1, w1 = np.asarray(st.vel[0]), np.asarray(st.omega[0])
    c0, c1 = v0 - R * np.cross(w0, nrm), v1 - R * np.cross(w1, nrm)
    ct0, ct1 = c0 - (c0 @ nrm) * nrm, c1 - (c1 @ nrm) * nrm
    np.testing.assert_allclose(v1 @ nrm, -e * (v0 @ nrm), rtol=1e-10)
    sticks = (2 / 7) * (1 + beta0) * np.linalg.norm(ct0) <= mu * (1 + e) * abs(c0 @ nrm)
    assert bool(st_ref) == sticks
    if sticks:
        np.testing.assert_allclose(ct1, -beta0 * ct0, atol=1e-10 * scale)
    else:
        dvt = (v1 - v0) - ((v1 - v0) @ nrm) * nrm  # J_t / m
        np.testing.assert_allclose(dvt, -mu * (1 + e) * abs(v0 @ nrm) * ct0 / np.linalg.norm(ct0), atol=1e-10 * scale)


def test_gradients_through_a_collision():
    """jax.grad (reverse mode) through the resolver: finite, and equal to the hard-sphere model's
    derivatives within the method's O(h) error (exactly, head-on: v1' = V (1 - e) / 2 for every e)."""
    adv = make_advance(PAIR_SCENE)
    z = jnp.zeros((2, 3))
    n = jnp.array([-1.0, 0.0, 0.0])
    m = _mass(R, RHO)

    def velocities(speed, angle):
        th = jnp.deg2rad(angle)
        return speed * jnp.stack([jnp.cos(th), jnp.sin(th), 0.0])

    def soft(e, mu, beta0, speed, angle, weights):
        va = velocities(speed, angle)
        xb = jnp.full((3,), 20 * R)
        st = init_state(PAIR_SCENE, np.zeros((2, 3)))
        st = st.with_kinematics(pos=jnp.stack([xb + 2 * R * n - va * 3.37 * H, xb]), vel=jnp.stack([va, jnp.zeros(3)]))
        params = ParticleParams(R, RHO, e, mu, beta0, gravity=(0.0, 0.0, 0.0))
        st = jax.lax.scan(lambda s, _: (adv(s, params, z, z, DT), None), st, None, length=2)[0]
        return weights @ jnp.stack([st.vel[0, 0], st.vel[0, 1], R * st.omega[0, 2]])

    def hard(e, mu, beta0, speed, angle, weights):
        out = hard_sphere_collision(velocities(speed, angle), jnp.zeros(3), jnp.zeros(3), jnp.zeros(3), n,
                                    mass_a=m, mass_b=m, radius_a=R, radius_b=R, e=e, mu=mu, beta0=beta0)  # fmt: skip
        return weights @ jnp.stack([out[0][0], out[0][1], R * out[2][2]])

    g_soft = jax.jit(jax.grad(soft, argnums=(0, 1, 2, 3)))
    g_hard = jax.jit(jax.grad(hard, argnums=(0, 1, 2, 3)))
    for angle in (0.0, 15.0, 50.0):  # head-on (zero tangential velocity), sticking, sliding
        for w in (jnp.array([1.0, 0.0, 0.0]), jnp.array([0.0, 1.0, 0.0]), jnp.array([0.0, 0.0, 1.0])):
            args = (0.97, 0.1, 0.33, 1.0, angle, w)
            got, want = np.asarray(g_soft(*args)), np.asarray(g_hard(*args))
            assert np.all(np.isfinite(got))
            # d/d(e, mu, beta0) in m/s, d/d(speed) dimensionless, all O(1). The outcome's error is below
            # (1 + e) |v| h / d = 2e-3 (module docstring) and linear in those parameters: twice that.
            np.testing.assert_allclose(got, want, atol=2 * (1 + 0.97) * H / (2 * R), rtol=0, err_msg=f"angle {angle}, weights {w}")
    g = g_soft(0.9, 0.1, 0.33, 1.0, 0.0, jnp.array([1.0, 0.0, 0.0]))
    assert abs(float(g[0]) + 0.5) < 1e-9  # d v1'/d e head-on = -V / 2


def test_max_overlap_at_paper_speeds():
    """Head-on at 2 m/s relative speed (two spheres at 1 m/s): the largest overlap is below v t_c / pi
    (the undamped oscillator's amplitude: 0.64 % of d at the default t_c = dt = 1e-5 s; 0.32 % at 1 m/s
    relative) and below the 1 % target. One substep per outer step to see it."""
    scene = particle_scene(2, BOX, (("open", "open"),) * 3, R, search="all", substeps=1, contact_substeps=NC)
    v = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    pos = np.array([[19 * R - 1.37 * H, 20 * R, 20 * R], [21 * R + 1.37 * H, 20 * R, 20 * R]])
    params = ParticleParams(R, RHO, gravity=(0.0, 0.0, 0.0))
    st = init_state(scene, pos, v)
    adv = jitted_advance(scene)
    z = jnp.zeros((2, 3))
    worst = 0.0
    for _ in range(NC + 6):
        st = adv(st, params, z, z, H)
        worst = max(worst, 2 * R - float(jnp.linalg.norm(st.pos[0] - st.pos[1])))
    t_c = NC * H
    assert 0.9 * 2.0 * t_c / math.pi < worst <= 2.0 * t_c / math.pi
    assert worst < 0.01 * 2 * R


def test_open_face_escape_is_flagged():
    params = ParticleParams(R, RHO, gravity=(0.0, 0.0, 0.0))
    st = init_state(WALL_SCENE, np.array([[40 * R - 0.5 * R, 20 * R, 20 * R]]), np.array([[1.0, 0.0, 0.0]]))
    adv = jitted_advance(WALL_SCENE)
    z = jnp.zeros((1, 3))
    st = adv(st, params, z, z, DT)
    assert not did_escape(st)
    for _ in range(40):
        st = adv(st, params, z, z, DT)
    assert did_escape(st) and bool(st.escaped[0])
    assert float(st.pos[0, 0]) > 40 * R  # not wrapped, not dropped: still moving, flagged


def test_collision_case_and_options():
    """The validation case at the resolver's defaults (10 substeps per fluid step, t_c = 1e-5 s)."""
    for angle, regime in ((0.0, "head-on"), (20.0, "sticking"), (45.0, "sliding"), (85.0, "sliding")):
        out = collision(angle=angle)
        assert out["reference"]["regime"] == regime
        h = out["params"]["dt"] / out["params"]["substeps"]
        tol = (1 + 0.97) * math.sin(math.radians(angle)) * h / 1e-3 + 1e-11  # speed 1 m/s, d = 1 mm
        assert max(out["error"][k] for k in ("v1", "v2", "omega1", "omega2")) < tol, (angle, out["error"], tol)
    out = collision(angle=60.0, wall=1)
    assert out["reference"]["regime"] == "sliding"
    assert max(out["error"][k] for k in ("v1", "omega1")) < 1e-10
    for bad in (dict(en=0.0), dict(en=1.2), dict(mu=-0.1), dict(beta0=1.5), dict(angle=90.0), dict(speed=0.0), dict(wall=2)):
        with pytest.raises(ValueError):
            collision(**bad)


@pytest.mark.slow
def test_granular_gas_conserves_momentum_and_loses_energy():
    """64 spheres at ~1 m/s in a periodic box (no gravity): many collisions, momentum to round-off,
    kinetic energy never above its start and decaying."""
    rng = np.random.default_rng(3)
    L = 6e-3
    g = (np.arange(4) + 0.5) * (L / 4)
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + rng.uniform(-2e-4, 2e-4, (64, 3))
    vel = rng.standard_normal((64, 3))
    vel -= vel.mean(axis=0)
    omega = 500.0 * rng.standard_normal((64, 3))
    scene = particle_scene(64, (L, L, L), (("periodic", "periodic"),) * 3, R, pos, skin=R, max_neighbours=24, cell_capacity=8)
    params = ParticleParams(R, RHO, gravity=(0.0, 0.0, 0.0))
    st = init_state(scene, pos, vel, omega)
    adv = jitted_advance(scene)  # the same compiled step as tests/test_neighbours.py uses
    z = jnp.zeros((64, 3))
    k0 = float(kinetic_energy(st, params))
    m = _mass(R, RHO)
    ks, contacts = [], 0
    for _ in range(100):
        st = adv(st, params, z, z, DT)
        assert not did_overflow(st)
        ks.append(float(kinetic_energy(st, params)))
        contacts += int(np.sum(np.asarray(st.pair_history.age) > 0))
    assert contacts > 10  # contacts open at step ends
    assert np.abs(m * np.asarray(st.vel).sum(axis=0)).max() < 1e-14 * m * 64
    assert max(ks) <= k0 * (1 + 1e-12)
    assert ks[-1] < 0.995 * k0


@pytest.mark.slow
def test_settled_packing_is_dense_at_rest_and_inside():
    n, d = 128, 2 * R
    box = (4 * d, 4 * d, 19 * d)
    pos, st, scene, params, info = settle_packing(n, R, box, overlap=0.005, return_state=True)
    assert not did_overflow(st) and not did_escape(st)
    assert float(jnp.max(jnp.linalg.norm(st.vel, axis=1))) < 1e-3 * math.sqrt(9.81 * d)
    # Inside the box (x, y periodic: wrapped into [0, L)); no sphere through the bottom wall or the lid.
    assert np.all(pos[:, :2] >= 0) and np.all(pos[:, :2] < np.asarray(box[:2]))
    assert np.all(pos[:, 2] > 0) and np.all(pos[:, 2] < box[2])
    # Overlaps (minimum image laterally) below 1 % of d, walls included.
    dd = pos[:, None, :] - pos[None, :, :]
    Lxy = np.array([box[0], box[1], np.inf])
    dd[..., :2] -= Lxy[:2] * np.round(dd[..., :2] / Lxy[:2])
    r = np.sqrt(np.sum(dd**2, axis=-1)) + np.eye(n) * 10 * d
    assert (d - r).max() < 0.01 * d
    assert (R - pos[:, 2]).max() < 0.01 * d
    top = pos[:, 2].max() + R
    phi = packing_fraction(pos, R, box[0] * box[1], d, top - 2 * d)
    assert 0.55 < phi < 0.66, phi  # random loose to random close packing


@pytest.mark.slow
def test_settled_packing_in_a_walled_box_slow():
    """1000 spheres between four side walls (the bed's geometry, 8 d x 8 d): denser near nothing, looser
    at the walls; at rest, inside, overlaps below 1 % of d. About 1-2 minutes on 2 cores."""
    n, d = 1000, 2 * R
    box = (8 * d, 8 * d, 40 * d)
    walls = (("wall", "wall"), ("wall", "wall"), ("wall", "wall"))
    pos, st, scene, params, info = settle_packing(n, R, box, faces=walls, overlap=0.005, return_state=True)
    assert not did_overflow(st) and not did_escape(st)
    assert np.all(pos - R > -0.01 * d) and np.all(pos + R < np.asarray(box) + 0.01 * d)
    dd = pos[:, None, :] - pos[None, :, :]
    r = np.sqrt(np.sum(dd**2, axis=-1)) + np.eye(n) * 10 * d
    assert (d - r).max() < 0.01 * d
    top = pos[:, 2].max() + R
    phi = packing_fraction(pos, R, box[0] * box[1], 2 * d, top - 2 * d)
    assert 0.5 < phi < 0.66, phi  # side walls loosen the packing within ~1 d of them
