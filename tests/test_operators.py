"""The direct Poisson solver inverts exactly the discrete div-grad of the projection, for every
boundary combination; projection leaves divergence at round-off."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.fluid import operators as ops
from fluidbed_jax.fluid.poisson import FastDiagSolver, PressureSolver, velocity_line_matrices
from fluidbed_jax.fluid.step import FluidParams, project
from fluidbed_jax.grid import Grid

P = ("periodic", "periodic")
W = ("wall", "wall")
BED = (W, W, ("inflow", "outflow"))
CASES = {
    "periodic": (P, P, P),
    "duct": (P, W, W),
    "closed": (W, W, W),
    "bed": BED,
    "outflow-both": (P, W, ("outflow", "outflow")),
    "outflow-below": (P, W, ("outflow", "wall")),
}
DCT_FFT = ["bed", "outflow-below"]  # the cases "dct-fft" applies to (outflow at one end of z, even n_z)


def _grid(bc):
    return Grid((8, 6, 10), (1.0, 0.75, 1.3), bc)


@pytest.mark.parametrize("name,method", [(n, "dense") for n in CASES] + [("periodic", "fft")] + [(n, "dct-fft") for n in DCT_FFT])
def test_poisson_inverts_div_grad(name, method):
    g = _grid(CASES[name])
    r = np.random.default_rng(1).standard_normal(g.shape)
    if not g.has("outflow"):
        r -= r.mean()  # compatibility: a Neumann/periodic problem needs zero-mean data
    phi = PressureSolver(g, method, np.float64)(jnp.asarray(r))
    Pp = ops.pad_scalar(phi, g)
    dg = ops.divergence([ops.gradient(phi, c, g) for c in range(3)], g)
    np.testing.assert_allclose(np.asarray(dg), r, atol=1e-11 * np.abs(r).max() * max(g.shape) ** 2)
    np.testing.assert_allclose(np.asarray(ops.laplacian(Pp, g)), r, atol=1e-10)


@pytest.mark.parametrize("name", CASES)
def test_gradient_matches_the_padded_stencil(name):
    """The step's gradient of the unpadded pressure equals the central difference of the ghost-padded
    field (face i between padded cells i and i + 1), boundary faces included, to the rounding of the
    division (XLA may multiply by 1/h instead)."""
    g = _grid(CASES[name])
    p = jnp.asarray(np.random.default_rng(2).standard_normal(g.shape))
    Pp = np.asarray(ops.pad_scalar(p, g))
    for c in range(3):
        nf = g.n_faces(c)
        hi, lo = [slice(1, -1)] * 3, [slice(1, -1)] * 3
        hi[c], lo[c] = slice(1, nf + 1), slice(0, nf)
        want = (Pp[tuple(hi)] - Pp[tuple(lo)]) / g.spacing[c]
        got = np.asarray(jax.jit(lambda q, c=c: ops.gradient(q, c, g))(p))
        assert got.shape == tuple(g.component_shape(c))
        np.testing.assert_allclose(got, want, rtol=2 * np.finfo(np.float64).eps, atol=0)


@pytest.mark.parametrize("name,method", [(n, "dense") for n in CASES] + [(n, "dct-fft") for n in DCT_FFT])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_projection_divergence_round_off(name, method, dtype):
    """White-noise velocity (the worst case: every difference is as large as |u|/h).

    Round-off bound: each dense transform sums n terms (n the axis length), so the pressure carries
    O(n eps) relative error, and the divergence of its gradient about as much: |div| h / |u| <= 5 n eps.
    """
    tol = 5 * np.finfo(dtype).eps * max(_grid(CASES[name]).shape)
    g = _grid(CASES[name])
    rng = np.random.default_rng(2)
    params = FluidParams(*(jnp.asarray(x, dtype) for x in (1.2, 1.8e-5, 1e-3, np.zeros(3), 0.5)))
    vel = tuple(ops.apply_velocity_bc(jnp.asarray(rng.standard_normal(g.component_shape(c)), dtype), c, g, params.inflow_velocity) for c in range(3))
    out, _ = project(vel, params, g, PressureSolver(g, method, dtype))
    umax = max(float(jnp.max(jnp.abs(u))) for u in out)
    rel = float(jnp.max(jnp.abs(ops.divergence(out, g)))) * min(g.spacing) / umax
    assert rel < tol
    flux = ops.boundary_flux(out, g)
    assert abs(float(sum(flux.values()))) < tol * umax * g.size[0] * g.size[1]


@pytest.mark.parametrize("name", DCT_FFT)
def test_dct_fft_equals_dense_and_differentiates(name):
    """The Neumann–Dirichlet basis by FFT gives the dense eigenbasis solution to round-off, and so does
    its reverse-mode derivative (a linear solve: d<w, L^-1 r>/dr = L^-1 w, L symmetric)."""
    g = _grid(CASES[name])
    rng = np.random.default_rng(4)
    r, w = (jnp.asarray(rng.standard_normal(g.shape)) for _ in range(2))
    dense, fft = PressureSolver(g, "dense", np.float64), PressureSolver(g, "dct-fft", np.float64)
    scale = float(jnp.max(jnp.abs(dense(r))))
    np.testing.assert_allclose(np.asarray(jax.jit(fft.__call__)(r)), np.asarray(dense(r)), atol=1e-13 * scale)
    grad = jax.grad(lambda x: jnp.sum(w * fft(x)))(r)
    np.testing.assert_allclose(np.asarray(grad), np.asarray(dense(w)), atol=1e-13 * float(jnp.max(jnp.abs(dense(w)))))


def test_dct_fft_needs_an_outflow_axis_of_even_length():
    for bc, shape, words in (((W, W, W), (8, 6, 10), "outflow face"), (BED, (8, 6, 9), "even")):
        with pytest.raises(ValueError, match=words):
            PressureSolver(Grid(shape, (1.0, 1.0, 1.0), bc), "dct-fft", np.float64)


def test_helmholtz_solves_the_stencil_the_step_applies():
    """(I - a L) du = r by the fast diagonalisation, with L the operator the explicit step applies:
    ``laplacian(pad_velocity(e))`` of every unit vector e, assembled into a matrix (not the solver's
    own 1-D matrices). On the unknowns -- every face but the two boundary faces of the component's
    own bounded axis, which the boundary condition sets -- the assembled stencil equals the solver's
    Kronecker sum to round-off, and the solver's solution equals a dense solve with it."""
    g = Grid((5, 4, 6), (1.0, 0.8, 1.2), BED)
    a = 0.013
    for c in range(3):
        shape = g.component_shape(c)
        n = int(np.prod(shape))
        unit = jnp.eye(n, dtype=jnp.float64).reshape((n,) + shape)
        A = np.asarray(jax.jit(jax.vmap(lambda e: ops.laplacian(ops.pad_velocity(e, c, g), g)))(unit)).reshape(n, n).T
        idx = np.arange(n).reshape(shape)
        fixed = np.concatenate([np.take(idx, 0, axis=c).ravel(), np.take(idx, shape[c] - 1, axis=c).ravel()])
        free = np.setdiff1d(idx.ravel(), fixed)
        mats = velocity_line_matrices(g, c)
        kron = (np.kron(np.kron(mats[0], np.eye(shape[1])), np.eye(shape[2])) + np.kron(np.kron(np.eye(shape[0]), mats[1]), np.eye(shape[2]))
                + np.kron(np.kron(np.eye(shape[0]), np.eye(shape[1])), mats[2]))
        # to round-off (entries O(100); the compiled stencil may sum in another order)
        np.testing.assert_allclose(A[np.ix_(free, free)], kron[np.ix_(free, free)], rtol=1e-14, atol=1e-12)
        np.testing.assert_array_equal(kron[np.ix_(free, fixed)], 0.0)  # the unknowns do not see the set faces
        r = np.random.default_rng(c).standard_normal(shape)
        x = np.asarray(FastDiagSolver.from_matrices(mats, np.float64).solve(jnp.asarray(r), 1.0, -a)).ravel()
        Af = A[np.ix_(free, free)]
        ref = np.linalg.solve(np.eye(len(free)) - a * Af, r.ravel()[free])
        np.testing.assert_allclose(x[free], ref, rtol=1e-10, atol=1e-12)


def test_laplacian_of_quadratic_exact_and_tangential_ghost_zero_at_wall():
    """Central differences are exact for quadratics; the wall ghost puts tangential velocity 0 on the wall."""
    g = Grid((4, 6, 8), (1.0, 1.0, 1.0), (P, W, W))
    x, y, z = np.meshgrid(*g.component_coords(0), indexing="ij")
    u = jnp.asarray(y * (1 - y) * z * (1 - z))  # vanishes on the walls y, z in {0, 1}
    L = ops.laplacian(ops.pad_velocity(u, 0, g), g)
    exact = -2 * z * (1 - z) - 2 * y * (1 - y)
    interior = (slice(None), slice(1, -1), slice(1, -1))
    np.testing.assert_allclose(np.asarray(L)[interior], exact[interior], atol=1e-12)


@pytest.mark.parametrize("name", ["bed", "outflow-both"])
def test_predictor_boundary_faces(name):
    """The explicit predictor u* = u + dt (AB2(H) - grad p / rho) with its boundary faces: walls 0,
    inflow U0, outflow a copy of the interior face beside it (that plane is computed apart from the
    full field, ``operators.outflow_faces``), every interior face as the formula gives it with the
    tendency built here from the operators."""
    from fluidbed_jax.fluid.step import FluidState, make_fluid_stages

    g = _grid(CASES[name])
    rng = np.random.default_rng(3)
    params = FluidParams(*(jnp.asarray(x) for x in (1.2, 1.8e-5, 1e-3, np.zeros(3), 0.5)))
    field = lambda shape: jnp.asarray(rng.standard_normal(shape))  # noqa: E731
    st = FluidState(vel=tuple(field(g.component_shape(c)) for c in range(3)), p=field(g.shape),
                    tendency=tuple(field(g.component_shape(c)) for c in range(3)), time=jnp.asarray(0.0),
                    step=jnp.asarray(3, jnp.int32))
    predict, _ = make_fluid_stages(g, np.float64)
    vel, H = jax.jit(predict)(st, params)
    # the tendency from the operators (each tested above): -div(u u) + nu lap u + f
    padded = tuple(ops.pad_velocity(st.vel[c], c, g) for c in range(3))
    conv = ops.convection_all(padded, g)
    nu = params.viscosity / params.density
    H_ref = [-conv[c] + nu * ops.laplacian(padded[c], g) + params.body_force[c] for c in range(3)]
    for c in range(3):
        np.testing.assert_allclose(np.asarray(H[c]), np.asarray(H_ref[c]), rtol=1e-13, atol=1e-13)
        u = np.asarray(vel[c])
        want = np.asarray(st.vel[c] + params.dt * (1.5 * H_ref[c] - 0.5 * st.tendency[c]
                                                     - ops.gradient(st.p, c, g) / params.density))
        if g.periodic(c):
            np.testing.assert_allclose(u, want, rtol=1e-13, atol=1e-13)
            continue
        inner = [slice(None)] * 3
        inner[c] = slice(1, -1)
        np.testing.assert_allclose(u[tuple(inner)], want[tuple(inner)], rtol=1e-13, atol=1e-13)
        u = np.moveaxis(u, c, 0)
        for end, below, kind in ((0, 1, g.bc[c][0]), (-1, -2, g.bc[c][1])):
            if kind == "outflow":
                np.testing.assert_array_equal(u[end], u[below])
            elif kind == "inflow":
                np.testing.assert_array_equal(u[end], (1.0 if end == 0 else -1.0) * 0.5)
            else:
                np.testing.assert_array_equal(u[end], 0.0)
