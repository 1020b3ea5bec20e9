"""Scenes from configs: each compiles only what it needs; particle runs write, restart and refuse.

"Skip what a scene doesn't need" is checked on the traced step (its jaxpr), not on timings:
no IB code without spheres, no stencil evaluation for fixed spheres, no neighbour search for one
sphere, no fluid arrays without fluid.
"""

import json
import jax
import numpy as np
import pytest

import fluidbed_jax as fb
from fluidbed_jax.ib import host
from fluidbed_jax.scene import initial_state, make_step, params_from_config, scene_from_config

BOX = {"size": [0.004, 0.003, 0.008], "cells": [24, 18, 48]}  # h = d/6 for d = 1 mm
BED_BC = {"x_lo": "wall", "x_hi": "wall", "y_lo": "wall", "y_hi": "wall", "z_lo": "inflow", "z_hi": "outflow", "inflow_velocity": 0.5}


def _cfg(**sections):
    d = {"run": {"name": "s", "steps": 20, "dt": 1e-5, "chunk": 10, "precision": "float64"}, "domain": dict(BOX), "boundary": dict(BED_BC)}
    for k, v in sections.items():
        d.setdefault(k, {}).update(v)
    return fb.load_config(d)


def _primitives(cfg):
    scene = scene_from_config(cfg)
    jaxpr = jax.make_jaxpr(make_step(scene))(initial_state(cfg, scene), params_from_config(cfg, scene))
    names = set()
    shapes = set()

    def walk(jx):
        for eq in jx.eqns:
            names.add(eq.primitive.name)
            for v in eq.outvars:
                shapes.add(tuple(getattr(v.aval, "shape", ())))
            for p in eq.params.values():
                for sub in p if isinstance(p, (list, tuple)) else [p]:
                    if hasattr(sub, "jaxpr"):
                        walk(sub.jaxpr if hasattr(sub.jaxpr, "eqns") else sub.jaxpr.jaxpr)
                    elif hasattr(sub, "eqns"):
                        walk(sub)

    walk(jaxpr.jaxpr)
    return scene, names, shapes


def test_scene_kinds_compile_only_what_they_need():
    s, prim, _ = _primitives(_cfg())
    assert s.kind == "fluid" and "scatter-add" not in prim and "floor" not in prim
    s, prim, _ = _primitives(_cfg(particles={"count": 4, "motion": "fixed"}))
    assert s.kind == "ib" and "scatter-add" in prim
    assert "floor" not in prim  # fixed spheres: stencils precomputed outside the step
    moving = {"count": 4, "motion": "prescribed", "velocity": [0.0, 0.0, 0.01]}
    s, prim, _ = _primitives(_cfg(particles=moving))
    assert "floor" in prim  # moving spheres: stencils rebuilt every step
    if host.available():  # the host loops build each marker's window inside the transfer
        s, prim, _ = _primitives(_cfg(particles=moving, ib={"transfer": "host"}))
        assert "pure_callback" in prim and "floor" not in prim and "scatter-add" not in prim
    s, prim, _ = _primitives(_cfg(particles={"count": 1, "init": "random"}))
    assert s.kind == "bed" and s.particles.search == "none" and "sort" not in prim  # one sphere: no search
    s, prim, _ = _primitives(_cfg(particles={"count": 20, "init": "random"}, collisions={"search": "cells"}))
    assert "sort" in prim  # the cell list
    s, prim, shapes = _primitives(_cfg(particles={"count": 20}, fluid={"enabled": False}))
    assert s.kind == "granular"
    assert not any(len(sh) == 3 and sh[0] >= 24 for sh in shapes)  # no field-sized array at all


@pytest.mark.slow
def test_bed_run_restart_is_bitwise(tmp_path):
    cfg = _cfg(particles={"count": 12, "region": [0, 0, 0, 0.004, 0.003, 0.004]}, run={"steps": 20, "chunk": 10, "snapshot_every": 1})
    full = fb.run(cfg, tmp_path / "full.h5")
    fb.run(cfg.replace({"run.steps": 10}), tmp_path / "half.h5")
    fb.run(cfg, restart=tmp_path / "half.h5")
    a, _ = fb.io.read_checkpoint(tmp_path / "full.h5")
    b, _ = fb.io.read_checkpoint(tmp_path / "half.h5")
    assert set(a) == set(b) and "sphere_position" in a and "w" in a
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    with fb.open_run(full["path"]) as ds:
        assert ds["particle_position"].dims == ("time", "particle", "xyz")
        assert ds["particle_position"].shape == (3, 12, 3)
        assert float(ds["relative_divergence"][-1]) < 1e-10
        # spheres start at rest: the gas starts to lift them, none has left the box
        z = ds["particle_position"][:, :, 2].values
        assert np.all(z > 0.0) and np.all(z < 0.008)


@pytest.mark.slow
def test_granular_run_has_no_fluid_fields(tmp_path):
    cfg = _cfg(particles={"count": 20}, fluid={"enabled": False}, run={"steps": 100, "chunk": 50, "dt": 1e-4})
    res = fb.run(cfg, tmp_path / "g.h5")
    with fb.open_run(res["path"]) as ds:
        assert "u" not in ds and "particle_position" in ds
        h = ds["particle_mean_height"].values
        assert h[-1] < h[0]  # falling under gravity
        # contacts only slow the fall: at most the integrator's free-flight drop over K substeps of
        # symplectic Euler from rest, g t^2 (1 + 1/K) / 2 (test_neighbours.py has the closed form)
        K = 100 * cfg.collisions.substeps
        assert h[0] - h[-1] <= 0.5 * 9.81 * 0.01**2 * (1 + 1 / K) * (1 + 1e-9)


@pytest.mark.slow
def test_granular_free_flight_matches_the_closed_form(tmp_path):
    """Two spheres far from everything: the run driver's granular scene reproduces the closed-form
    drop of K symplectic-Euler substeps from rest, g t^2 (1 + 1/K) / 2, to round-off."""
    x0 = np.array([[0.001, 0.0015, 0.006], [0.003, 0.0015, 0.006]])
    np.save(tmp_path / "x.npy", x0)
    cfg = _cfg(particles={"count": 2, "init": "file", "positions_file": str(tmp_path / "x.npy")}, fluid={"enabled": False},
               run={"steps": 100, "chunk": 50, "dt": 1e-4})
    res = fb.run(cfg, tmp_path / "f.h5")
    K = 100 * cfg.collisions.substeps
    with fb.open_run(res["path"]) as ds:
        z = ds["particle_position"][-1, :, 2].values
        assert float(ds["time"][-1]) == pytest.approx(0.01, rel=1e-12)
    np.testing.assert_allclose(z, x0[:, 2] - 0.5 * 9.81 * 0.01**2 * (1 + 1 / K), rtol=1e-12)


def test_escape_through_outflow_is_an_error(tmp_path):
    """A sphere thrown upward out of the open top face stops the run with its id and steps."""
    np.save(tmp_path / "x.npy", np.array([[0.002, 0.0015, 0.0075]]))
    cfg = _cfg(particles={"count": 1, "init": "file", "positions_file": str(tmp_path / "x.npy"), "velocity": [0.0, 0.0, 40.0]},
               fluid={"enabled": False}, run={"steps": 100, "chunk": 50, "dt": 2e-5})
    with pytest.raises(fb.simulate.SimulationError, match=r"sphere\(s\) \[0\] left the box"):
        fb.run(cfg, tmp_path / "e.h5")
    with fb.open_run(tmp_path / "e.h5") as ds:  # the file keeps what was finished, and not the failed chunk
        assert ds["diag_step"].values.tolist() == [0] and ds["step"].values.tolist() == [0]
        np.testing.assert_array_equal(ds["particle_position"].values[0], [[0.002, 0.0015, 0.0075]])


@pytest.mark.slow
def test_sphere_at_the_outflow_is_an_error(tmp_path):
    """Forcing at the outflow is refused: a sphere whose markers' kernel support (R - 0.3 h + 1.5 h
    for roma3 with the retraction set to 0.3 h) reaches the open top stops the run; one 0.6 h
    further down, out of reach, does not."""
    h, R, H = 0.004 / 24, 5e-4, 0.008
    x = np.array([[0.0012, 0.0015, H - R - 1.6 * h], [0.0028, 0.0015, H - R - 1.0 * h]])  # 0.6 h apart
    np.save(tmp_path / "x.npy", x)
    cfg = _cfg(particles={"count": 2, "init": "file", "positions_file": str(tmp_path / "x.npy")}, run={"steps": 10},
               ib={"retraction": 0.3})
    with pytest.raises(fb.simulate.SimulationError, match=r"sphere\(s\) \[1\] left the box or came within"):
        fb.run(cfg, tmp_path / "o.h5")


@pytest.mark.slow
def test_top_sieve_keeps_spheres_off_the_outflow(tmp_path):
    """particles.top_sieve: a wall for the spheres 2 h below the outflow. A sphere thrown up at 1 m/s
    bounces off it (without the sieve the same throw stops the run at the outflow) and never comes
    closer to the outflow than R + 2 h minus a contact overlap."""
    h, R, H = 0.004 / 24, 5e-4, 0.008
    np.save(tmp_path / "x.npy", np.array([[0.002, 0.0015, 0.0065]]))
    cfg = _cfg(particles={"count": 1, "init": "file", "positions_file": str(tmp_path / "x.npy"), "velocity": [0.0, 0.0, 1.0],
                          "top_sieve": True}, run={"steps": 100, "chunk": 10, "snapshot_every": 1})
    res = fb.run(cfg, tmp_path / "s.h5")
    with fb.open_run(res["path"]) as ds:
        z = ds["particle_position"][:, 0, 2].values
        vz = ds["particle_velocity"][:, 0, 2].values
    assert z.max() <= H - 2 * h - R + 0.01 * R
    assert vz[-1] < 0  # it came back down
    with pytest.raises(fb.simulate.SimulationError, match="outflow face"):
        fb.run(cfg.replace({"particles.top_sieve": False}), tmp_path / "o.h5")


@pytest.mark.slow
def test_restart_may_add_the_sieve(tmp_path):
    """A sieve added on restart is a new last wall with empty contact history; the other state
    (fluid, spheres, the five old walls' histories) carries over unchanged."""
    cfg = _cfg(particles={"count": 12, "region": [0, 0, 0, 0.004, 0.003, 0.004]}, run={"steps": 10, "chunk": 10})
    fb.run(cfg, tmp_path / "r.h5")
    before, _ = fb.io.read_checkpoint(tmp_path / "r.h5")
    sieve = cfg.replace({"particles.top_sieve": True, "run.steps": 20})
    fb.run(sieve, restart=tmp_path / "r.h5", out=tmp_path / "r2.h5")
    after, _ = fb.io.read_checkpoint(tmp_path / "r2.h5")
    assert before["wall_contact_age"].shape == (12, 5) and after["wall_contact_age"].shape == (12, 6)
    assert int(after["step"]) == 20
    # the five old walls keep their histories, in their places among the six (unit check of the
    # reordering on a box whose outflow is x_hi: the sieve wall then sits second, not last)
    xcfg = _cfg(particles={"count": 12, "region": [0, 0, 0, 0.0035, 0.003, 0.004]},
                boundary={"x_lo": "inflow", "x_hi": "outflow", "z_lo": "wall", "z_hi": "wall"})
    spring = np.arange(5.0)[None, :, None].repeat(12, 0).repeat(3, 2) + 1
    old = {"wall_contact_age": np.arange(5)[None, :].repeat(12, 0) + 1, "wall_contact_impact": -spring,
           "wall_contact_spring": spring}
    widened = fb.simulate._add_sieve_walls(xcfg.replace({"particles.top_sieve": True}), old)
    new = widened["wall_contact_age"]
    np.testing.assert_array_equal(new[0], [1, 0, 2, 3, 4, 5])  # walls (x lo, x hi = sieve, y lo, y hi, z lo, z hi)
    np.testing.assert_array_equal(widened["wall_contact_spring"][0, :, 0], [1, 0, 2, 3, 4, 5])
    np.testing.assert_array_equal(widened["wall_contact_impact"][0, :, 2], [-1, 0, -2, -3, -4, -5])
    with pytest.raises(fb.RunFileError, match="added on restart, not removed"):
        fb.simulate._add_sieve_walls(xcfg, widened)
    # a second restart finds the sieve in the checkpoint (the run file's config now records it)
    fb.run(sieve.replace({"run.steps": 30}), restart=tmp_path / "r2.h5")
    again, stored = fb.io.read_checkpoint(tmp_path / "r2.h5")
    assert again["wall_contact_age"].shape == (12, 6) and int(again["step"]) == 30
    assert stored["particles"]["top_sieve"] and stored["run"]["steps"] == 30
    with fb.open_run(tmp_path / "r2.h5") as ds:
        prev = json.loads(ds.attrs["previous_configs"])
    assert [c["run"]["steps"] for c in prev] == [10, 20] and not prev[0]["particles"]["top_sieve"]
    with pytest.raises(fb.RunFileError, match=r"fluid.viscosity = 2e-05 in the config.*only ib.transfer, particles.sieve_gap, particles.top_sieve"):
        fb.run(cfg.replace({"run.steps": 20, "fluid.viscosity": 2e-5}), restart=tmp_path / "r.h5", out=tmp_path / "r3.h5")


@pytest.mark.slow
def test_gradient_through_the_bed_step():
    """Forward mode (jax.jvp) through 5 fully coupled bed steps (fluid, IB, Newton–Euler, collisions
    among 6 spheres and the walls): d(mean vertical sphere velocity)/d(inflow velocity U0) against a
    central difference (step 1e-3 of U0: truncation ~1e-7 relative). Reverse mode through the bed
    step is tests/test_sensitivity.py's; through collisions, tests/test_collisions.py's."""
    import dataclasses

    import jax.numpy as jnp

    cfg = _cfg(particles={"count": 6, "region": [0, 0, 0, 0.004, 0.003, 0.004]}, run={"steps": 5})
    scene = scene_from_config(cfg)
    st = initial_state(cfg, scene)
    pr = params_from_config(cfg, scene)
    step = make_step(scene)

    def f(u0):
        p = dataclasses.replace(pr, fluid=dataclasses.replace(pr.fluid, inflow_velocity=u0))
        s = jax.lax.fori_loop(0, 5, lambda i, s: step(s, p), st)
        return jnp.mean(s.particles.vel[:, 2])

    ad = float(jax.jvp(f, (0.5,), (1.0,))[1])
    fd = float((f(0.5 + 1e-3) - f(0.5 - 1e-3)) / 2e-3)
    assert ad != 0.0
    np.testing.assert_allclose(ad, fd, rtol=1e-6)


def _wall_impact(tmp_path, speed, name):
    """One sphere hitting the bottom wall at ``speed`` with a contact of 4 time steps."""
    np.save(tmp_path / "x.npy", np.array([[0.002, 0.0015, 0.0006]]))  # 0.1 mm above the wall
    cfg = _cfg(particles={"count": 1, "init": "file", "positions_file": str(tmp_path / "x.npy"), "velocity": [0.0, 0.0, -speed]},
               fluid={"enabled": False}, collisions={"contact_substeps": 40}, run={"steps": 20, "chunk": 10, "dt": 1e-4})
    return cfg, tmp_path / name


def test_max_overlap_is_the_soft_contacts_peak():
    """The ``max_overlap`` diagnostic of a wall impact at 0.3 m/s: the linear contact's peak overlap
    v t_c / pi (3.8 % of d for t_c = 4 dt; a little less with e = 0.97's damping) sampled at step
    starts, 4 per contact, so the largest sample is within pi/8 of the peak (>= cos(pi/8) = 0.92)."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as d:
        cfg, out = _wall_impact(Path(d), 0.3, "ok.h5")
        fb.run(cfg, out)
        with fb.open_run(out) as ds:
            m = ds["max_overlap"].values
    peak = 0.3 * 4e-4 / np.pi / 1e-3
    assert 0.92 * peak <= m[1] <= 1.0 * peak and m[2] == 0.0  # reset: the second chunk has no contact


def test_too_soft_contact_stops_the_run(tmp_path):
    """The same impact at 3 m/s overlaps ~38 % of d: the run stops with the overlap and the steps."""
    cfg, out = _wall_impact(tmp_path, 3.0, "soft.h5")
    with pytest.raises(fb.simulate.SimulationError, match=r"sphere overlap .* % of the diameter during steps 0\.\.10"):
        fb.run(cfg, out)
    with fb.open_run(out) as ds:
        assert ds["diag_step"].values.tolist() == [0]


def test_wall_collision_parameters_apply_to_walls_only(tmp_path):
    """particles.wall_restitution separate from particles.restitution: a sphere hitting the bottom
    wall head-on leaves at 0.5 of its speed while a head-on pair elsewhere in the box separates at
    0.9 of theirs (the discrete calibration makes both exact to round-off; no gravity, no gas)."""
    import dataclasses

    import jax.numpy as jnp

    from fluidbed_jax.simulate import advance

    pos = np.array([[0.0010, 0.0015, 0.0006], [0.0025, 0.0015, 0.0030], [0.0025, 0.0015, 0.0041]])  # gaps 0.1 mm
    np.save(tmp_path / "x.npy", pos)
    cfg = _cfg(fluid={"enabled": False}, boundary={"z_lo": "wall", "z_hi": "wall", "inflow_velocity": 0.0},
               particles={"count": 3, "init": "file", "positions_file": str(tmp_path / "x.npy"), "restitution": 0.9,
                          "wall_restitution": 0.5, "friction": 0.0, "gravity": [0.0, 0.0, 0.0]},
               collisions={"contact_substeps": 10}, run={"dt": 1e-4})
    scene = scene_from_config(cfg)
    st = initial_state(cfg, scene)
    v0 = jnp.asarray([[0.0, 0.0, -0.3], [0.0, 0.0, 0.3], [0.0, 0.0, -0.3]])
    st = dataclasses.replace(st, particles=st.particles.with_kinematics(vel=v0))
    st = advance(scene, st, params_from_config(cfg, scene), 20, chunk=20)
    v = np.asarray(st.particles.vel)
    np.testing.assert_allclose(v[:, 2], [0.5 * 0.3, -0.9 * 0.3, 0.9 * 0.3], rtol=1e-10)
    np.testing.assert_allclose(v[:, :2], 0.0, atol=1e-15)


@pytest.mark.slow
def test_overflowing_chunk_is_redone_with_grown_capacities(tmp_path):
    """A loose lattice thrown onto the floor densifies within its first chunk beyond every capacity
    sized from the start (neighbours, close pairs, wall candidates): the driver redoes the chunk with
    grown capacities (a warning names them) until it fits, and the result equals a run sized for the
    dense pile from the start. (Before, a neighbour capacity re-measured on the chunk's loose start
    did not grow, and the redo failed five times.)"""
    import dataclasses
    import warnings

    from fluidbed_jax.simulate import advance

    n = 30
    cfg = fb.load_config({
        "run": {"name": "g", "steps": 200, "dt": 1e-4, "chunk": 100, "precision": "float64"},
        "domain": {"size": [0.006, 0.006, 0.010], "cells": [12, 12, 20]},
        "boundary": {k: "wall" for k in ("x_lo", "x_hi", "y_lo", "y_hi", "z_lo", "z_hi")},
        "fluid": {"enabled": False},
        "particles": {"count": n, "init": "lattice", "lattice_spacing": 1.6, "restitution": 0.2, "friction": 0.5,
                      "region": [0, 0, 0, 0.006, 0.006, 0.010], "velocity": [0.0, 0.0, -0.5]},
    })  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fb.run(cfg, tmp_path / "g.h5")
    redone = [str(w.message) for w in caught if "redone with larger particle capacities" in str(w.message)]
    assert redone and "max_neighbours" in redone[0], redone
    with fb.open_run(tmp_path / "g.h5") as ds:
        x = ds["particle_position"].values[-1]
    scene = scene_from_config(cfg)
    big = dataclasses.replace(scene.particles, max_neighbours=n - 1, cell_capacity=n, max_contacts=n * (n - 1) // 2,
                              max_wall_contacts=6 * n, skin=1.5 * scene.particles.skin, margin_factor=3.0)
    scene = dataclasses.replace(scene, particles=big)
    ref = advance(scene, initial_state(cfg, scene), params_from_config(cfg, scene), 200, chunk=100)
    ref = ref.particles
    assert int(ref.overflow) == 0
    assert float(np.max(x[:, 2])) < 0.004  # the lattice (up to 8.5 mm) has fallen into a pile
    np.testing.assert_allclose(x, np.asarray(ref.pos), rtol=0, atol=1e-12)
