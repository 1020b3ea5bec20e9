"""Coarse graining for the a-priori closure test: exact sphere–box volumes, volume conservation of
every porosity filter, fluid averaging of uniform flow, exact interpolation of linear fields."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fluidbed_jax.closures import coarse_grain as cg
from fluidbed_jax.grid import Grid

P = ("periodic", "periodic")
W = ("wall", "wall")
VS = 4.0 / 3.0 * math.pi  # unit-sphere volume


def _cap(h):
    """Volume of a spherical cap of height h of the unit sphere."""
    return math.pi * h * h * (3.0 - h) / 3.0


# Octant volumes V(a, b, c) of the unit sphere inside {x < a, y < b, z < c}, computed with
# mpmath at 22 digits by tanh-sinh integration along z of the closed-form disc–quadrant area,
# itself checked against direct mpmath integration of the chord lengths to 1e-22.
OCTANT_REF = [
    ((0.3, 0.4, 0.2), 1.4793168143071877),
    ((-0.3, 0.6, -0.1), 0.457303354876397356),
    ((0.6, 0.8, 0.0), 1.81793494887729369),  # corner line touches the equator circle
    ((0.01, 0.02, 0.5), 0.921780892578379139),  # cut planes close to the centre
    ((-0.02366336, -0.38745336, 1.5), 0.449744157680198306),
    ((0.25, -0.5, 0.75), 0.470977219053186797),
]


def test_octant_volume_exact_cases():
    v = lambda a, b, c: float(cg.sphere_octant_volume(a, b, c))  # noqa: E731
    assert v(0.0, 0.0, 0.0) == pytest.approx(VS / 8, abs=3e-14)  # corner at the centre: 1/8
    assert v(0.0, 0.0, 2.0) == pytest.approx(VS / 4, abs=3e-14)  # edge through the centre: 1/4
    assert v(0.0, 5.0, 5.0) == pytest.approx(VS / 2, abs=3e-14)
    assert v(1.0, 1.0, 1.0) == pytest.approx(VS, abs=3e-14)
    assert v(-1.0, 0.3, 0.2) == pytest.approx(0.0, abs=3e-14)
    for c in (-0.9, -0.5, 0.0, 0.3, 0.999):  # one cut plane: the spherical cap
        assert v(3.0, 3.0, c) == pytest.approx(_cap(1.0 + c), abs=3e-14)
    # symmetry under permutation of the axes
    assert v(0.2, -0.4, 0.7) == pytest.approx(v(0.7, 0.2, -0.4), abs=3e-14)
    corners = np.array([c for c, _ in OCTANT_REF])
    got = np.asarray(cg.sphere_octant_volume(corners[:, 0], corners[:, 1], corners[:, 2]))
    np.testing.assert_allclose(got, [r for _, r in OCTANT_REF], rtol=0, atol=3e-14)


def test_sphere_box_volume_inside_plane_edge_corner():
    R = 0.37
    c = jnp.array([1.0, 2.0, 3.0])
    vs = VS * R**3
    box = lambda lo, hi: float(cg.sphere_box_volume(c, R, jnp.array(lo), jnp.array(hi)))  # noqa: E731
    assert box([0.0, 1.0, 2.0], [2.0, 3.0, 4.0]) == pytest.approx(vs, rel=1e-14)  # fully inside
    h = 0.1  # a face at distance R - h from the centre cuts a cap of height h
    assert box([0.0, 1.0, 2.0], [1.0 + R - h, 3.0, 4.0]) == pytest.approx(vs - _cap(h / R) * R**3, rel=1e-13)
    assert box([1.0, 2.0, 0.0], [5.0, 5.0, 5.0]) == pytest.approx(vs / 4, rel=1e-14)  # edge through centre
    assert box([1.0, 2.0, 3.0], [5.0, 5.0, 5.0]) == pytest.approx(vs / 8, rel=1e-14)  # corner at centre
    # a general corner cut matches the mpmath reference (scaled)
    (a, b, cc), ref = OCTANT_REF[0]
    got = box([-5.0, -5.0, -5.0], [1.0 + a * R, 2.0 + b * R, 3.0 + cc * R])
    assert got == pytest.approx(ref * R**3, rel=1e-13)
    # the 8 pieces of a sphere cut by three planes add up to the sphere
    cut = c + jnp.array([0.11, -0.2, 0.05])
    lo, hi = jnp.full(3, -9.0), jnp.full(3, 9.0)
    pieces = [
        box(jnp.where(jnp.array(s), cut, lo), jnp.where(jnp.array(s), hi, cut))
        for s in np.ndindex(2, 2, 2)
    ]
    assert sum(pieces) == pytest.approx(vs, rel=1e-14)


# One coarse grid per boundary kind (cells of 3 d for d = 1 mm): compiled once for all cases.
R = 0.5e-3
GRIDS = {
    "periodic": Grid((4, 3, 5), (12e-3, 9e-3, 15e-3), (P, P, P)),
    "bed": Grid((4, 3, 5), (12e-3, 9e-3, 15e-3), (W, W, ("inflow", "outflow"))),
}


def _positions(g: Grid, n=12, seed=0):
    """Spheres cut by cell faces, edges and corners, plus random ones (inside the domain).

    The first sphere sits on the corner shared by cells [0:2, 0:2, 0:2]; no other sphere
    reaches those cells.
    """
    h = np.array(g.spacing)
    special = np.array(
        [
            [1, 1, 1],  # centre on a cell corner (cut by 3 planes)
            [1, 1, 2.5],  # on a cell edge (2 planes)
            [2, 1.5, 3.5],  # on a cell face (1 plane)
            [1.5, 1.5, 4.5],  # inside one cell
        ]
    ) * h
    rng = np.random.default_rng(seed)
    lo = np.array([R, R, 2 * h[2] + R])
    rand = rng.uniform(lo, np.array(g.size) - R, (n - len(special), 3))
    return jnp.asarray(np.concatenate([special, rand]))


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_exact_porosity_conserves_volume_and_splits_corner_sphere(name):
    g = GRIDS[name]
    pos = _positions(g)
    sv = cg.solid_volume_exact(pos, R, g)
    vp = VS * R**3
    assert float(sv.sum()) == pytest.approx(pos.shape[0] * vp, rel=1e-12)
    # the sphere centred on a cell corner puts 1/8 of its volume in each of the 8 cells
    np.testing.assert_allclose(np.asarray(sv[0:2, 0:2, 0:2]), vp / 8, rtol=1e-13)
    # per cell, the grid routine agrees with the direct box volume
    h = np.array(g.spacing)
    direct = cg.sphere_box_volume(pos, R, jnp.asarray([2, 1, 3] * h), jnp.asarray([3, 2, 4] * h))
    assert float(sv[2, 1, 3]) == pytest.approx(float(direct.sum()), rel=1e-13, abs=1e-22)
    eps = cg.porosity_exact(pos, R, g)
    assert float(eps.min()) > 0.0 and float(eps.max()) <= 1.0


def test_exact_porosity_wraps_periodic_axes():
    g = GRIDS["periodic"]
    pos = jnp.array([[0.0, 0.0, 0.0]])  # centre on the domain corner: 1/8 in each corner cell
    sv = np.asarray(cg.solid_volume_exact(pos, R, g))
    vp = VS * R**3
    for i in (0, -1):
        for j in (0, -1):
            for k in (0, -1):
                assert sv[i, j, k] == pytest.approx(vp / 8, rel=1e-13)


@pytest.mark.parametrize("name", sorted(GRIDS))
def test_smooth_and_centroid_filters_conserve_volume(name):
    g = GRIDS[name]
    pos = _positions(g)
    total = pos.shape[0] * VS * R**3
    sg = cg.solid_volume_gaussian(pos, R, g, 2e-3)  # width 2 d: smoother than the exact overlap
    assert float(sg.sum()) == pytest.approx(total, rel=1e-12)
    assert float(sg.min()) >= 0.0
    assert float(cg.solid_volume_pcm(pos, R, g).sum()) == pytest.approx(total, rel=1e-12)
    exact = cg.porosity_exact(pos, R, g)
    smooth = cg.porosity_gaussian(pos, R, g, 2e-3)
    # smoothing lowers the spread of the porosity field
    assert float(jnp.std(smooth)) < float(jnp.std(exact))


def test_gaussian_filter_width_is_its_standard_deviation():
    """One sphere in a periodic box: each cell holds V_p times the product of the three 1-D cell
    integrals of a normal density of standard deviation ``width`` (erf differences, scipy's). The
    kernel is cut at 4 width and renormalised, which moves the weights by < 2e-4 (the normal mass
    beyond 4 sigma is 6.3e-5 per axis); a width read as a FWHM would be off by a factor 2.35."""
    from scipy.special import ndtr

    h, n, width = 0.5e-3, 20, 1e-3
    g = Grid((n, n, n), (n * h,) * 3, (P, P, P))
    x = np.array([3.3e-3, 4.1e-3, 5.7e-3])
    sv = np.asarray(cg.solid_volume_gaussian(jnp.asarray(x[None]), R, g, width))
    c = np.floor(x / h).astype(int)
    w = []
    for a in range(3):
        edges = (c[a] + np.arange(-2, 4)) * h
        w.append(np.diff(ndtr((edges - x[a]) / width)))
    want = VS * R**3 * w[0][:, None, None] * w[1][None, :, None] * w[2][None, None, :]
    got = sv[c[0] - 2:c[0] + 3, c[1] - 2:c[1] + 3, c[2] - 2:c[2] + 3]
    np.testing.assert_allclose(got, want, rtol=2e-4)


def test_fine_solid_fraction_exact_and_subsampled():
    fine = Grid((12, 12, 12), (3e-3, 3e-3, 3e-3), (P, P, P))
    pos = jnp.array([[1.0e-3, 1.5e-3, 2.0e-3], [2.5e-3, 0.2e-3, 0.6e-3]])
    ex = cg.solid_fraction_fine(pos, R, fine)
    assert float(ex.sum()) * fine.cell_volume == pytest.approx(2 * VS * R**3, rel=1e-12)
    assert float(ex.max()) == pytest.approx(1.0, abs=1e-12)  # cells deep inside are solid
    sub = cg.solid_fraction_fine(pos, R, fine, method="subsample", samples=6)
    assert float(jnp.abs(sub - ex).max()) < 0.2
    assert float(sub.sum()) == pytest.approx(float(ex.sum()), rel=0.02)


def _fine_bed():
    return Grid((8, 6, 10), (8e-3, 6e-3, 10e-3), (W, P, ("inflow", "outflow")))


def test_fluid_average_reproduces_uniform_flow_and_ignores_solid():
    fine = _fine_bed()
    coarse = cg.coarsen(fine, (2, 3, 5))
    U = (0.3, -0.1, 0.5)
    rng = np.random.default_rng(2)
    alpha = rng.uniform(0.0, 0.9, fine.shape)
    alpha[0:2, 0:2, 0:2] = 1.0  # a fully solid block whose inner velocity must not count
    vel = [np.full(fine.component_shape(c), U[c]) for c in range(3)]
    for c in range(3):  # garbage (say, a rigid-body velocity) on the faces inside the block
        inner = [slice(0, 2)] * 3
        inner[c] = slice(1, 2)
        vel[c][tuple(inner)] = 55.0
    ug = cg.fluid_average_velocity([jnp.asarray(v) for v in vel], jnp.asarray(alpha), fine, coarse)
    assert ug.shape == coarse.shape + (3,)
    np.testing.assert_allclose(np.asarray(ug), np.broadcast_to(U, ug.shape), rtol=1e-14)
    p = cg.fluid_average(jnp.full(fine.shape, 7.0), jnp.asarray(alpha), fine, coarse)
    np.testing.assert_allclose(np.asarray(p), 7.0, rtol=1e-14)
    # fluid weighting: a coarse cell average of a field equal to 1 in fluid-rich fine cells
    f = np.zeros(fine.shape)
    f[alpha < 0.5] = 1.0
    avg = np.asarray(cg.fluid_average(jnp.asarray(f), jnp.asarray(alpha), fine, coarse))
    w = (1 - alpha).reshape(2, 4, 3, 2, 5, 2)
    ref = (w * f.reshape(2, 4, 3, 2, 5, 2)).sum((1, 3, 5)) / w.sum((1, 3, 5))
    np.testing.assert_allclose(avg, ref, rtol=1e-13)


def test_coarse_pressure_and_gradient_of_a_linear_field():
    fine = _fine_bed()
    coarse = cg.coarsen(fine, (2, 3, 5))
    coef = (100.0, 0.0, 0.0, -1.2 * 9.81 * 50)  # p linear in the bounded z only (y is periodic)
    x = np.stack(np.meshgrid(*[fine.centres(a) for a in range(3)], indexing="ij"), axis=-1)
    p = jnp.asarray(coef[0] + x @ np.asarray(coef[1:]))
    pc, gp = cg.pressure_and_gradient(p, jnp.zeros(fine.shape), fine, coarse)
    np.testing.assert_allclose(np.asarray(pc), _linear(coarse, coef), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(gp[..., 2]), coef[3], rtol=1e-12)
    np.testing.assert_allclose(np.asarray(gp[..., :2]), 0.0, atol=1e-9)


def test_coarse_cells_that_cut_fine_cells():
    """Coarse edges off the fine edges (8 -> 3, 6 -> 4, 10 -> 4 cells per axis): the overlap matrix
    against the fraction of 1200 sub-points of each fine cell that fall in each coarse cell (the
    edges sit at multiples of 1/3, 1/2 and 1/2 of a fine cell, so the sub-point count is exact); a
    constant field averages to itself; fluid-weighted sums are conserved."""
    fine = _fine_bed()
    coarse = cg.coarsen(fine, (3, 4, 4))
    sub = (np.arange(1200) + 0.5) / 1200
    for a in range(3):
        n, m = fine.shape[a], coarse.shape[a]
        x = (np.arange(n)[:, None] + sub[None, :]) / n  # sub-points in units of the domain length
        ref = np.stack([np.mean((x >= C / m) & (x < (C + 1) / m), axis=1) for C in range(m)])
        np.testing.assert_allclose(cg.overlap_matrix(fine, coarse, a), ref, atol=1e-12)
    rng = np.random.default_rng(5)
    alpha = rng.uniform(0, 0.9, fine.shape)
    avg = np.asarray(cg.fluid_average(jnp.full(fine.shape, 2.5), jnp.asarray(alpha), fine, coarse))
    np.testing.assert_allclose(avg, 2.5, rtol=1e-13)
    f = rng.standard_normal(fine.shape)
    num = np.asarray(cg.fluid_average(jnp.asarray(f), jnp.asarray(alpha), fine, coarse))
    den = np.asarray(cg.fluid_average(jnp.ones(fine.shape), jnp.asarray(alpha), fine, coarse))
    M = [cg.overlap_matrix(fine, coarse, a) for a in range(3)]
    fluid = np.einsum("ia,jb,kc,abc->ijk", *M, 1 - alpha)
    np.testing.assert_allclose(np.sum(num * fluid), np.sum((1 - alpha) * f), rtol=1e-12)
    np.testing.assert_allclose(den, 1.0, rtol=1e-13)


def _linear(g: Grid, coef, x=None):
    if x is None:
        x = np.stack(np.meshgrid(*[g.centres(a) for a in range(3)], indexing="ij"), axis=-1)
    return coef[0] + x @ np.asarray(coef[1:])


def test_trilinear_interpolation_and_gradient_are_exact_for_linear_fields():
    g = Grid((4, 3, 5), (12e-3, 9e-3, 15e-3), (W, W, ("inflow", "outflow")))
    coef = (1.5, 200.0, -30.0, 75.0)
    field = jnp.asarray(_linear(g, coef))
    rng = np.random.default_rng(3)
    h = np.array(g.spacing)
    inner = rng.uniform(h / 2, np.array(g.size) - h / 2, (50, 3))  # between first and last centres
    anywhere = rng.uniform(0.0, np.array(g.size), (50, 3))
    got = cg.interpolate(field, g, jnp.asarray(inner))
    np.testing.assert_allclose(np.asarray(got), _linear(g, coef, inner), rtol=1e-13)
    got = cg.interpolate(field, g, jnp.asarray(anywhere), extrapolate=True)
    np.testing.assert_allclose(np.asarray(got), _linear(g, coef, anywhere), rtol=1e-13)
    # vector fields interpolate component-wise; the cell option returns the containing cell
    vec = jnp.stack([field, 2 * field], axis=-1)
    got = cg.interpolate(vec, g, jnp.asarray(inner))
    np.testing.assert_allclose(np.asarray(got[:, 1]), 2 * _linear(g, coef, inner), rtol=1e-13)
    cell = cg.interpolate(field, g, jnp.asarray(anywhere), method="cell")
    idx = np.floor(anywhere / h).astype(int)
    np.testing.assert_allclose(np.asarray(cell), np.asarray(field)[idx[:, 0], idx[:, 1], idx[:, 2]])
    grad = cg.cell_gradient(field, g, mean_gradient=jnp.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(np.asarray(grad), np.broadcast_to(np.add(coef[1:], [1, 0, 0]), grad.shape), rtol=1e-12)


def test_periodic_interpolation_wraps():
    g = Grid((4, 3, 5), (12e-3, 9e-3, 15e-3), (P, P, W))
    coef = (0.5, 0.0, 0.0, 40.0)  # linear along the bounded z, constant along periodic x, y
    field = jnp.asarray(_linear(g, coef))
    pts = np.array([[0.1e-3, 8.9e-3, 7e-3], [11.99e-3, 0.0, 2e-3]])  # across the periodic faces
    got = cg.interpolate(field, g, jnp.asarray(pts))
    np.testing.assert_allclose(np.asarray(got), _linear(g, coef, pts), rtol=1e-13)
    # a field varying along x: halfway across the periodic face it is the mean of both ends
    fx = jnp.asarray(np.broadcast_to(np.arange(4.0)[:, None, None], g.shape))
    assert float(cg.interpolate(fx, g, jnp.array([[0.0, 1e-3, 1e-3]]))[0]) == pytest.approx(1.5)


def test_overlap_volume_differentiable_in_positions():
    # the corner piece x > 3 mm, y < 3 mm, z > 6 mm of a sphere cut by three cell faces
    lo = jnp.array([3e-3, 0.0, 6e-3])
    hi = jnp.array([6e-3, 3e-3, 9e-3])

    @jax.jit
    def piece(x):
        return cg.sphere_box_volume(x, R, lo, hi) / (VS * R**3)

    dpiece = jax.jit(jax.grad(piece))
    x0 = jnp.array([3.1e-3, 2.95e-3, 6.02e-3])
    grad = dpiece(x0)
    assert np.all(np.isfinite(np.asarray(grad)))
    step = 1e-8
    for a in range(3):
        e = jnp.zeros(3).at[a].set(step)
        fd = (piece(x0 + e) - piece(x0 - e)) / (2 * step)
        assert float(grad[a]) == pytest.approx(float(fd), rel=1e-6)
    # at the degenerate spot, the centre exactly on the cell corner, the gradient is the quarter
    # cross-section on each face over V_p: (pi R^2 / 4) / (4 pi R^3 / 3) = 3 / (16 R)
    g = dpiece(jnp.array([3e-3, 3e-3, 6e-3]))
    np.testing.assert_allclose(np.asarray(g), [3 / (16 * R), -3 / (16 * R), 3 / (16 * R)], rtol=1e-10)
