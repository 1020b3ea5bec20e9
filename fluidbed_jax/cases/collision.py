"""Binary collision: two equal spheres (or a sphere and a wall) against the three-parameter hard-sphere
model (Hoomans et al. 1996; Deen et al. 2007).

Sphere 1 (d = 1 mm, rho_p = 1000 kg/m^3, the bed of Kriebitzsch et al. 2013) moves at ``speed`` toward
sphere 2 at rest (``wall=0``) or toward the bottom wall (``wall=1``); ``angle`` is the angle between the
relative velocity and the line of centres (the wall normal), 0 = head-on. No gravity and no fluid
("in vacuum"): gravity is a uniform acceleration that does not change the relative motion of two spheres.
The resolver runs with its defaults at the paper's fluid step dt = 1e-5 s.

``measured``: post-collision ``v1``, ``v2`` (m/s), ``omega1``, ``omega2`` (rad/s) and the effective normal
and tangential restitution ``en = -n.v_ab' / n.v_ab``, ``beta = -t.v_ab' / t.v_ab`` of the contact-point
velocity (``beta`` is None head-on). ``reference``: the same from the hard-sphere model. ``error``: vector
errors relative to the impact scale, ``|v - v_ref| / speed`` and ``R |omega - omega_ref| / speed``,
``|en / en_ref - 1|`` and ``|beta - beta_ref|``. The resolver's error is geometric (the line of centres
is fixed at the first in-contact substep h, up to h after the true impact: an error below
(1 + e) speed h / d, 0.06 % at grazing incidence with the defaults h = 1e-6 s, t_c = 1e-5 s; round-off
head-on and for walls. See fluidbed_jax/particles/contact.py.
"""

from __future__ import annotations

import math
import time

import jax.numpy as jnp
import numpy as np

from ..particles import (
    ParticleParams,
    check_params,
    did_overflow,
    hard_sphere_collision,
    hard_sphere_wall_collision,
    init_state,
    jitted_advance,
    particle_scene,
)
from ._common import require_precision, result

OPTIONS = [
    ("en", float, 0.97, "normal restitution e_n in (0, 1]"),
    ("mu", float, 0.1, "friction coefficient mu >= 0"),
    ("beta0", float, 0.33, "tangential restitution beta0 in [-1, 1]"),
    ("angle", float, 30.0, "impact angle in degrees, 0 = head-on, < 90"),
    ("speed", float, 1.0, "impact speed of sphere 1 (m/s)"),
    ("wall", int, 0, "1: sphere against the bottom wall, 0: two equal spheres"),
]

DIAMETER = 1e-3  # m
DENSITY = 1000.0  # kg/m^3
DT = 1e-5  # s, the paper's fluid step


def _check(en, mu, beta0, angle, speed, wall):
    if not 0.0 < en <= 1.0:
        raise ValueError(f"--en {en}: the normal restitution must lie in (0, 1]")
    if mu < 0.0:
        raise ValueError(f"--mu {mu}: the friction coefficient must be >= 0")
    if not -1.0 <= beta0 <= 1.0:
        raise ValueError(f"--beta0 {beta0}: the tangential restitution must lie in [-1, 1]")
    if not 0.0 <= angle < 90.0:
        raise ValueError(f"--angle {angle}: the impact angle must lie in [0, 90) degrees")
    if not speed > 0.0:
        raise ValueError(f"--speed {speed}: must be > 0 (m/s)")
    if wall not in (0, 1, True, False):
        raise ValueError(f"--wall {wall}: must be 0 (two spheres) or 1 (sphere and wall)")


def collision_setup(angle, speed, wall, scene_kw=None):
    """Scene, initial state and the contact geometry of the test (host side)."""
    R = DIAMETER / 2
    th = math.radians(angle)
    box = (40 * R, 40 * R, 40 * R)
    kw = dict(scene_kw or {})
    substeps = kw.get("substeps", particle_scene.__kwdefaults__["substeps"])
    h = DT / substeps
    lead = 3.37 * h  # free flight before contact: the impact falls between two substeps
    if wall:
        n = np.array([0.0, 0.0, 1.0])
        v1 = speed * np.array([math.sin(th), 0.0, -math.cos(th)])
        pos = (np.array([20 * R, 20 * R, R]) - v1 * lead)[None, :]
        vel = v1[None, :]
        faces = (("open", "open"), ("open", "open"), ("wall", "open"))
    else:
        n = np.array([-1.0, 0.0, 0.0])  # from sphere 2 to sphere 1
        v1 = speed * np.array([math.cos(th), math.sin(th), 0.0])
        c2 = np.array([20 * R, 20 * R, 20 * R])
        pos = np.stack([c2 + 2 * R * n - v1 * lead, c2])
        vel = np.stack([v1, np.zeros(3)])
        faces = (("open", "open"),) * 3
    scene = particle_scene(pos.shape[0], box, faces, R, pos, **kw)
    return scene, pos, vel, n


def _contact_velocity(va, vb, wa, wb, n, R):
    return va - vb - np.cross(R * wa + R * wb, n)


def collision(en=0.97, mu=0.1, beta0=0.33, angle=30.0, speed=1.0, wall=0, precision="float64", scene_kw=None):
    """Run the collision case; returns the JSON-ready result dict (see the module docstring)."""
    _check(en, mu, beta0, angle, speed, wall)
    wall = bool(wall)
    require_precision(precision)
    dtype = jnp.float64 if precision == "float64" else jnp.float32
    R = DIAMETER / 2
    m = DENSITY * math.pi * DIAMETER**3 / 6.0
    scene, pos, vel, n = collision_setup(angle, speed, wall, scene_kw)
    params = ParticleParams(R, DENSITY, en, mu, beta0, gravity=(0.0, 0.0, 0.0))
    check_params(params)
    state = init_state(scene, pos, vel, dtype=dtype)
    advance = jitted_advance(scene)
    zero = jnp.zeros((scene.n, 3), dtype)
    t0 = time.perf_counter()
    # Steps until the contact (n_c substeps after a 3.37-substep lead) is over, plus one.
    steps = -(-(scene.contact_substeps + 4) // scene.substeps) + 1
    for _ in range(steps):
        state = advance(state, params, zero, zero, DT)
    state.pos.block_until_ready()
    wall_s = time.perf_counter() - t0
    if did_overflow(state):
        raise RuntimeError(f"collision case: resolver overflow {int(state.overflow)}")
    if np.any(np.asarray(state.pair_history.age)) or np.any(np.asarray(state.wall_history.age)):
        raise RuntimeError("collision case: the contact had not ended after the run")

    v = np.asarray(state.vel, np.float64)
    w = np.asarray(state.omega, np.float64)
    z3 = np.zeros(3)
    if wall:
        rv, rw, stick = hard_sphere_wall_collision(
            jnp.asarray(vel[0]), jnp.zeros(3), jnp.asarray(n), mass=m, radius=R, e=en, mu=mu, beta0=beta0
        )
        ref = [np.asarray(rv), z3, np.asarray(rw), z3]
        got = [v[0], z3, w[0], z3]
    else:
        r1, r2, rw1, rw2, stick = hard_sphere_collision(
            jnp.asarray(vel[0]), jnp.asarray(vel[1]), jnp.zeros(3), jnp.zeros(3), jnp.asarray(n),
            mass_a=m, mass_b=m, radius_a=R, radius_b=R, e=en, mu=mu, beta0=beta0,
        )  # fmt: skip
        ref = [np.asarray(x, np.float64) for x in (r1, r2, rw1, rw2)]
        got = [v[0], v[1], w[0], w[1]]
    v0 = _contact_velocity(vel[0], z3 if wall else vel[1], z3, z3, n, R)
    vn0 = float(v0 @ n)
    vt0 = v0 - vn0 * n
    t = vt0 / np.linalg.norm(vt0) if np.linalg.norm(vt0) > 1e-12 * speed else None

    def restitution(vs, ws):
        vab = _contact_velocity(vs[0], vs[1], ws[0], ws[1], n, R)
        e_eff = -float(vab @ n) / vn0
        beta = None if t is None else -float(vab @ t) / float(vt0 @ t)
        return e_eff, beta

    e_m, b_m = restitution(got[:2], got[2:])
    e_r, b_r = restitution(ref[:2], ref[2:])
    names = ("v1", "v2", "omega1", "omega2")
    scale = (speed, speed, speed / R, speed / R)
    err = {k: float(np.linalg.norm(g - r) / s) for k, g, r, s in zip(names, got, ref, scale)}
    err["en"] = abs(e_m / e_r - 1.0)
    err["beta"] = None if b_m is None else abs(b_m - b_r)
    measured = {k: [float(x) for x in g] for k, g in zip(names, got)}
    measured.update(en=e_m, beta=b_m)
    reference = {k: [float(x) for x in r] for k, r in zip(names, ref)}
    reference.update(en=e_r, beta=b_r, regime="head-on" if t is None else ("sticking" if bool(stick) else "sliding"))
    params_out = {
        "en": en, "mu": mu, "beta0": beta0, "angle": angle, "speed": speed, "wall": int(wall), "precision": precision,
        "dt": DT, "substeps": scene.substeps, "contact_substeps": scene.contact_substeps,
        "contact_duration": DT * scene.contact_substeps / scene.substeps, "diameter": DIAMETER, "density": DENSITY,
    }  # fmt: skip
    return result("collision", params_out, measured, reference, err, wall_s)
