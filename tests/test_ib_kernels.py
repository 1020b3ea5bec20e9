"""Regularised delta kernels and the marker <-> grid transfer (exact identities, round-off tolerances)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.grid import Grid
from fluidbed_jax.ib import KERNELS, MarkerLayout, auto_marker_count, fibonacci_sphere
from fluidbed_jax.ib import interpolate as _interpolate
from fluidbed_jax.ib import make_stencils as _make_stencils
from fluidbed_jax.ib import spread as _spread

# jitted once per (grid, kernel): op-by-op dispatch of the windowed transfers is slow
interpolate = jax.jit(_interpolate, static_argnames=("grid",))
spread = jax.jit(_spread, static_argnames=("grid", "shape"))
make_stencils = jax.jit(_make_stencils, static_argnames=("grid", "kernel"))

SHIFTS = np.random.default_rng(0).uniform(-3.0, 3.0, 64)


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_moments_at_any_shift(name):
    phi, width, c2 = KERNELS[name]
    j = np.arange(-6, 7)
    r = SHIFTS[:, None] - j[None, :]
    w = np.asarray(phi(jnp.asarray(r)))
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose((r * w).sum(axis=1), 0.0, atol=1e-14)
    np.testing.assert_allclose((w * w).sum(axis=1), c2, atol=1e-14)
    assert np.all((w > 0) <= (np.abs(r) < 0.5 * width))  # support
    assert np.all(w >= 0)


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_gradient_finite_at_support_edges(name):
    phi = KERNELS[name][0]
    width = KERNELS[name][1]
    pts = jnp.asarray([0.0, 0.5, 1.0, 1.5, 0.5 * width, 0.5 * width + 0.1, -1.0])
    g = jax.vmap(jax.grad(lambda r: phi(r)))(pts)
    assert bool(jnp.all(jnp.isfinite(g)))
    # away from the breakpoints (multiples of 1/2) the derivative is the central difference of phi,
    # whose truncation error phi''' delta^2 / 6 is ~1e-12 at delta = 1e-6 (round-off ~1e-10)
    smooth = jnp.asarray([r for r in (0.1, 0.3, 0.7, 0.8, 1.2, 1.4, 1.7, 1.9, 2.2, 2.4) if r < 0.5 * width - 0.05])
    smooth = jnp.concatenate([smooth, -smooth])
    dlt = 1e-6
    fd = (phi(smooth + dlt) - phi(smooth - dlt)) / (2 * dlt)
    np.testing.assert_allclose(np.asarray(jax.vmap(jax.grad(lambda r: phi(r)))(smooth)), np.asarray(fd), atol=1e-8)


def test_marker_count_and_layout():
    # N_L = (pi/3)(12 (R_L/h)^2 + 1): d/h = 10 -> 315 markers; with r_d = 0.3 h -> 279
    assert auto_marker_count(0.5e-3, 1e-4) == 315
    assert auto_marker_count(0.5e-3, 1e-4, 0.3) == 279
    u = fibonacci_sphere(278)
    np.testing.assert_allclose(np.linalg.norm(u, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(u.mean(axis=0), 0.0, atol=2e-3)  # evenly spread: centroid at the centre
    # nearest-neighbour spacing nearly uniform (golden spiral): spread below 20 %
    d = np.linalg.norm(u[:, None] - u[None], axis=-1) + 10 * np.eye(len(u))
    nn = d.min(axis=1)
    assert nn.std() / nn.mean() < 0.2
    lay = MarkerLayout(count=278, retraction=0.3)
    # the markers' volumes add up to the shell of thickness h around R_L
    h, R = 1e-4, 0.5e-3
    rl = R - 0.3 * h
    shell = 4 / 3 * np.pi * ((rl + h / 2) ** 3 - (rl - h / 2) ** 3)
    np.testing.assert_allclose(lay.marker_volume(R, h) * 278, shell, rtol=1e-13)


GRIDS = {
    "periodic": Grid((12, 10, 14), (1.2, 1.0, 1.4), (("periodic",) * 2,) * 3),
    "bed": Grid((12, 10, 14), (1.2, 1.0, 1.4), (("wall", "wall"), ("wall", "wall"), ("inflow", "outflow"))),
}


def _markers(grid, n=40, margin=0.25, seed=1):
    lo = np.asarray(grid.size) * margin
    hi = np.asarray(grid.size) * (1 - margin)
    return jnp.asarray(np.random.default_rng(seed).uniform(lo, hi, (n, 3)))


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("gname", GRIDS)
def test_linear_field_interpolates_exactly(kernel, gname):
    """Zeroth and first moments make interpolation of any linear field exact (away from walls)."""
    g = GRIDS[gname]
    X = _markers(g)
    st = make_stencils(X, g, kernel)
    a = np.array([0.3, -1.1, 0.7])
    for c in range(3):
        coords = np.meshgrid(*g.component_coords(c), indexing="ij")
        f = 2.0 + sum(a[k] * coords[k] for k in range(3))
        got = interpolate(jnp.asarray(f), st[c], g)
        np.testing.assert_allclose(np.asarray(got), 2.0 + np.asarray(X) @ a, atol=1e-13)


@pytest.mark.parametrize("kernel", KERNELS)
def test_periodic_wrap(kernel):
    """A marker near a periodic face sees the field across it: interpolating sin(2 pi x / L) at x and
    at x + L gives the same value, and spreading near the face conserves the total."""
    g = GRIDS["periodic"]
    X = jnp.asarray([[0.02, 0.5, 0.7], [1.22, 0.5, 0.7], [0.6, 0.99, 1.39]])
    st = make_stencils(X, g, kernel)
    coords = np.meshgrid(*g.component_coords(0), indexing="ij")
    f = jnp.asarray(np.sin(2 * np.pi * coords[0] / g.size[0]))
    val = interpolate(f, st[0], g)
    np.testing.assert_allclose(float(val[0]), float(val[1]), atol=1e-14)
    out = spread(jnp.asarray([1.0, 2.0, 3.0]), st[0], g, g.component_shape(0))
    np.testing.assert_allclose(float(out.sum()), 6.0, atol=1e-13)


@pytest.mark.parametrize("kernel", KERNELS)
def test_spreading_conserves_force_and_torque(kernel):
    """sum_cells f h^3 = sum_l F_l dV_l and sum_cells (x - x0) x f h^3 = sum_l (X_l - x0) x F_l dV_l,
    each component spread to its own face positions."""
    g = GRIDS["periodic"]
    X = _markers(g, n=60)
    F = jnp.asarray(np.random.default_rng(3).standard_normal((60, 3)))
    st = make_stencils(X, g, kernel)
    x0 = np.array([0.6, 0.5, 0.7])
    fields = [np.asarray(spread(F[:, c], st[c], g, g.component_shape(c))) for c in range(3)]
    total = np.array([f.sum() for f in fields])
    np.testing.assert_allclose(total, np.asarray(F.sum(axis=0)), atol=1e-12)
    torque = np.zeros(3)
    for c in range(3):
        coords = [x - x0[k] for k, x in enumerate(np.meshgrid(*g.component_coords(c), indexing="ij"))]
        e = np.zeros(3)
        e[c] = 1.0
        for k in range(3):
            torque += np.cross(np.eye(3)[k], e) * np.sum(coords[k] * fields[c])
    expected = np.cross(np.asarray(X) - x0, np.asarray(F)).sum(axis=0)
    np.testing.assert_allclose(torque, expected, atol=1e-12)


def test_wall_faces_are_never_written():
    """Spreading next to a wall leaves the boundary faces (the boundary condition) untouched."""
    g = GRIDS["bed"]
    X = jnp.asarray([[0.05, 0.5, 0.02], [1.15, 0.03, 1.38]])
    st = make_stencils(X, g, "peskin4")
    for c in range(3):
        out = np.asarray(spread(jnp.ones(2), st[c], g, g.component_shape(c)))
        sl = [slice(None)] * 3
        for end in (0, -1):
            sl[c] = end
            assert np.all(out[tuple(sl)] == 0.0)


@pytest.mark.parametrize("kernel", KERNELS)
def test_shear_flow_interpolates_exactly_at_a_wall(kernel):
    """Mirror ghosts: a velocity vanishing linearly at the walls (tangential shear u = gamma z over
    the no-slip floor, the wall-normal w = beta z at the floor) interpolates exactly at markers
    inside the kernel width of the wall, where a truncated kernel would lose weight."""
    g = Grid((10, 8, 12), (1.0, 0.8, 1.2), (("periodic",) * 2, ("periodic",) * 2, ("wall", "wall")))
    h = 0.1
    X = jnp.asarray([[0.33, 0.41, 0.02], [0.71, 0.13, 0.5 * h], [0.05, 0.77, 1.3 * h], [0.5, 0.5, 0.6]])
    st = make_stencils(X, g, kernel)
    zc = g.component_coords(0)[2]
    u = np.broadcast_to(0.8 * zc[None, None, :], g.component_shape(0))
    np.testing.assert_allclose(np.asarray(interpolate(jnp.asarray(u), st[0], g)), 0.8 * np.asarray(X[:, 2]), atol=1e-13)
    zf = g.component_coords(2)[2]
    w = np.broadcast_to(-0.5 * zf[None, None, :], g.component_shape(2))
    np.testing.assert_allclose(np.asarray(interpolate(jnp.asarray(w), st[2], g)), -0.5 * np.asarray(X[:, 2]), atol=1e-13)


@pytest.mark.parametrize("kernel", KERNELS)
def test_spreading_is_the_adjoint_of_interpolation(kernel):
    """<I u, F> = <u, S F> for fields satisfying the boundary condition (walls, inflow plate with
    zero inflow, outflow), markers everywhere including next to the boundaries."""
    g = Grid((9, 8, 10), (0.9, 0.8, 1.0), (("wall", "wall"), ("periodic",) * 2, ("inflow", "outflow")))
    rng = np.random.default_rng(5)
    X = jnp.asarray(rng.uniform([0.0, 0.0, 0.0], [0.9, 0.8, 1.0], (50, 3)))
    st = make_stencils(X, g, kernel)
    F = jnp.asarray(rng.standard_normal(50))
    for c in range(3):
        u = rng.standard_normal(g.component_shape(c))
        if c != 1:  # boundary faces of the normal component carry the (zero) boundary value
            sl = [slice(None)] * 3
            for end in (0, -1):
                sl[c] = end
                u[tuple(sl)] = 0.0
        u = jnp.asarray(u)
        lhs = float(jnp.sum(interpolate(u, st[c], g) * F))
        rhs = float(jnp.sum(u * spread(F, st[c], g, g.component_shape(c))))
        assert lhs == pytest.approx(rhs, rel=1e-12, abs=1e-12)


def test_roma3_centred_window_is_the_kernel():
    """The host loops' one-square-root form of roma3's window (kernels.ROMA3_CENTRED) against the
    kernel's pieces at offsets r in [-1/2, 1/2]: equal to round-off."""
    from fluidbed_jax.ib.kernels import ROMA3_CENTRED, roma3

    r = np.linspace(-0.5, 0.5, 101)
    root, weights = ROMA3_CENTRED
    q = eval(root, {"sqrt": np.sqrt}, {"r": r})
    got = np.stack([eval(w, {}, {"r": r, "q": q}) for w in weights])
    want = np.stack([np.asarray(roma3(jnp.asarray(r + s))) for s in (1.0, 0.0, -1.0)])
    np.testing.assert_allclose(got, want, atol=1e-15)
