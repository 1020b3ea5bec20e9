"""O(N) neighbour search: the cell list finds exactly the O(N^2) pairs (periodic images included),
overflow is reported, the driver reallocates without losing contact history, and scenes that cannot
collide skip the search."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.particles import (
    OVERFLOW_BITS,
    ParticleParams,
    brute_force_pairs,
    did_overflow,
    init_state,
    jitted_advance,
    overflow_reasons,
    pairs_from_list,
    particle_scene,
    reallocate,
    step_checked,
)
from fluidbed_jax.particles.neighbours import cell_list_jit

R = 5e-4
P, W, O = ("periodic", "periodic"), ("wall", "wall"), ("wall", "open")
GEOMETRIES = [
    ("periodic-cube", (5e-3, 5e-3, 5e-3), (P, P, P), 400),
    ("bed-like", (2.5e-3, 5e-3, 8e-3), (P, W, O), 150),  # 2 cells along x: de-duplicated offsets
    ("closed-box", (4e-3, 6e-3, 3e-3), (W, W, W), 200),
    ("tiny-periodic", (2.5e-3, 2.6e-3, 3.7e-3), (P, P, P), 30),  # 2 x 2 x 3 cells
]


@pytest.mark.parametrize("name,box,faces,n", GEOMETRIES, ids=[g[0] for g in GEOMETRIES])
def test_cell_list_matches_brute_force(name, box, faces, n):
    rng = np.random.default_rng(7)
    pos = rng.random((n, 3)) * np.asarray(box)
    pos[: n // 10] += rng.normal(0.0, R, (n // 10, 3))  # some centres slightly outside bounded faces
    scene = particle_scene(n, box, faces, R, pos)
    nbr, count, _, bits = cell_list_jit(jnp.asarray(pos), scene)
    assert int(bits) == 0
    ref = brute_force_pairs(pos, scene.cutoff, box, scene.periodic)
    assert pairs_from_list(nbr, n) == ref
    assert len(ref) > n  # dense enough to be a test
    np.testing.assert_array_equal(np.asarray(count), np.bincount(np.asarray(sorted(ref)).ravel(), minlength=n))


@pytest.mark.slow
def test_overflow_is_reported_and_reallocation_fixes_it():
    rng = np.random.default_rng(1)
    box, faces, n = (4e-3, 4e-3, 4e-3), (P, P, P), 200
    pos = rng.random((n, 3)) * np.asarray(box)
    scene = particle_scene(n, box, faces, R, pos)
    small_k = dataclasses.replace(scene, max_neighbours=3)
    assert int(cell_list_jit(jnp.asarray(pos), small_k)[3]) & OVERFLOW_BITS["max_neighbours"]
    small_m = dataclasses.replace(scene, cell_capacity=1)
    assert int(cell_list_jit(jnp.asarray(pos), small_m)[3]) & OVERFLOW_BITS["cell_capacity"]
    st = init_state(small_k, pos)
    assert did_overflow(st) and "max_neighbours" in overflow_reasons(st)
    big, st = reallocate(small_k, st)
    assert big.max_neighbours > 3 and not did_overflow(st)
    assert pairs_from_list(st.neighbours.idx, n) == brute_force_pairs(pos, big.cutoff, box, big.periodic)


def _gas(n_side=4, L=6e-3, seed=3):
    rng = np.random.default_rng(seed)
    g = (np.arange(n_side) + 0.5) * (L / n_side)
    n = n_side**3
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + rng.uniform(-2e-4, 2e-4, (n, 3))
    vel = rng.standard_normal((n, 3))
    vel -= vel.mean(axis=0)
    return pos, vel, 500.0 * rng.standard_normal((n, 3)), (L, L, L)


@pytest.mark.slow
def test_rebuilds_and_reallocation_keep_every_contact_and_its_history():
    """A gas run with a small skin (the list is rebuilt inside the jitted step every few steps) and
    capacities that overflow (neighbour slots, per-step contacts), driven by ``step_checked``, ends where
    the same run with ample capacities and a skin that never needs a rebuild ends: no contact dropped,
    the tangential history carried over to the new slots. After every step the list holds every pair
    closer than 2R + skin/2."""
    pos, vel, omega, box = _gas()
    n = pos.shape[0]
    params = ParticleParams(R, 1000.0, gravity=(0.0, 0.0, 0.0))
    z = jnp.zeros((n, 3))
    ample = particle_scene(n, box, (P, P, P), R, pos, skin=R, max_neighbours=24, cell_capacity=8)  # as in test_collisions
    ref = init_state(ample, pos, vel, omega)
    tight = particle_scene(n, box, (P, P, P), R, pos, skin=0.4 * R, max_contacts=8, loop_buckets=1)
    assert tight.max_neighbours < ample.max_neighbours
    st, scene = init_state(tight, pos, vel, omega), tight
    grown, rebuilds = [], 0
    for _ in range(20):
        ref = jitted_advance(ample)(ref, params, z, z, 1e-5)
        old, built = scene, np.asarray(st.neighbours.reference)
        scene, st = step_checked(scene, st, params, z, z, 1e-5)
        rebuilds += int(scene == old and not np.array_equal(np.asarray(st.neighbours.reference), built))
        if scene != old:
            grown.append((old.max_neighbours, scene.max_neighbours, old.max_contacts, scene.max_contacts))
        must = brute_force_pairs(np.asarray(st.pos), 2 * R + 0.5 * scene.skin, box, scene.periodic)
        assert must <= pairs_from_list(st.neighbours.idx, n)
    assert not did_overflow(ref) and not did_overflow(st)
    assert grown, "the tight scene never overflowed: the test does not test reallocation"
    assert scene.max_contacts > tight.max_contacts
    assert rebuilds >= 2, rebuilds
    # Same contacts, same law: equal up to the summation order of forces (round-off).
    np.testing.assert_allclose(np.asarray(st.vel), np.asarray(ref.vel), rtol=0, atol=1e-10)
    np.testing.assert_allclose(R * np.asarray(st.omega), R * np.asarray(ref.omega), rtol=0, atol=1e-10)


def test_scenes_that_cannot_collide_skip_the_search():
    one = particle_scene(1, (1e-2, 1e-2, 1e-2), (W, W, O), R, [[5e-3, 5e-3, 5e-3]])
    assert one.search == "none" and one.max_neighbours == 0 and one.max_contacts == 0
    st = init_state(one, [[5e-3, 5e-3, 5e-3]])
    assert st.neighbours.idx.shape == (1, 0)
    few = particle_scene(5, (1e-2, 1e-2, 1e-2), (P, P, P), R)
    assert few.search == "all" and few.max_neighbours == 4 and few.max_wall_contacts == 0
    periodic_one = particle_scene(1, (1e-2, 1e-2, 1e-2), (P, P, P), R)
    params = ParticleParams(R, 1000.0)
    st = init_state(periodic_one, [[5e-3, 5e-3, 5e-3]], [[0.1, 0.0, 0.0]])
    st = jitted_advance(periodic_one)(st, params, jnp.zeros((1, 3)), jnp.zeros((1, 3)), 1e-3)
    # No contact possible: closed-form free flight of the symplectic-Euler substeps.
    t, k = 1e-3, periodic_one.substeps
    np.testing.assert_allclose(np.asarray(st.pos[0]), [5e-3 + 0.1 * t, 5e-3, 5e-3 - 9.81 * t * t * (1 + 1 / k) / 2], rtol=1e-12)


def test_add_walls_keeps_each_wall_history_in_its_column():
    """A sieve added to a scene (walls by axis, then side): each old wall's history moves to that
    wall's column of the new order, the new wall's column is empty, and removing a wall is refused."""
    from fluidbed_jax.particles import WallHistory, add_walls

    old = ((0, 0), (0, 1), (2, 0))  # x walls and the distributor
    new = ((0, 0), (0, 1), (2, 0), (2, 1))  # plus a sieve at the top
    rng = np.random.default_rng(3)
    hist = WallHistory(np.array([[1, 2, 3], [4, 5, 6]], np.int32), rng.normal(size=(2, 3, 3)), rng.normal(size=(2, 3, 3)))
    out = add_walls(hist, old, new)
    np.testing.assert_array_equal(out.age, [[1, 2, 3, 0], [4, 5, 6, 0]])
    np.testing.assert_array_equal(np.asarray(out.spring)[:, :3], hist.spring)
    assert not np.any(np.asarray(out.impact)[:, 3]) and out.age.dtype == np.int32
    mid = add_walls(WallHistory(hist.age[:, [0, 2]], hist.impact[:, [0, 2]], hist.spring[:, [0, 2]]), ((0, 0), (2, 0)), new)
    np.testing.assert_array_equal(mid.age, [[1, 0, 3, 0], [4, 0, 6, 0]])  # the wall between keeps none
    with pytest.raises(ValueError, match="only adds walls"):
        add_walls(out, new, old)
